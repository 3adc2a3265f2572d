# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""MAVLink's single precision, compiled: the rounding ``hil/wire.py`` applies to what
crosses the flight-controller interface (a C cast to ``float`` rounds to nearest, as
numpy's ``astype(float32)`` does; the way back to double is exact), and the log's
messages packed from the loop's floats (the tick's CDR, the pose's JSON)."""

cimport numpy as cnp
from cpython.bytes cimport PyBytes_AS_STRING, PyBytes_FromStringAndSize
from libc.math cimport copysign, fabs, isfinite, rint
from libc.stdio cimport snprintf

from vsqp_link._arrays cimport _data

cnp.import_array()


def rounded(tuple sources, tuple into=None):
    """Each array of ``sources`` (C-contiguous float64) rounded to float32, back in
    float64: into the arrays of ``into`` (as many, each of its source's size), or into
    new arrays of the sources' shapes; the tuple of them."""
    cdef Py_ssize_t k, i, size
    cdef double* src
    cdef double* dst
    cdef cnp.ndarray a, b
    if into is not None and len(into) != len(sources):
        raise ValueError(f"rounded: {len(sources)} sources, {len(into)} outputs")
    out = []
    for k in range(len(sources)):
        a = <cnp.ndarray?> sources[k]
        size = cnp.PyArray_SIZE(a)
        src = _data(a, size, False)
        if into is None:
            b = cnp.PyArray_SimpleNew(cnp.PyArray_NDIM(a), cnp.PyArray_DIMS(a), cnp.NPY_DOUBLE)
        else:
            b = <cnp.ndarray?> into[k]
        dst = _data(b, size, True)
        _single(src, dst, size)
        out.append(b)
    return tuple(out)


cdef void _single(const double* src, double* dst, Py_ssize_t size) noexcept nogil:
    """``size`` doubles rounded to float32 and back (for a caller in C too)."""
    cdef Py_ssize_t i
    for i in range(size):
        dst[i] = <double> (<float> src[i])


def round_command(cnp.ndarray u_, cnp.ndarray c_min_, cnp.ndarray scale_,
                  cnp.ndarray u_min_, cnp.ndarray out_):
    """Motor commands (B, n) [pprz] after the round trip through normalised float32
    controls: ``c = float32(c_min + (u - u_min) / scale)``, ``u_min + (c - c_min) scale``
    (the arithmetic of ``Airframe.controls_from_pprz`` and back, so the same bits)."""
    cdef Py_ssize_t n = cnp.PyArray_SIZE(c_min_)
    cdef Py_ssize_t size = cnp.PyArray_SIZE(u_)
    cdef double* u = _data(u_, size, False)
    cdef double* c_min = _data(c_min_, n, False)
    cdef double* scale = _data(scale_, n, False)
    cdef double* u_min = _data(u_min_, n, False)
    cdef double* out = _data(out_, size, True)
    _command(u, c_min, scale, u_min, out, size, n)


cdef void _command(const double* u, const double* c_min, const double* scale,
                   const double* u_min, double* out, Py_ssize_t size,
                   Py_ssize_t n) noexcept nogil:
    """:func:`round_command` on the arrays' data (``size`` commands, ``n`` a vehicle),
    for a caller in C too."""
    cdef Py_ssize_t i, j
    cdef double c
    for i in range(size):
        j = i % n
        c = <double> (<float> (c_min[j] + (u[i] - u_min[j]) / scale[j]))
        out[i] = u_min[j] + (c - c_min[j]) * scale[j]


cdef Py_ssize_t _float_count(tuple sources) except -1:
    cdef Py_ssize_t k, total = 0
    for k in range(len(sources)):
        total += cnp.PyArray_SIZE(<cnp.ndarray> sources[k])
    return total


cdef inline double _to_even(double y) noexcept nogil:
    """``rint(y)`` in the default rounding mode (to nearest, ties to even), inlined: below
    2^51, adding and taking away 1.5 * 2^52 leaves no bits below the unit (IEEE double
    arithmetic, as x86-64's SSE2 and aarch64 do it, without -ffast-math), and the sign
    is put back so that -0.3 gives -0.0 as ``rint`` does; above, or not finite, ``rint``
    itself (a libm call)."""
    if fabs(y) < 2251799813685248.0:
        return copysign((fabs(y) + 6755399441055744.0) - 6755399441055744.0, y)
    return rint(y)


cdef int _pack_floats(tuple sources, float* dst, const double* scale,
                      Py_ssize_t count) except -1:
    """The elements of the arrays of ``sources`` (C-contiguous float64), one array
    after the other, rounded to nearest float32 into ``dst``; with ``scale`` (or NULL:
    ``count`` scales of powers of two, then their ``count`` inverses), each element
    whose scale is not 0 first rounded to the nearest multiple of its inverse
    (``rint(x * scale) * inverse``: exact but for ``rint``'s rounding, to nearest with
    ties to even)."""
    cdef Py_ssize_t k, i, size
    cdef double* src
    cdef double s
    for k in range(len(sources)):
        size = cnp.PyArray_SIZE(<cnp.ndarray> sources[k])
        src = _data(sources[k], size, False)
        if scale == NULL:
            for i in range(size):
                dst[i] = <float> src[i]
        else:
            for i in range(size):
                s = scale[i]
                dst[i] = <float> (_to_even(src[i] * s) * scale[count + i] if s != 0.0 else src[i])
            scale += size
        dst += size
    return 0


def float32_message(bytes header, long long time_us, tuple sources, Py_ssize_t count,
                    bytes tail, cnp.ndarray scales=None):
    """One CDR message of float32 values in one pass: the 4-byte encapsulation
    ``header``, the stamp of ``time_us`` (``sec`` and ``nanosec``, as ``divmod`` splits
    it), the elements of the arrays of
    ``sources`` (C-contiguous float64, one array after the other, ``count`` in all, each
    rounded to nearest float32, as the wire rounds), then ``tail`` (the message's
    bools and strings, already packed). ``scales`` (optional, float64 (2, ``count``):
    each element's scale, a power of two or 0, and its inverse): each element whose
    scale is not 0 is first rounded to the nearest multiple of the inverse
    (``CdrLayout.scales``: the schema's resolutions)."""
    cdef const double* scale = NULL
    if scales is not None:
        if cnp.PyArray_SIZE(scales) != 2 * count:
            raise ValueError(f"expected 2 x {count} scales, got {cnp.PyArray_SIZE(scales)}")
        scale = _data(scales, 2 * count, False)
    return _message(header, time_us, sources, count, tail, scale)


cdef bytes _message(bytes header, long long time_us, tuple sources, Py_ssize_t count,
                    bytes tail, const double* scale):
    """:func:`float32_message`, its scales' data given (or NULL)."""
    cdef Py_ssize_t i
    cdef long long sec = time_us / 1000000, usec = time_us - sec * 1000000
    if usec < 0:  # (floored, as divmod floors)
        sec -= 1
        usec += 1000000
    if not -2147483648 <= sec <= 2147483647:
        raise OverflowError(f"a CDR stamp holds int32 seconds, got {sec}")
    if len(header) != 4:
        raise ValueError("a CDR encapsulation header is 4 bytes")
    cdef Py_ssize_t total = _float_count(sources)
    if total != count:
        raise ValueError(f"expected {count} float32 values, got {total}")
    cdef Py_ssize_t tail_size = len(tail)
    cdef bytes out = PyBytes_FromStringAndSize(NULL, 12 + 4 * total + tail_size)
    cdef char* base = PyBytes_AS_STRING(out)
    cdef const char* head = header
    cdef const char* end = tail
    for i in range(4):
        base[i] = head[i]
    (<int*> (base + 4))[0] = <int> sec
    (<unsigned int*> (base + 8))[0] = <unsigned int> (usec * 1000)
    _pack_floats(sources, <float*> (base + 12), scale, count)
    base = base + 12 + 4 * total
    for i in range(tail_size):
        base[i] = end[i]
    return out


def pose_json(bytes template, long long sec, long long nsec, cnp.ndarray position_,
              cnp.ndarray attitude_):
    """The pose message of ``recorder._POSE`` from the first row of ``position`` (B, 3)
    and ``attitude`` (B, 4) ``[w, x, y, z]``, formatted by C's ``snprintf`` in one call:
    ``template`` holds two ``%lld`` (the stamp) then seven ``%.7g`` (x, y, z of the
    position, then x, y, z, w of the attitude), as Python's ``%`` writes them for every
    finite value; None when a value is not finite (JSON has no NaN: the caller writes
    null)."""
    cdef double* p = _data(position_, cnp.PyArray_SIZE(position_), False)
    cdef double* q = _data(attitude_, cnp.PyArray_SIZE(attitude_), False)
    if cnp.PyArray_SIZE(position_) < 3 or cnp.PyArray_SIZE(attitude_) < 4:
        raise ValueError("pose_json: expected a position of 3 and an attitude of 4 values")
    return _pose(template, sec, nsec, p, q)


cdef object _pose(bytes template, long long sec, long long nsec, const double* p,
                  const double* q):
    """:func:`pose_json` on the position's and the attitude's data."""
    cdef int i
    for i in range(3):
        if not isfinite(p[i]):
            return None
    for i in range(4):
        if not isfinite(q[i]):
            return None
    cdef char buf[512]
    cdef int n = snprintf(buf, sizeof(buf), template, sec, nsec, p[0], p[1], p[2],
                          q[1], q[2], q[3], q[0])
    if n < 0 or n >= <int> sizeof(buf):
        raise ValueError("pose_json: the message does not fit its buffer")
    return PyBytes_FromStringAndSize(buf, n)


cdef class TickWriter:
    """A recorded tick's messages in one call from C (the bridge's compiled tick,
    ``hil/_crossing.pyx``): every ``pose_every``-th tick the pose (as :func:`pose_json`),
    then the tick (as :func:`float32_message`), each handed to its channel's ``log``,
    to the live view, and to the recorder's ``written`` (its checks and counts), as the
    recorder's ``record_plant`` and ``record_command`` write them.

    ``rows``: for each of the loop's two frames, the tick's arrays in the schema's order
    (``McapRecorder`` builds them, its one definition); ``grounds``, ``positions``,
    ``attitudes``: each frame's ``on_ground``, position and attitude; ``tails``: the
    message's tail in the air, then on the ground; ``ticks``: the recorder's count of
    ticks (int64 (1,), shared with its Python path: one cadence of poses);
    ``topics`` and ``logs``: the pose's and the tick's channel and its ``log``;
    ``fallback``: the recorder's pose of a frame whose values are not all finite."""

    def __init__(self, tuple rows, tuple grounds, tuple positions, tuple attitudes,
                 bytes header, Py_ssize_t count, tuple tails, scales, bytes template,
                 long long pose_every, cnp.ndarray ticks, tuple topics, tuple logs, written,
                 live, fallback, tuple frames):
        cdef int k
        if (len(rows) != 2 or len(grounds) != 2 or len(tails) != 2 or len(logs) != 2
                or len(topics) != 2):
            raise ValueError("a tick writer takes two frames, tails, topics and logs")
        if pose_every < 1:
            raise ValueError("pose_every must be at least 1")
        for k in range(2):
            if _float_count(rows[k]) != count:
                raise ValueError(f"expected {count} float32 values a tick")
            self.ground[k] = <const unsigned char*> cnp.PyArray_DATA(<cnp.ndarray?> grounds[k])
            if cnp.PyArray_SIZE(grounds[k]) != 1 or cnp.PyArray_ITEMSIZE(grounds[k]) != 1:
                raise ValueError("the recorder logs one vehicle")
            self.position[k] = _data(positions[k], 3, False)
            self.attitude[k] = _data(attitudes[k], 4, False)
        self.scale = NULL
        if scales is not None:
            self.scale = _data(scales, 2 * count, False)
        if (cnp.PyArray_TYPE(ticks) != cnp.NPY_INT64 or cnp.PyArray_SIZE(ticks) != 1
                or not cnp.PyArray_ISWRITEABLE(ticks)):
            raise ValueError("the count of ticks is one writable int64")
        self.ticks = <cnp.int64_t*> cnp.PyArray_DATA(ticks)
        self.rows, self.tails, self.logs, self.frames = rows, tails, logs, frames
        self.topics = topics
        self.header, self.template, self.count = header, template, count
        self.scales, self.ticks_, self.pose_every = scales, ticks, pose_every
        self.written, self.live, self.fallback = written, live, fallback
        self.keep = (grounds, positions, attitudes)

    def write(self, int parity, long long time_us):
        """The tick at ``time_us`` of frame ``parity``."""
        self._write(parity & 1, time_us)

    cdef int _write(self, int parity, long long time_us) except -1:
        cdef long long sec = time_us // 1000000
        cdef long long t_ns = time_us * 1000
        if self.ticks[0] % self.pose_every == 0:
            data = _pose(self.template, sec, (time_us - sec * 1000000) * 1000,
                         self.position[parity], self.attitude[parity])
            if data is None:  # (a value not finite: the recorder's text, its null)
                data = self.fallback(time_us, self.frames[parity])
            self._hand(0, t_ns, data)
        self.ticks[0] += 1
        data = _message(self.header, time_us, self.rows[parity], self.count,
                        self.tails[1 if self.ground[parity][0] else 0], self.scale)
        self._hand(1, t_ns, data)
        return 0

    cdef int _hand(self, int which, long long t_ns, data) except -1:
        self.logs[which](data, t_ns)
        if self.live is not None:
            self.live.publish(self.topics[which], t_ns, data)
        self.written()
        return 0
