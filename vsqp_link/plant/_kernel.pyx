# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""The plant's step and truth, compiled: the same equations as
:class:`vsqp_link.plant.rigid_body.Plant` (the readable numpy reference; a test holds
the two equal tick by tick), looping over the batch inside.

Per vehicle and plant step ``dt``, command held (zero-order hold):

- motors: ``u' = u_c + (u - u_c) a`` with ``a = exp(-e dt)``, their mean over the step
  ``u_c + (u - u_c) m`` with ``m = (1 - a) / (e dt)`` (the exact first-order response);
  realistic motors take the spin-up or spin-down ``e`` and a rate limit;
- rates: the exact angular impulse of the motors over the step (``[u_mean, du] @
  impulse``), the gyroscopic term ``w x (I w)`` at the midpoint rate;
- attitude: ``q exp(w_mean dt / 2)``;
- translation: thrust from the mean motor state along body -z at the attitude of the
  start, gravity; the flat ground at z = 0 holds a vehicle pressed onto it.
"""

from libc.math cimport cos, exp, fabs, sin, sqrt


cdef class PlantKernel:
    """The constants of one airframe's plant (built by ``Plant``)."""

    cdef int n
    cdef double dt, gravity
    cdef double[::1] k_over_m, inv_inertia, gyro_coeff
    cdef double[:, ::1] moment_u, moment_udot
    cdef double[::1] a_up, a_down, m_up, m_down, rate_limit, u_min, u_max
    cdef bint realistic, bench

    def __init__(self, double dt, double gravity, k_over_m, inv_inertia, gyro_coeff,
                 moment_u, moment_udot, a_up, a_down, m_up, m_down,
                 rate_limit, u_min, u_max, bint realistic, bint bench):
        self.dt, self.gravity = dt, gravity
        self.k_over_m = k_over_m
        self.n = self.k_over_m.shape[0]
        self.inv_inertia, self.gyro_coeff = inv_inertia, gyro_coeff
        self.moment_u, self.moment_udot = moment_u, moment_udot
        self.a_up, self.a_down = a_up, a_down
        self.m_up, self.m_down, self.rate_limit = m_up, m_down, rate_limit
        self.u_min, self.u_max = u_min, u_max
        self.realistic, self.bench = realistic, bench

    def step(self, const double[:, ::1] p, const double[:, ::1] v, const double[:, ::1] q,
             const double[:, ::1] w, const double[:, ::1] u, const double[:, ::1] u_cmd,
             const unsigned char[::1] was_on_ground,
             double[:, ::1] p_new, double[:, ::1] v_new, double[:, ::1] q_new,
             double[:, ::1] w_new, double[:, ::1] u_new, double[:, ::1] target,
             unsigned char[::1] on_ground):
        """One plant step of every vehicle, into the ``*_new`` arrays (all (B, .))."""
        cdef Py_ssize_t b, i, j
        cdef int n = self.n
        cdef double dt = self.dt
        cdef double gap, a, m, du, max_step, c, lo, hi
        cdef double u_mean_i
        cdef double imp[3]
        cdef double g[3]
        cdef double wh[3]
        cdef double wm[3]
        cdef double thrust, norm, half, scale, ch
        cdef double qw, qx, qy, qz, zx, zy, zz, acc0, acc1, acc2
        for b in range(p.shape[0]):
            thrust = 0.0
            imp[0] = 0.0
            imp[1] = 0.0
            imp[2] = 0.0
            for i in range(n):
                c = u_cmd[b, i]
                lo, hi = self.u_min[i], self.u_max[i]
                c = lo if c < lo else (hi if c > hi else c)
                target[b, i] = c
                gap = u[b, i] - c
                if self.realistic and gap < 0:
                    a, m = self.a_up[i], self.m_up[i]
                elif self.realistic:
                    a, m = self.a_down[i], self.m_down[i]
                else:
                    a, m = self.a_up[i], self.m_up[i]
                u_new[b, i] = c + gap * a
                u_mean_i = c + gap * m
                if self.realistic:
                    max_step = self.rate_limit[i] * dt
                    du = u_new[b, i] - u[b, i]
                    if fabs(du) > max_step:
                        du = max_step if du > 0 else -max_step
                        u_new[b, i] = u[b, i] + du
                        u_mean_i = 0.5 * (u[b, i] + u_new[b, i])
                du = u_new[b, i] - u[b, i]
                thrust += u_mean_i * self.k_over_m[i]
                for j in range(3):
                    imp[j] += u_mean_i * (self.moment_u[i, j] * dt) + du * self.moment_udot[i, j]
            if self.bench:
                for j in range(3):
                    p_new[b, j], v_new[b, j], w_new[b, j] = p[b, j], v[b, j], w[b, j]
                for j in range(4):
                    q_new[b, j] = q[b, j]
                on_ground[b] = was_on_ground[b]
                continue
            # rotation: the motors' impulse; w x (I w) at the midpoint rate
            self._gyroscopic(w[b, 0], w[b, 1], w[b, 2], g)
            for j in range(3):
                wh[j] = w[b, j] + (0.5 * imp[j] - g[j] * (0.5 * dt)) * self.inv_inertia[j]
            self._gyroscopic(wh[0], wh[1], wh[2], g)
            for j in range(3):
                w_new[b, j] = w[b, j] + (imp[j] - g[j] * dt) * self.inv_inertia[j]
                wm[j] = 0.5 * (w[b, j] + w_new[b, j])
            # attitude: q exp(w_mean dt / 2)
            qw, qx, qy, qz = q[b, 0], q[b, 1], q[b, 2], q[b, 3]
            norm = sqrt(wm[0] * wm[0] + wm[1] * wm[1] + wm[2] * wm[2])
            half = norm * (0.5 * dt)
            scale = sin(half) / (norm if norm > 1e-300 else 1e-300)
            ch = cos(half)
            q_new[b, 0] = ch * qw + scale * (-(qx * wm[0] + qy * wm[1] + qz * wm[2]))
            q_new[b, 1] = ch * qx + scale * (qw * wm[0] + qy * wm[2] - qz * wm[1])
            q_new[b, 2] = ch * qy + scale * (qw * wm[1] + qz * wm[0] - qx * wm[2])
            q_new[b, 3] = ch * qz + scale * (qw * wm[2] + qx * wm[1] - qy * wm[0])
            # translation: thrust along body -z at the start's attitude, and gravity
            zx = 2.0 * (qx * qz + qw * qy)
            zy = 2.0 * (qy * qz - qw * qx)
            zz = qw * qw - qx * qx - qy * qy + qz * qz
            acc0 = -zx * thrust
            acc1 = -zy * thrust
            acc2 = self.gravity - zz * thrust
            v_new[b, 0] = v[b, 0] + acc0 * dt
            v_new[b, 1] = v[b, 1] + acc1 * dt
            v_new[b, 2] = v[b, 2] + acc2 * dt
            for j in range(3):
                p_new[b, j] = p[b, j] + (v[b, j] + v_new[b, j]) * (0.5 * dt)
            # the ground at z = 0: no sinking; pressed onto it, no motion and no turning
            on_ground[b] = 0
            if p_new[b, 2] >= 0.0:
                p_new[b, 2] = 0.0
                if acc2 >= 0.0:
                    on_ground[b] = 1
                    for j in range(3):
                        v_new[b, j] = 0.0
                        w_new[b, j] = 0.0
                    if was_on_ground[b]:
                        for j in range(4):
                            q_new[b, j] = q[b, j]

    cdef inline void _gyroscopic(self, double w0, double w1, double w2, double* g):
        g[0] = w1 * w2 * self.gyro_coeff[0]
        g[1] = w2 * w0 * self.gyro_coeff[1]
        g[2] = w0 * w1 * self.gyro_coeff[2]
