# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""A control tick of loopback in one call: the IMU's sample, the wire's rounding of it,
the law, the wire's rounding of its commands, and the plant's steps to the next tick.

The bridge's loop (``hil/bridge.py``, ``Bridge.fly``) calls :meth:`Crossing.tick` once a
tick where the flight controller is the in-process one; everything else of a tick
(events, observers, sinks, the clock) stays in the loop. No equation is written here:
each part is its kernel's own C (``plant/_kernel.pyx``, ``control/_kernel.pyx``,
``_wire.pyx``), called on the data of the run's arrays, checked once when the
crossing is made rather than on every call. What the loop paid a tick in Python between
the kernels (about a dozen calls, forty array checks) is one call.

The arrays are the loop's two frames (``bridge._Frame``), which the ticks alternate
between: a tick reads frame ``k & 1`` and writes the state of the next into the other.
"""

cimport numpy as cnp

from vsqp_link._arrays cimport _data, _flags, _int64s
from vsqp_link.analysis._kernel cimport _count_at_limit, _observe, _remember
from vsqp_link.control._kernel cimport ControlKernel
from vsqp_link._wire cimport TickWriter, _command, _single
from vsqp_link.plant._kernel cimport PlantKernel, _imu

cnp.import_array()


cdef struct _Side:
    # one frame's state (read), truth at it, sample and the packet the law gets
    double* p
    double* v
    double* q
    double* w
    double* u
    double* command
    unsigned char* ground
    double* force
    double* alpha
    double* u_dot
    double* outputs
    double* accel
    double* gyro
    double* motors
    # the packet as the wire carries it (the sample's own arrays without a wire)
    double* sent_accel
    double* sent_gyro
    double* sent_attitude
    double* sent_position
    double* sent_velocity


cdef struct _Reference:
    # the reference of a tick, as the law takes it (the caller holds its arrays)
    const double* values
    const unsigned char* active
    const double* outer
    const unsigned char* outer_active


cdef struct _Open:
    # an open step of the step observer (``analysis/steps.py``, ``_Open``)
    Py_ssize_t W
    int j
    double sign, prev_t, start
    const double* y0
    double* peak
    double* rise
    const double* target
    double* prev_y
    cnp.int64_t* at_limit


cdef enum:
    _MAX_STEPS = 16  # steps open at once in a segment (a sequence's overlap on distinct axes)


cdef class Crossing:
    """The compiled tick of one run (module docstring).

    Parameters
    ----------
    plant : PlantKernel
        The plant's kernel (``Plant._kernel``), ``substeps`` plant steps a tick.
    imu : tuple
        ``Imu.kernel_arguments(B)``: the biases (B, 3) each, whether the IMU is noisy,
        its six sigmas, the motors' sigma, and the callable of a sample's draws (or
        None without noise).
    frames : tuple of two tuples
        Each frame's ``(state, truth, packet, sent)``, as ``bridge._Frame`` holds them
        (``sent`` is ``packet`` without a wire).
    wire : tuple or None
        ``(c_min, scale, u_min)`` of ``SingleWire`` to round the packet and the
        commands as MAVLink carries them; None: doubles.
    wired : numpy.ndarray or None
        Where the commands, rounded by the wire, go (B, n); None: the commands are not
        rounded (no wire, or a flight controller that answers in wire units).
    """

    cdef PlantKernel plant
    cdef int substeps
    cdef Py_ssize_t B, n
    cdef _Side sides[2]
    cdef tuple keep  # the arrays the pointers point into
    cdef tuple packets, sents
    cdef const double* accel_bias
    cdef const double* gyro_bias
    cdef const double* sigma
    cdef bint imu_noisy
    cdef double motor_sigma
    cdef object draws
    cdef Py_ssize_t n_draws
    cdef bint round_packet
    cdef const double* c_min
    cdef const double* scale
    cdef const double* u_min
    cdef double* wired
    cdef ControlKernel law
    cdef tuple law_arrays, writers
    cdef readonly Py_ssize_t done
    """The ticks the last :meth:`run` flew (all of them, unless it raised)."""
    cdef double* u_c
    cdef double* internals

    def __init__(self, PlantKernel plant, int substeps, tuple imu, tuple frames, wire,
                 wired):
        cdef int k
        cdef object state, truth, packet, sent
        self.plant, self.substeps = plant, substeps
        state = frames[0][0]
        self.B, self.n = state.motors_pprz.shape
        B, n = self.B, self.n
        accel_bias, gyro_bias, noisy, sigma, motor_sigma, draws = imu
        self.accel_bias = _data(accel_bias, 3 * B, False)
        self.gyro_bias = _data(gyro_bias, 3 * B, False)
        self.imu_noisy, self.sigma = noisy, _data(sigma, 6, False)
        self.motor_sigma = motor_sigma
        self.draws = draws
        self.n_draws = (6 * B if noisy else 0) + (n * B if motor_sigma > 0 else 0)
        self.round_packet = wire is not None
        keep = [accel_bias, gyro_bias, sigma]
        if wire is not None:
            c_min, scale, u_min = wire
            self.c_min, self.scale = _data(c_min, n, False), _data(scale, n, False)
            self.u_min = _data(u_min, n, False)
            keep += [c_min, scale, u_min]
        self.writers = ()
        self.wired = NULL
        if wired is not None:
            if wire is None:
                raise ValueError("commands rounded by a wire need its constants")
            self.wired = _data(wired, n * B, True)
            keep.append(wired)
        for k in range(2):
            state, truth, packet, sent = frames[k]
            s = &self.sides[k]
            s.p = _data(state.position_ned_m, 3 * B, True)
            s.v = _data(state.velocity_ned_m_s, 3 * B, True)
            s.q = _data(state.attitude, 4 * B, True)
            s.w = _data(state.rates_rad_s, 3 * B, True)
            s.u = _data(state.motors_pprz, n * B, True)
            s.command = _data(state.command_pprz, n * B, True)
            s.ground = _flags(state.on_ground, B, True)
            s.force = _data(truth.specific_force_m_s2, 3 * B, True)
            s.alpha = _data(truth.angular_accel_rad_s2, 3 * B, True)
            s.u_dot = _data(truth.motor_rate_pprz_s, n * B, True)
            s.outputs = _data(truth.outputs, 4 * B, True)
            s.accel = _data(packet.accel, 3 * B, True)
            s.gyro = _data(packet.gyro, 3 * B, True)
            s.motors = _data(packet.motors_pprz, n * B, True)
            s.sent_accel = _data(sent.accel, 3 * B, True)
            s.sent_gyro = _data(sent.gyro, 3 * B, True)
            s.sent_attitude = _data(sent.attitude, 4 * B, True)
            s.sent_position = _data(sent.position_ned_m, 3 * B, True)
            s.sent_velocity = _data(sent.velocity_ned_m_s, 3 * B, True)
            if (wire is None) != (sent is packet):
                raise ValueError("the packet the law gets is the sample's own without a wire")
            # the arrays themselves, not their holders: an array a holder let go of
            # stays where the pointers point
            keep += [*state.arrays(), truth.specific_force_m_s2, truth.angular_accel_rad_s2,
                     truth.motor_rate_pprz_s, truth.outputs, packet.accel, packet.gyro,
                     packet.motors_pprz, sent.accel, sent.gyro, sent.attitude,
                     sent.position_ned_m, sent.velocity_ned_m_s]
        self.keep = tuple(keep)
        self.packets = (frames[0][2], frames[1][2])
        self.sents = (frames[0][3], frames[1][3])

    def bind(self, ControlKernel law, cnp.ndarray u_c, cnp.ndarray internals,
             tuple writers=()):
        """The law that answers the ticks from now on, and its controller's arrays for
        the commands (B, n) and the internals (B, 4 m + 2 n); ``writers``: the
        recorders' compiled writers (``McapRecorder.tick_writer``), which each tick of
        :meth:`tick` writes with."""
        for w in writers:
            if not isinstance(w, TickWriter):
                raise TypeError("a writer of the ticks is a TickWriter")
        self.writers = writers
        cdef Py_ssize_t B = self.B, n = self.n
        if law.B != B or law.n != n:
            raise ValueError(f"a law of {law.B} x {law.n} for a run of {B} x {n}")
        self.u_c = _data(u_c, n * B, True)
        self.internals = _data(internals, (4 * law.m + 2 * n) * B, True)
        self.law = law
        self.law_arrays = (u_c, internals)

    def tick(self, int parity, long long time_us, reference):
        """The tick at ``time_us`` from frame ``parity``: the sample, the answer of the
        law :meth:`bind` gave to ``reference`` (a ``Reference``: values, active, outer,
        outer_active) into its controller's arrays, the plant's steps into the other
        frame, then the bound writers' messages of the tick. The packets' ``time_us``
        are set; the rest of the packet that the wire carries is the frame's from the
        start."""
        cdef _Reference r = self._reference(reference)
        self._tick(parity & 1, &r)
        self._stamp(parity & 1, time_us)
        for w in self.writers:  # (the frame read: the plant wrote the other)
            (<TickWriter> w)._write(parity & 1, time_us)

    def run(self, int parity, long long time_us, long long tick_us, Py_ssize_t ticks,
            reference, tuple observer):
        """``ticks`` ticks from frame ``parity`` at ``time_us``, ``tick_us`` apart, with
        ``reference`` held, each observed as the step observer observes a tick before
        its answer and counts its commands after it, then written by the bound writers:
        a segment of a run whose only sinks are those writers, with no event between
        its ticks, in one call.

        ``observer``: ``StepObserver.segment()``'s rings (outputs, rates, times, with
        rates, cursor) and open steps (each ``(y0, peak, rise, target, prev_y, j, sign,
        prev_t, start_us, at_limit)``), and the commands' limits (n,) each. The arrays
        are written as :meth:`StepObserver.observe` and :meth:`~StepObserver.command`
        write them; the steps' ``prev_t`` and tick counts are the caller's to move on
        (``StepObserver.segment_done``)."""
        cdef Py_ssize_t B = self.B, n = self.n, k, i, S, W
        self.done = 0
        cdef _Reference r = self._reference(reference)
        outputs_ring, rates_ring, times_, with_rates_, cursor_, steps, lower_, upper_ = observer
        S = cnp.PyArray_DIM(<cnp.ndarray?> outputs_ring, 0)
        if (cnp.PyArray_NDIM(outputs_ring) != 3 or cnp.PyArray_DIM(outputs_ring, 1) != B
                or cnp.PyArray_SIZE(times_) != S or cnp.PyArray_SIZE(with_rates_) != S
                or cnp.PyArray_SIZE(cursor_) != 1):
            raise ValueError(f"the observer's rings are not of {B} vehicles")
        cdef double* y_ring = _data(outputs_ring, S * B * 4, True)
        cdef double* w_ring = _data(rates_ring, S * B * 3, True)
        cdef cnp.int64_t* times = _int64s(times_, S)
        cdef cnp.int64_t* cursor = _int64s(cursor_, 1)
        cdef unsigned char* with_rates = _flags(with_rates_, S, True)
        cdef const double* lower = _data(lower_, n, False)
        cdef const double* upper = _data(upper_, n, False)
        cdef Py_ssize_t m = len(steps)
        if m > _MAX_STEPS:
            raise ValueError(f"at most {_MAX_STEPS} steps open at once in a segment")
        cdef _Open opens[_MAX_STEPS]
        for i in range(m):
            y0, peak, rise, target, prev_y, j, sign, prev_t, start_us, at_limit = steps[i]
            W = cnp.PyArray_DIM(<cnp.ndarray?> y0, 1)
            opens[i].W, opens[i].j = W, j
            if not (4 <= W <= 7 and 0 <= j < W):
                raise ValueError("a step's signals: (B, 4 to 7), its axis among them")
            opens[i].y0 = _data(y0, W * B, False)
            opens[i].peak = _data(peak, 4 * B, True)
            opens[i].rise = _data(rise, B, True)
            opens[i].target = _data(target, B, False)
            opens[i].prev_y = _data(prev_y, B, True)
            opens[i].at_limit = _int64s(at_limit, B)
            opens[i].sign, opens[i].prev_t, opens[i].start = sign, prev_t, start_us
        if not 0 <= cursor[0] < S:
            raise ValueError(f"the observer's cursor {cursor[0]} is outside 0 to {S}")
        cdef const double* held
        cdef long long t
        cdef _Side* side
        # the rings hold the last S ticks: a segment's earlier ticks would be written over
        # within it, so they are not written, and the cursor moves past their slots first
        # (the rings end as the segment's ticks one by one leave them)
        cdef Py_ssize_t unkept = ticks - S if ticks > S else 0
        cursor[0] = (cursor[0] + unkept) % S
        for k in range(ticks):
            t = time_us + k * tick_us
            side = &self.sides[(parity + k) & 1]
            if k >= unkept:
                _remember(S, B, y_ring, w_ring, times, with_rates, cursor, t, side.outputs,
                          side.w)
            for i in range(m):
                _observe(B, side.outputs, 4, side.w, 3, opens[i].y0, opens[i].W,
                         opens[i].peak, opens[i].rise, opens[i].target, opens[i].prev_y,
                         opens[i].j, opens[i].sign, opens[i].prev_t, <double> t,
                         opens[i].start)
                opens[i].prev_t = <double> t
            held = self._tick((parity + k) & 1, &r)
            for i in range(m):
                _count_at_limit(B, n, held, lower, upper, opens[i].at_limit)
            for w in self.writers:  # (raising, a tick counts as not flown, as in the loop)
                (<TickWriter> w)._write((parity + k) & 1, t)
            self.done = k + 1
        if ticks > 0:  # the packets of the last two ticks, as the ticks leave them
            self._stamp((parity + ticks - 1) & 1, time_us + (ticks - 1) * tick_us)
            if ticks > 1:
                self._stamp((parity + ticks) & 1, time_us + (ticks - 2) * tick_us)

    cdef _Reference _reference(self, reference) except *:
        cdef ControlKernel law = self.law
        if law is None:
            raise ValueError("bind() a law before the first tick")
        cdef _Reference r
        r.values = _data(reference.values, law.m, False)
        r.active = _flags(reference.active, law.m, False)
        r.outer = _data(reference.outer, 6, False)
        r.outer_active = _flags(reference.outer_active, 6, False)
        return r

    cdef void _stamp(self, int parity, long long time_us) except *:
        self.packets[parity].time_us = time_us
        if self.round_packet:
            self.sents[parity].time_us = time_us

    cdef const double* _tick(self, int parity, _Reference* r) except NULL:
        """One tick from frame ``parity``; the commands the plant held (the wire's)."""
        cdef Py_ssize_t B = self.B, n = self.n
        cdef _Side* s = &self.sides[parity]
        cdef _Side* t = &self.sides[parity ^ 1]
        cdef double* u_c = self.u_c
        cdef const double* draws = NULL
        cdef const double* held = u_c
        if self.n_draws:
            row = self.draws(B, n)
            draws = _data(row, self.n_draws, False)
        # 1. the sample at t_k, as the wire carries it
        _imu(B, n, s.force, s.w, s.u, self.accel_bias, self.gyro_bias, draws, self.imu_noisy,
             self.sigma, self.motor_sigma, s.accel, s.gyro, s.motors)
        if self.round_packet:
            _single(s.accel, s.sent_accel, 3 * B)
            _single(s.gyro, s.sent_gyro, 3 * B)
            _single(s.q, s.sent_attitude, 4 * B)
            _single(s.p, s.sent_position, 3 * B)
            _single(s.v, s.sent_velocity, 3 * B)
        # 2. the law's answer, and its way back over the wire
        self.law._update(s.sent_accel, s.sent_gyro, s.sent_attitude, s.sent_position,
                         s.sent_velocity, r.values, r.active, r.outer, r.outer_active, u_c,
                         self.internals)
        if self.wired != NULL:
            _command(u_c, self.c_min, self.scale, self.u_min, self.wired, n * B, n)
            held = self.wired
        # 3. the plant to t_{k+1}, the commands held
        self.plant._step(B, self.substeps, s.p, s.v, s.q, s.w, s.u, held, s.ground, t.p, t.v,
                         t.q, t.w, t.u, t.command, t.ground, t.force, t.alpha, t.u_dot,
                         t.outputs)
        return held
