# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""The plant's equations, compiled, looping over the batch inside: its step and its
truth (for :class:`vsqp_link.plant.rigid_body.Plant`, whose docstring states them), the
IMU sample (for :class:`vsqp_link.plant.sensors.Imu`) and the extremes the abort limits
read. The only implementation; the tests hold it against closed forms and scipy.

Per vehicle and plant step ``dt``, command held (zero-order hold):

- motors: ``u' = u_c + (u - u_c) a`` with ``a = exp(-e dt)``, their mean over the step
  ``u_c + (u - u_c) m`` with ``m = (1 - a) / (e dt)`` (the exact first-order response);
  realistic motors take the spin-up or spin-down ``e`` and a rate limit;
- rates: the exact angular impulse of the motors over the step (``[u_mean, du] @
  impulse``), the gyroscopic term ``w x (I w)`` at the midpoint rate;
- attitude: ``q exp(w_mean dt / 2)``;
- translation: thrust from the mean motor state along body -z at the attitude of the
  start, gravity; the flat ground at z = 0 holds a vehicle pressed onto it.

The step is written in C, in ``_step4.h``: four vehicles at a time, one a lane of a
vector (built for AVX2 and for the baseline, chosen when the module loads), each lane
computing what a scalar step computes, to the bit. So is the truth of a state;
the IMU sample and the extremes are here.
"""

cimport numpy as cnp
from libc.math cimport acos, fabs, INFINITY, pow, sqrt
from libc.string cimport memcpy

from vsqp_link._arrays cimport _data, _flags, _matrix, _vector

cnp.import_array()


cdef extern from "_step4.h":
    void vsqp_steps(const vsqp_plant* k, int steps, int lanes, const double* p,
                    const double* v, const double* q, const double* w, const double* u,
                    const double* c, const unsigned char* ground, double* p_new,
                    double* v_new, double* q_new, double* w_new, double* u_new,
                    unsigned char* ground_new, double* force, double* alpha, double* u_dot,
                    double* outputs) noexcept nogil
    void vsqp_truths(const vsqp_plant* k, int lanes, const double* q, const double* w,
                     const double* u, const double* target, const unsigned char* ground,
                     double* force, double* alpha, double* u_dot, double* outputs) noexcept nogil


cdef class PlantKernel:
    """The constants of one airframe's plant (built by ``Plant``; its fields are
    declared in ``_kernel.pxd``)."""

    def __init__(self, double dt, double gravity, k_over_m, inv_inertia, gyro_coeff,
                 moment_u, moment_udot, a_up, a_down, m_up, m_down, e_up, e_down,
                 rate_limit, u_min, u_max, bint realistic, bint bench):
        self.k_over_m = k_over_m
        self.n = self.k_over_m.shape[0]
        if self.n > 64:  # (_step4.h holds a block's motors in arrays of 64)
            raise ValueError("the plant kernel takes at most 64 motors")
        self.inv_inertia, self.gyro_coeff = inv_inertia, gyro_coeff
        self.moment_u, self.moment_udot = moment_u, moment_udot
        self.a_up, self.a_down = a_up, a_down
        self.m_up, self.m_down, self.rate_limit = m_up, m_down, rate_limit
        self.e_up, self.e_down = e_up, e_down
        self.u_min, self.u_max = u_min, u_max
        self.consts.n, self.consts.realistic, self.consts.bench = self.n, realistic, bench
        self.consts.dt, self.consts.gravity = dt, gravity
        self.consts.k_over_m = &self.k_over_m[0]
        self.consts.inv_inertia = &self.inv_inertia[0]
        self.consts.gyro_coeff = &self.gyro_coeff[0]
        self.consts.moment_u = &self.moment_u[0, 0]
        self.consts.moment_udot = &self.moment_udot[0, 0]
        self.consts.a_up, self.consts.a_down = &self.a_up[0], &self.a_down[0]
        self.consts.m_up, self.consts.m_down = &self.m_up[0], &self.m_down[0]
        self.consts.e_up, self.consts.e_down = &self.e_up[0], &self.e_down[0]
        self.consts.rate_limit = &self.rate_limit[0]

    def advance(self, cnp.ndarray p_, cnp.ndarray v_, cnp.ndarray q_, cnp.ndarray w_,
                cnp.ndarray u_, cnp.ndarray u_cmd_, cnp.ndarray was_on_ground_, int steps):
        """:meth:`step` into new arrays, with the truth of the new state: the tuple
        ``(p, v, q, w, u, target, on_ground, force, alpha, u_dot, outputs)``, allocated
        here (cheaper than from Python)."""
        cdef cnp.npy_intp B = cnp.PyArray_DIM(p_, 0)
        p_new, v_new, w_new = _matrix(B, 3), _matrix(B, 3), _matrix(B, 3)
        force, alpha = _matrix(B, 3), _matrix(B, 3)
        q_new, outputs = _matrix(B, 4), _matrix(B, 4)
        u_new, target, u_dot = _matrix(B, self.n), _matrix(B, self.n), _matrix(B, self.n)
        on_ground = _vector(B, cnp.NPY_BOOL)
        self.step(p_, v_, q_, w_, u_, u_cmd_, was_on_ground_, p_new, v_new, q_new, w_new,
                  u_new, target, on_ground, steps, force, alpha, u_dot, outputs)
        return (p_new, v_new, q_new, w_new, u_new, target, on_ground, force, alpha, u_dot,
                outputs)

    cpdef step(self, cnp.ndarray p_, cnp.ndarray v_, cnp.ndarray q_, cnp.ndarray w_,
               cnp.ndarray u_, cnp.ndarray u_cmd_, cnp.ndarray was_on_ground_,
               cnp.ndarray p_new_, cnp.ndarray v_new_, cnp.ndarray q_new_, cnp.ndarray w_new_,
               cnp.ndarray u_new_, cnp.ndarray target_, cnp.ndarray on_ground_, int steps=1,
               force_=None, alpha_=None, u_dot_=None, outputs_=None):
        """``steps`` plant steps of every vehicle with ``u_cmd`` held, into the
        ``*_new`` arrays (all (B, .), C-contiguous; ``on_ground`` bytes); with ``force``,
        ``alpha``, ``u_dot`` and ``outputs``, also the truth of the new state (as
        :meth:`truth`)."""
        cdef Py_ssize_t B = cnp.PyArray_DIM(p_, 0)
        cdef int n = self.n
        cdef double* p = _data(p_, 3 * B, False)
        cdef double* v = _data(v_, 3 * B, False)
        cdef double* q = _data(q_, 4 * B, False)
        cdef double* w = _data(w_, 3 * B, False)
        cdef double* u = _data(u_, n * B, False)
        cdef double* u_cmd = _data(u_cmd_, n * B, False)
        cdef unsigned char* was_on_ground = _flags(was_on_ground_, B, False)
        cdef double* p_new = _data(p_new_, 3 * B, True)
        cdef double* v_new = _data(v_new_, 3 * B, True)
        cdef double* q_new = _data(q_new_, 4 * B, True)
        cdef double* w_new = _data(w_new_, 3 * B, True)
        cdef double* u_new = _data(u_new_, n * B, True)
        cdef double* target = _data(target_, n * B, True)
        cdef unsigned char* on_ground = _flags(on_ground_, B, True)
        cdef bint with_truth = force_ is not None
        cdef double* force = _data(force_, 3 * B, True) if with_truth else NULL
        cdef double* alpha = _data(alpha_, 3 * B, True) if with_truth else NULL
        cdef double* u_dot = _data(u_dot_, n * B, True) if with_truth else NULL
        cdef double* outputs = _data(outputs_, 4 * B, True) if with_truth else NULL
        self._step(B, steps, p, v, q, w, u, u_cmd, was_on_ground, p_new, v_new, q_new, w_new,
                   u_new, target, on_ground, force, alpha, u_dot, outputs)

    cdef void _step(self, Py_ssize_t B, int steps, const double* p, const double* v,
                    const double* q, const double* w, const double* u, const double* u_cmd,
                    const unsigned char* was_on_ground, double* p_new, double* v_new,
                    double* q_new, double* w_new, double* u_new, double* target,
                    unsigned char* on_ground, double* force, double* alpha, double* u_dot,
                    double* outputs) noexcept:
        """:meth:`step` on the arrays' data (``force`` NULL: no truth), for a caller in
        C (``hil/_crossing.pyx``) that has checked them once."""
        cdef int n = self.n
        cdef bint with_truth = force != NULL
        cdef Py_ssize_t b, b0, i
        cdef int lanes
        cdef double c
        cdef const double* u_min = &self.u_min[0]
        cdef const double* u_max = &self.u_max[0]
        for b in range(B):  # the commands held: clipped to the motors' range
            for i in range(n):
                c = u_cmd[n * b + i]
                target[n * b + i] = u_min[i] if c < u_min[i] else (u_max[i] if c > u_max[i] else c)
        for b0 in range(0, B, 4):  # four vehicles a block (_step4.h), the last block fewer
            lanes = <int> (B - b0 if B - b0 < 4 else 4)
            vsqp_steps(&self.consts, steps, lanes, p + 3 * b0, v + 3 * b0, q + 4 * b0,
                       w + 3 * b0, u + n * b0, target + n * b0, was_on_ground + b0,
                       p_new + 3 * b0, v_new + 3 * b0, q_new + 4 * b0, w_new + 3 * b0,
                       u_new + n * b0, on_ground + b0,
                       force + 3 * b0 if with_truth else NULL,
                       alpha + 3 * b0 if with_truth else NULL,
                       u_dot + n * b0 if with_truth else NULL,
                       outputs + 4 * b0 if with_truth else NULL)

    def truth(self, cnp.ndarray q_, cnp.ndarray w_, cnp.ndarray u_, cnp.ndarray target_,
              cnp.ndarray on_ground_, cnp.ndarray force_, cnp.ndarray alpha_,
              cnp.ndarray u_dot_, cnp.ndarray outputs_):
        """Specific force, angular acceleration, motor rates and the controlled outputs
        ``[a_z, p_dot, q_dot, r_dot]`` at an instant (B, .)."""
        cdef Py_ssize_t B = cnp.PyArray_DIM(q_, 0)
        cdef Py_ssize_t n = self.n
        cdef double* q = _data(q_, 4 * B, False)
        cdef double* w = _data(w_, 3 * B, False)
        cdef double* u = _data(u_, n * B, False)
        cdef double* target = _data(target_, n * B, False)
        cdef unsigned char* on_ground = _flags(on_ground_, B, False)
        cdef double* force = _data(force_, 3 * B, True)
        cdef double* alpha = _data(alpha_, 3 * B, True)
        cdef double* u_dot = _data(u_dot_, n * B, True)
        cdef double* outputs = _data(outputs_, 4 * B, True)
        cdef Py_ssize_t b0
        for b0 in range(0, B, 4):  # four vehicles a block (_step4.h), the last block fewer
            vsqp_truths(&self.consts, <int> (B - b0 if B - b0 < 4 else 4), q + 4 * b0,
                        w + 3 * b0, u + n * b0, target + n * b0, on_ground + b0,
                        force + 3 * b0, alpha + 3 * b0, u_dot + n * b0, outputs + 4 * b0)

    def extremes(self, cnp.ndarray q_, cnp.ndarray w_, cnp.ndarray p_, cnp.ndarray f_):
        """The batch's extremes the abort limits are held to: the largest tilt from
        level ``acos(R33)`` [rad], the largest body rate on any axis [rad/s], the
        largest acceleration relative to the ground ``|R f + g|`` [m/s^2] (from the
        specific force ``f``), and the lowest altitude ``-z`` [m]."""
        cdef Py_ssize_t B = cnp.PyArray_DIM(q_, 0), b, j
        cdef double* q = _data(q_, 4 * B, False)
        cdef double* w = _data(w_, 3 * B, False)
        cdef double* p = _data(p_, 3 * B, False)
        cdef double* f = _data(f_, 3 * B, False)
        cdef double tilt = 0.0, rate = 0.0, accel = 0.0, altitude = INFINITY
        cdef double r31, r32, r33, a0, a1, a2, x
        cdef double g = self.consts.gravity
        cdef double* qb
        for b in range(B):
            qb = q + 4 * b
            # the third row of R (body to NED): the body axes' downward components
            r31 = 2.0 * (qb[1] * qb[3] - qb[0] * qb[2])
            r32 = 2.0 * (qb[2] * qb[3] + qb[0] * qb[1])
            r33 = 1.0 - 2.0 * (qb[1] * qb[1] + qb[2] * qb[2])
            x = acos(-1.0 if r33 < -1.0 else (1.0 if r33 > 1.0 else r33))
            tilt = x if x > tilt else tilt
            for j in range(3):
                x = fabs(w[3 * b + j])
                rate = x if x > rate else rate
            # |R f + g|^2 = |f|^2 + g^2 + 2 g (R f)_z
            a0, a1, a2 = f[3 * b], f[3 * b + 1], f[3 * b + 2]
            x = a0 * a0 + a1 * a1 + a2 * a2 + g * g
            x += 2.0 * g * (r31 * a0 + r32 * a1 + r33 * a2)
            x = sqrt(x if x > 0.0 else 0.0)
            accel = x if x > accel else accel
            altitude = -p[3 * b + 2] if -p[3 * b + 2] < altitude else altitude
        return tilt, rate, accel, altitude



def imu_sample(cnp.ndarray force_, cnp.ndarray w_, cnp.ndarray u_, cnp.ndarray accel_bias_,
               cnp.ndarray gyro_bias_, cnp.ndarray draws_, bint imu_noisy, cnp.ndarray sigma_,
               double motor_sigma, cnp.ndarray accel_=None, cnp.ndarray gyro_=None,
               cnp.ndarray motors_=None):
    """The IMU and motor-speed samples ``(accel, gyro, motors)``, (B, .) arrays: truth
    plus bias plus noise, written into ``accel``, ``gyro`` and ``motors`` when given
    (all three), else into arrays made here. ``draws`` holds this sample's standard
    normal draws: with ``imu_noisy``, (B, 6) for the IMU (accelerometer x y z, gyro x y
    z) times ``sigma`` (6); then, with ``motor_sigma`` above 0, (B, n) for the motors
    times ``motor_sigma``."""
    cdef Py_ssize_t B = cnp.PyArray_DIM(u_, 0), n = cnp.PyArray_DIM(u_, 1)
    if accel_ is None and gyro_ is None and motors_ is None:
        accel_, gyro_, motors_ = _matrix(B, 3), _matrix(B, 3), _matrix(B, n)
    elif accel_ is None or gyro_ is None or motors_ is None:
        raise ValueError("imu_sample: give all three outputs or none")
    cdef bint motor_noisy = motor_sigma > 0
    cdef Py_ssize_t size = (6 * B if imu_noisy else 0) + (n * B if motor_noisy else 0)
    cdef double* force = _data(force_, 3 * B, False)
    cdef double* w = _data(w_, 3 * B, False)
    cdef double* u = _data(u_, n * B, False)
    cdef double* accel_bias = _data(accel_bias_, 3 * B, False)
    cdef double* gyro_bias = _data(gyro_bias_, 3 * B, False)
    cdef double* draws = _data(draws_, size, False) if size else NULL
    cdef double* sigma = _data(sigma_, 6, False)
    cdef double* accel = _data(accel_, 3 * B, True)
    cdef double* gyro = _data(gyro_, 3 * B, True)
    cdef double* motors = _data(motors_, n * B, True)
    _imu(B, n, force, w, u, accel_bias, gyro_bias, draws, imu_noisy, sigma, motor_sigma,
         accel, gyro, motors)
    return accel_, gyro_, motors_


cdef void _imu(Py_ssize_t B, Py_ssize_t n, const double* force, const double* w,
               const double* u, const double* accel_bias, const double* gyro_bias,
               const double* draws, bint imu_noisy, const double* sigma, double motor_sigma,
               double* accel, double* gyro, double* motors) noexcept:
    """:func:`imu_sample` on the arrays' data, for a caller in C that has checked them
    (``draws`` NULL where there is no noise)."""
    cdef bint motor_noisy = motor_sigma > 0
    cdef const double* motor_draws = draws + (6 * B if imu_noisy else 0)
    cdef Py_ssize_t b, j
    # (each case a loop of its own: the noiseless ones run over the flat arrays)
    if imu_noisy:
        for b in range(B):
            for j in range(3):
                accel[3 * b + j] = force[3 * b + j] + accel_bias[3 * b + j]
                gyro[3 * b + j] = w[3 * b + j] + gyro_bias[3 * b + j]
                accel[3 * b + j] = accel[3 * b + j] + draws[6 * b + j] * sigma[j]
                gyro[3 * b + j] = gyro[3 * b + j] + draws[6 * b + 3 + j] * sigma[3 + j]
    else:
        for j in range(3 * B):
            accel[j] = force[j] + accel_bias[j]
            gyro[j] = w[j] + gyro_bias[j]
    if motor_noisy:
        for j in range(n * B):
            motors[j] = u[j] + motor_draws[j] * motor_sigma
    else:
        memcpy(motors, u, n * B * sizeof(double))


def navigation_sample(cnp.ndarray q_, cnp.ndarray p_, cnp.ndarray v_, cnp.ndarray draws_,
                      cnp.ndarray sigma_, cnp.ndarray mag_ned_, cnp.ndarray home_):
    """The navigation sensors of a batch, arrays made here: ``(mag (B, 3), pressure_hpa,
    pressure_altitude_m, temperature_c, latitude_deg, longitude_deg, gps_altitude_m (B,)
    each, gps_velocity (B, 3))``.

    - magnetometer: the NED field ``mag_ned`` in body axes, ``R(q)^T m``, each entry of
      ``R`` a homogeneous quadratic form of ``q``;
    - barometer: the altitude ``alt0 - z`` and the ISA troposphere at it: ``1013.25 (1 -
      2.25577e-5 h)^5.25588`` hPa, ``15 - 0.0065 h`` degC (the temperature at the true
      altitude, the pressure at the noisy one);
    - GPS: the flat-earth map about home (:func:`geodetic`) of the position, and the
      velocity.

    ``draws`` (B, 10) are standard normal (or empty: no noise), times ``sigma``
    (magnetometer x y z, barometer, GPS position N E D, GPS velocity N E D), added to
    each. ``home`` is ``(lat0, lon0, alt0, deg per m north, deg per m east)``."""
    cdef Py_ssize_t B = cnp.PyArray_DIM(q_, 0), b, j
    cdef double* q = _data(q_, 4 * B, False)
    cdef double* p = _data(p_, 3 * B, False)
    cdef double* v = _data(v_, 3 * B, False)
    cdef bint noisy = cnp.PyArray_SIZE(draws_) > 0
    cdef double* draws = _data(draws_, 10 * B, False) if noisy else NULL
    cdef double* sigma = _data(sigma_, 10, False)
    cdef double* m = _data(mag_ned_, 3, False)
    cdef double* home = _data(home_, 5, False)
    mag_, vel_ = _matrix(B, 3), _matrix(B, 3)
    pressure_, baro_, temperature_ = _vector(B), _vector(B), _vector(B)
    lat_, lon_, alt_ = _vector(B), _vector(B), _vector(B)
    cdef double* mag = <double*> cnp.PyArray_DATA(mag_)
    cdef double* vel = <double*> cnp.PyArray_DATA(vel_)
    cdef double* pressure = <double*> cnp.PyArray_DATA(pressure_)
    cdef double* baro = <double*> cnp.PyArray_DATA(baro_)
    cdef double* temperature = <double*> cnp.PyArray_DATA(temperature_)
    cdef double* lat = <double*> cnp.PyArray_DATA(lat_)
    cdef double* lon = <double*> cnp.PyArray_DATA(lon_)
    cdef double* alt = <double*> cnp.PyArray_DATA(alt_)
    cdef double w, x, y, z, altitude, h
    cdef double pos[3]
    cdef double* noise
    for b in range(B):
        w, x, y, z = q[4 * b], q[4 * b + 1], q[4 * b + 2], q[4 * b + 3]
        # (R^T m)_i = sum_j R[j, i] m_j
        mag[3 * b] = ((w * w + x * x - y * y - z * z) * m[0] + 2.0 * (x * y + w * z) * m[1]
                      + 2.0 * (x * z - w * y) * m[2])
        mag[3 * b + 1] = (2.0 * (x * y - w * z) * m[0] + (w * w - x * x + y * y - z * z) * m[1]
                          + 2.0 * (y * z + w * x) * m[2])
        mag[3 * b + 2] = (2.0 * (x * z + w * y) * m[0] + 2.0 * (y * z - w * x) * m[1]
                          + (w * w - x * x - y * y + z * z) * m[2])
        altitude = home[2] - p[3 * b + 2]
        h = altitude
        for j in range(3):
            pos[j] = p[3 * b + j]
            vel[3 * b + j] = v[3 * b + j]
        if noisy:
            noise = draws + 10 * b
            for j in range(3):
                mag[3 * b + j] = mag[3 * b + j] + noise[j] * sigma[j]
                pos[j] = pos[j] + noise[4 + j] * sigma[4 + j]
                vel[3 * b + j] = vel[3 * b + j] + noise[7 + j] * sigma[7 + j]
            h = altitude + noise[3] * sigma[3]
        baro[b] = h
        pressure[b] = _isa_pressure_hpa(h)
        temperature[b] = 15.0 - 0.0065 * altitude
        _geodetic(pos, home, &lat[b], &lon[b], &alt[b])
    return mag_, pressure_, baro_, temperature_, lat_, lon_, alt_, vel_


cdef inline double _isa_pressure_hpa(double altitude_m) noexcept:
    """ISA static pressure [hPa] at ``altitude_m`` above mean sea level (troposphere)."""
    return 1013.25 * pow(1.0 - 2.25577e-5 * altitude_m, 5.25588)


cdef inline void _geodetic(const double* p, const double* home, double* lat, double* lon,
                           double* alt) noexcept:
    """Latitude, longitude [deg] and altitude [m] of the NED position ``p`` about home
    on a flat-earth map: ``lat0 + k_n p_n``, ``lon0 + k_e p_e``, ``alt0 - p_d``."""
    lat[0] = p[0] * home[3] + home[0]
    lon[0] = p[1] * home[4] + home[1]
    alt[0] = home[2] - p[2]


def geodetic(cnp.ndarray p_, cnp.ndarray home_):
    """:func:`_geodetic` of positions (B, 3): ``(lat, lon, alt)``, (B,) arrays made
    here; ``home`` as :func:`navigation_sample` takes it."""
    cdef Py_ssize_t B = cnp.PyArray_DIM(p_, 0), b
    cdef double* p = _data(p_, 3 * B, False)
    cdef double* home = _data(home_, 5, False)
    lat_, lon_, alt_ = _vector(B), _vector(B), _vector(B)
    cdef double* lat = <double*> cnp.PyArray_DATA(lat_)
    cdef double* lon = <double*> cnp.PyArray_DATA(lon_)
    cdef double* alt = <double*> cnp.PyArray_DATA(alt_)
    for b in range(B):
        _geodetic(p + 3 * b, home, &lat[b], &lon[b], &alt[b])
    return lat_, lon_, alt_
