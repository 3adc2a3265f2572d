# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""The step observer's per-tick statistics (``analysis/steps.py``, ``StepObserver``),
every vehicle of the batch in one call: the peak deviation of each output, the time
the stepped output first reaches its rise target, and the ticks with a command at a
limit."""

cimport numpy as cnp
from libc.math cimport NAN, fabs, isnan
from libc.string cimport memcpy

from vsqp_link._arrays cimport _data, _flags, _int64s

cnp.import_array()


def observe(cnp.ndarray outputs_, cnp.ndarray y0_, cnp.ndarray peak_, cnp.ndarray rise_,
            cnp.ndarray target_, cnp.ndarray prev_y_, int j, double sign, double prev_t,
            double t, double start):
    """One tick of an open step, for signals (B, W) at ``t`` [us]: the four outputs,
    then (W = 7) the body rates. ``peak`` (B, 4) keeps each output's signed deviation
    from ``y0`` (B, W) of largest magnitude; ``rise`` (B,), NaN until the
    output ``j`` crosses ``target`` (B,) in the direction ``sign``, then the crossing's
    time after ``start`` [s], interpolated linearly between the previous tick
    (``prev_t``, ``prev_y``) and this one; ``prev_y`` becomes this tick's output ``j``."""
    cdef Py_ssize_t B = cnp.PyArray_DIM(outputs_, 0)
    cdef Py_ssize_t W = cnp.PyArray_DIM(outputs_, 1) if cnp.PyArray_NDIM(outputs_) == 2 else 0
    if W < 4 or not 0 <= j < W:
        raise ValueError(f"kernel argument: expected (B, W >= 4) signals and 0 <= j < W")
    cdef double* y = _data(outputs_, W * B, False)
    cdef double* y0 = _data(y0_, W * B, False)
    cdef double* peak = _data(peak_, 4 * B, True)
    cdef double* rise = _data(rise_, B, True)
    cdef double* target = _data(target_, B, False)
    cdef double* prev_y = _data(prev_y_, B, True)
    _observe(B, y, W, y + 4 if W > 4 else NULL, W, y0, W, peak, rise, target, prev_y, j, sign,
             prev_t, t, start)


cdef void _observe(Py_ssize_t B, const double* outputs, Py_ssize_t ow, const double* rates,
                   Py_ssize_t rw, const double* y0, Py_ssize_t W, double* peak, double* rise,
                   const double* target, double* prev_y, int j, double sign, double prev_t,
                   double t, double start) noexcept nogil:
    """:func:`observe` on the signals' data: vehicle ``b``'s outputs at ``outputs + ow
    b``, its body rates (for ``j`` >= 4) at ``rates + rw b``, ``y0`` (B, W)."""
    cdef Py_ssize_t b, i
    cdef double dev, yj, frac, crossing
    for b in range(B):
        for i in range(4):
            dev = outputs[ow * b + i] - y0[W * b + i]
            if fabs(dev) > fabs(peak[4 * b + i]):
                peak[4 * b + i] = dev
        yj = outputs[ow * b + j] if j < 4 else rates[rw * b + j - 4]
        if isnan(rise[b]) and sign * (yj - target[b]) >= 0:
            frac = (target[b] - prev_y[b]) / (1.0 if yj == prev_y[b] else yj - prev_y[b])
            if frac < 0.0:
                frac = 0.0
            elif frac > 1.0:
                frac = 1.0
            crossing = prev_t + frac * (t - prev_t)
            rise[b] = (crossing - start) * 1e-6
        prev_y[b] = yj


def count_at_limit(cnp.ndarray u_, cnp.ndarray lower_, cnp.ndarray upper_,
                   cnp.ndarray counts_):
    """Add one to ``counts`` (B,) int64 for each vehicle with a command of ``u`` (B, n)
    at or beyond a limit ``lower`` / ``upper`` (n,)."""
    cdef Py_ssize_t B = cnp.PyArray_DIM(u_, 0), n = cnp.PyArray_DIM(u_, 1)
    cdef double* u = _data(u_, n * B, False)
    cdef double* lower = _data(lower_, n, False)
    cdef double* upper = _data(upper_, n, False)
    _count_at_limit(B, n, u, lower, upper, _int64s(counts_, B))


cdef void _count_at_limit(Py_ssize_t B, Py_ssize_t n, const double* u, const double* lower,
                          const double* upper, cnp.int64_t* counts) noexcept nogil:
    """:func:`count_at_limit` on the arrays' data."""
    cdef Py_ssize_t b, i
    for b in range(B):
        for i in range(n):
            if u[n * b + i] <= lower[i] or u[n * b + i] >= upper[i]:
                counts[b] += 1
                break


def remember(tuple rings, long long time_us, cnp.ndarray outputs_, rates_):
    """Copy one tick's outputs (B, 4) and body rates (B, 3) at ``time_us`` into the
    observer's ``rings``: the row ``cursor[0]`` of the rings (S, B, 4) and (S, B, 3) of
    the last ticks (NaN rates where ``rates`` is None), the time into ``times`` (S,)
    int64, whether rates came into ``with_rates`` (S,) bytes, and move ``cursor`` (1,)
    int64 on, wrapping at S (``rings`` is ``(outputs, rates, times, with_rates,
    cursor)``): the observer keeps values, not the arrays the loop writes again next
    tick."""
    if len(rings) != 5:
        raise ValueError("kernel argument: expected rings (outputs, rates, times, flags, cursor)")
    cdef cnp.ndarray outputs_ring_ = <cnp.ndarray?> rings[0]
    cdef cnp.ndarray rates_ring_ = <cnp.ndarray?> rings[1]
    cdef Py_ssize_t S = cnp.PyArray_DIM(outputs_ring_, 0)
    cdef Py_ssize_t B = cnp.PyArray_DIM(outputs_, 0)
    if (cnp.PyArray_NDIM(outputs_ring_) != 3 or cnp.PyArray_NDIM(rates_ring_) != 3
            or cnp.PyArray_DIM(rates_ring_, 0) != S):
        raise ValueError("kernel argument: expected rings (S, B, 4), (S, B, 3)")
    cdef double* y_ring = _data(outputs_ring_, S * B * 4, True)
    cdef double* w_ring = _data(rates_ring_, S * B * 3, True)
    cdef cnp.int64_t* times = _int64s(rings[2], S)
    cdef cnp.int64_t* cursor = _int64s(rings[4], 1)
    cdef unsigned char* with_rates = _flags(rings[3], S, True)
    if not 0 <= cursor[0] < S:
        raise ValueError(f"kernel argument: cursor {cursor[0]} outside 0 to {S}")
    cdef double* y = _data(outputs_, 4 * B, False)
    cdef double* w = NULL if rates_ is None else _data(<cnp.ndarray?> rates_, 3 * B, False)
    _remember(S, B, y_ring, w_ring, times, with_rates, cursor, time_us, y, w)


cdef void _remember(Py_ssize_t S, Py_ssize_t B, double* y_ring, double* w_ring,
                    cnp.int64_t* times, unsigned char* with_rates, cnp.int64_t* cursor,
                    long long time_us, const double* y, const double* w) noexcept nogil:
    """:func:`remember` on the arrays' data (``w`` NULL: no rates)."""
    cdef Py_ssize_t slot = cursor[0], i
    memcpy(y_ring + slot * B * 4, y, 4 * B * sizeof(double))
    if w == NULL:
        for i in range(3 * B):
            w_ring[slot * B * 3 + i] = NAN
    else:
        memcpy(w_ring + slot * B * 3, w, 3 * B * sizeof(double))
    times[slot] = time_us
    with_rates[slot] = w != NULL
    cursor[0] = slot + 1 if slot + 1 < S else 0
