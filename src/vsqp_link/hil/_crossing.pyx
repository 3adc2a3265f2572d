# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""A control tick of loopback in one call: the IMU's sample, the wire's rounding of it,
the law, the wire's rounding of its commands, and the plant's steps to the next tick.

The bridge's loop (``hil/bridge.py``, ``Bridge.fly``) calls :meth:`Crossing.tick` once a
tick where the flight controller is the in-process one; everything else of a tick
(events, observers, sinks, the clock) stays in the loop. No equation is written here:
each part is its kernel's own C (``plant/_kernel.pyx``, ``control/_kernel.pyx``,
``hil/_wire.pyx``), called on the data of the run's arrays, checked once when the
crossing is made rather than on every call. What the loop paid a tick in Python between
the kernels (about a dozen calls, forty array checks) is one call.

The arrays are the loop's two frames (``bridge._Frame``), which the ticks alternate
between: a tick reads frame ``k & 1`` and writes the state of the next into the other.
"""

cimport numpy as cnp

from vsqp_link._arrays cimport _data, _flags
from vsqp_link.control._kernel cimport ControlKernel
from vsqp_link.hil._wire cimport _command, _single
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
    cdef tuple law_arrays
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
            keep += [state, truth, packet, sent]
        self.keep = tuple(keep)
        self.packets = (frames[0][2], frames[1][2])
        self.sents = (frames[0][3], frames[1][3])

    def bind(self, ControlKernel law, cnp.ndarray u_c, cnp.ndarray internals):
        """The law that answers the ticks from now on, and its controller's arrays for
        the commands (B, n) and the internals (B, 4 m + 2 n)."""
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
        frame. The packets' ``time_us`` are set; the rest of the packet that the wire
        carries is the frame's from the start."""
        cdef Py_ssize_t B = self.B, n = self.n
        cdef ControlKernel law = self.law
        if law is None:
            raise ValueError("bind() a law before the first tick")
        cdef _Side* s = &self.sides[parity & 1]
        cdef _Side* t = &self.sides[(parity & 1) ^ 1]
        cdef double* u_c = self.u_c
        cdef double* ref_values = _data(reference.values, law.m, False)
        cdef unsigned char* ref_active = _flags(reference.active, law.m, False)
        cdef double* outer = _data(reference.outer, 6, False)
        cdef unsigned char* outer_active = _flags(reference.outer_active, 6, False)
        cdef const double* draws = NULL
        cdef const double* held = u_c
        if self.n_draws:
            row = self.draws(B, n)
            draws = _data(row, self.n_draws, False)
        # 1. the sample at t_k, as the wire carries it
        _imu(B, n, s.force, s.w, s.u, self.accel_bias, self.gyro_bias, draws, self.imu_noisy,
             self.sigma, self.motor_sigma, s.accel, s.gyro, s.motors)
        self.packets[parity & 1].time_us = time_us
        if self.round_packet:
            _single(s.accel, s.sent_accel, 3 * B)
            _single(s.gyro, s.sent_gyro, 3 * B)
            _single(s.q, s.sent_attitude, 4 * B)
            _single(s.p, s.sent_position, 3 * B)
            _single(s.v, s.sent_velocity, 3 * B)
            self.sents[parity & 1].time_us = time_us
        # 2. the law's answer, and its way back over the wire
        law._update(s.sent_accel, s.sent_gyro, s.sent_attitude, s.sent_position,
                    s.sent_velocity, ref_values, ref_active, outer, outer_active, u_c,
                    self.internals)
        if self.wired != NULL:
            _command(u_c, self.c_min, self.scale, self.u_min, self.wired, n * B, n)
            held = self.wired
        # 3. the plant to t_{k+1}, the commands held
        self.plant._step(B, self.substeps, s.p, s.v, s.q, s.w, s.u, held, s.ground, t.p, t.v,
                         t.q, t.w, t.u, t.command, t.ground, t.force, t.alpha, t.u_dot,
                         t.outputs)
