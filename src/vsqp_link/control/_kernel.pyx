# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""One control tick of a batch of vehicles, compiled: the outer loops, the measurement
pipeline, the law and its allocation, and the actuator model.

This file holds the equations; ``control/outer.py``, ``pipeline.py``, ``laws.py``,
``filters.py`` and ``allocation.py`` design the constants (filter coefficients from
scipy, the pseudo-inverse, the weights, ANDI's gains) and say what each term means.
Equation numbers are the paper's ("Actuator Nonlinear Dynamic Inversion", Section 2
for (5)-(10), Section 4 for (28)).

Shapes: ``B`` vehicles, ``n`` actuators, ``m = 4`` outputs ``[a_z, p_dot, q_dot, r_dot]``.
Every per-vehicle constant is stored (B, .) so that a batch may carry different
beliefs (Monte Carlo).
"""

cimport numpy as cnp
from libc.math cimport atan2, copysign, cos, fabs, INFINITY, sin, sqrt
from libc.stdlib cimport free, malloc

from vsqp_link._arrays cimport _data, _flags, _matrix

import numpy as np

cnp.import_array()


cdef extern from "_inner4.h":
    void vsqp_inner4(const vsqp_law* k, Py_ssize_t q, const double* accel,
                     const double* gyro, double* internals, double* u_c) noexcept nogil
    void vsqp_outer4(const vsqp_outer* o, Py_ssize_t q, const double* attitude,
                     const double* gyro, const double* position, const double* velocity,
                     const double* ref_values, const unsigned char* ref_active,
                     double* internals, Py_ssize_t w, Py_ssize_t m) noexcept nogil


# the kernel's laws, filter forms and allocators: defined here only, read by the Python
# side from the compiled module (Python IntEnums of the same names and values)
cpdef enum Law:
    ANDI = 0
    INDI = 1  # INDI and LL-INDI (whose lead-lag is a constant the kernel is given)

cpdef enum Form:
    SYNCHRONOUS = 0
    COMPLEMENTARY = 1

cpdef enum Allocator:
    PINV = 0
    WLS = 1


# -- second-order section, transposed direct form II -------------------------------------
cdef inline double _biquad(const double* c, double* s1, double* s2, double x) noexcept nogil:
    """``c = (b0, b1, b2, a1, a2)``; one sample through the section with state s1, s2."""
    cdef double y = c[0] * x + s1[0]
    s1[0] = c[1] * x - c[3] * y + s2[0]
    s2[0] = c[2] * x - c[4] * y
    return y


cdef inline void _biquad_reset(const double* c, double* s1, double* s2, double x0) noexcept nogil:
    """At rest at ``x0``: output equals input, no transient."""
    s2[0] = (c[2] - c[4]) * x0
    s1[0] = (1.0 - c[0]) * x0


cdef inline double _lpf(bint filtered, const double* c, double* s1, double* s2, double x,
                       bint reset) noexcept nogil:
    """One channel's low-pass (its state ``s1``, ``s2``), started at ``x`` on ``reset``;
    the identity where the pipeline has none."""
    if not filtered:
        return x
    if reset:
        _biquad_reset(c, s1, s2, x)
    return _biquad(c, s1, s2, x)


def biquad_block(const double[::1] coefficients, double[:, ::1] s1, double[:, ::1] s2,
                 const double[:, ::1] x, double[:, ::1] y, bint reset):
    """``Butterworth2.step`` of ``filters.py``: one sample of (B, c) channels."""
    cdef Py_ssize_t b, i
    cdef const double* c = &coefficients[0]
    for b in range(x.shape[0]):
        for i in range(x.shape[1]):
            if reset:
                _biquad_reset(c, &s1[b, i], &s2[b, i], x[b, i])
            y[b, i] = _biquad(c, &s1[b, i], &s2[b, i], x[b, i])


# -- the actuator model (1) under zero-order hold, and LL-INDI's lead-lag (28) -----------
cdef inline double _model_rate(double eps, double u_c_prev, double u) noexcept nogil:
    """Rate of the modelled state just before the next command [pprz/s]."""
    return eps * (u_c_prev - u)


cdef inline double _interval_mean(double fraction, double u_prev, double u_c_prev) noexcept nogil:
    """Mean of the modelled state over the last interval."""
    return u_prev + fraction * (u_c_prev - u_prev)


cdef inline void _model_step(double phi, double* u, double* u_prev, double* u_c_prev,
                             double u_c) noexcept nogil:
    """``u[k+1] = u[k] + (1 - exp(-e dt)) (u_c[k] - u[k])``, exact at the samples."""
    u_prev[0] = u[0]
    u_c_prev[0] = u_c
    u[0] = u[0] + phi * (u_c - u[0])


cdef inline double _lead_lag(double gain, double zero, double pole, double* x_prev,
                             double* y_prev, double x) noexcept nogil:
    """``y[k] = g (x[k] - a_n x[k-1]) + a_s y[k-1]``."""
    cdef double y = gain * (x - zero * x_prev[0]) + pole * y_prev[0]
    x_prev[0] = x
    y_prev[0] = y
    return y


def model_block(const double[:, ::1] phi, const double[:, ::1] eps,
                const double[:, ::1] fraction, double[:, ::1] u, double[:, ::1] u_prev,
                double[:, ::1] u_c_prev, const double[:, ::1] u_c, double[:, ::1] u_mean,
                double[:, ::1] u_dot):
    """``FirstOrderActuatorModel`` of ``filters.py``: one sample with ``u_c`` held
    (skipped when ``u_c`` is empty), then the interval mean and the rate (B, n)."""
    cdef Py_ssize_t b, j
    for b in range(u.shape[0]):
        for j in range(u.shape[1]):
            if u_c.shape[0]:
                _model_step(phi[b, j], &u[b, j], &u_prev[b, j], &u_c_prev[b, j], u_c[b, j])
            u_mean[b, j] = _interval_mean(fraction[b, j], u_prev[b, j], u_c_prev[b, j])
            u_dot[b, j] = _model_rate(eps[b, j], u_c_prev[b, j], u[b, j])


def lead_lag_block(const double[:, ::1] gain, const double[:, ::1] zero,
                   const double[:, ::1] pole, double[:, ::1] x_prev, double[:, ::1] y_prev,
                   const double[:, ::1] x, double[:, ::1] y):
    """``LeadLag.step`` of ``filters.py``: one sample of (B, n)."""
    cdef Py_ssize_t b, j
    for b in range(x.shape[0]):
        for j in range(x.shape[1]):
            y[b, j] = _lead_lag(gain[b, j], zero[b, j], pole[b, j], &x_prev[b, j],
                                &y_prev[b, j], x[b, j])


# -- bounded least squares by an active set ------------------------------------------------
cdef int _lstsq(const double* A, Py_ssize_t k, Py_ssize_t n, const int* cols, Py_ssize_t nf,
                const double* r, double* work, double* rhs, double* p) noexcept nogil:
    """``p = argmin ||A[:, cols] p - r||`` by Householder QR; ``A`` (k, n) row-major,
    ``work`` (k * nf), ``rhs`` (k). Returns 0, or 1 when a column is zero."""
    cdef Py_ssize_t i, j, c
    cdef double norm, alpha, vtv, s, d
    for i in range(k):
        rhs[i] = r[i]
        for j in range(nf):
            work[i * nf + j] = A[i * n + cols[j]]
    for j in range(nf):
        norm = 0.0
        for i in range(j, k):
            norm += work[i * nf + j] * work[i * nf + j]
        norm = sqrt(norm)
        if norm == 0.0:
            return 1
        alpha = -norm if work[j * nf + j] > 0 else norm
        # v = x - alpha e1, stored in place of column j (below and on the diagonal)
        work[j * nf + j] -= alpha
        vtv = 0.0
        for i in range(j, k):
            vtv += work[i * nf + j] * work[i * nf + j]
        if vtv > 0.0:
            for c in range(j + 1, nf):
                s = 0.0
                for i in range(j, k):
                    s += work[i * nf + j] * work[i * nf + c]
                s = 2.0 * s / vtv
                for i in range(j, k):
                    work[i * nf + c] -= s * work[i * nf + j]
            s = 0.0
            for i in range(j, k):
                s += work[i * nf + j] * rhs[i]
            s = 2.0 * s / vtv
            for i in range(j, k):
                rhs[i] -= s * work[i * nf + j]
        work[j * nf + j] = alpha  # R's diagonal
    for j in range(nf - 1, -1, -1):
        d = rhs[j]
        for c in range(j + 1, nf):
            d -= work[j * nf + c] * p[c]
        p[j] = d / work[j * nf + j]
    return 0


cdef int _wls(const double* A, const double* bvec, Py_ssize_t k, Py_ssize_t n,
              const double* lower, const double* upper, int max_iter,
              double* x, double* scratch, int* W) noexcept nogil:
    """``min ||A x - b||`` subject to ``lower <= x <= upper`` by a primal active-set
    method, from ``x = clip(0)``; ``x`` (n) is the result. Returns the iterations.

    ``scratch`` holds ``k * n + 3 k + 3 n`` doubles; ``W`` 2 n ints (-1: lower bound
    active, +1: upper bound active, 0: free)."""
    cdef double* work = scratch
    cdef double* r = work + k * n
    cdef double* rhs = r + k
    cdef double* pf = rhs + k
    cdef double* p = pf + n
    cdef double* grad = p + n
    cdef double* resid = grad + n
    cdef int* cols = W + n  # W holds 2 n ints: the working set, then the free columns
    cdef Py_ssize_t i, j, nf, best
    cdef int it
    cdef double lam, lam_min, gmax, dist, dist_min, alpha, v
    cdef bint inside
    for j in range(n):
        v = 0.0
        x[j] = lower[j] if v < lower[j] else (upper[j] if v > upper[j] else v)
        W[j] = -1 if x[j] <= lower[j] else (1 if x[j] >= upper[j] else 0)
    for it in range(1, max_iter + 1):
        for i in range(k):
            v = bvec[i]
            for j in range(n):
                v -= A[i * n + j] * x[j]
            r[i] = v
        nf = 0
        for j in range(n):
            p[j] = 0.0
            if W[j] == 0:
                cols[nf] = <int> j
                nf += 1
        if nf > 0:
            _lstsq(A, k, n, cols, nf, r, work, rhs, pf)
            for j in range(nf):
                p[cols[j]] = pf[j]
        inside = True
        for j in range(n):
            if W[j] == 0 and not (lower[j] <= x[j] + p[j] <= upper[j]):
                inside = False
        if inside:
            for j in range(n):
                x[j] = x[j] + p[j]
            for i in range(k):
                v = -bvec[i]
                for j in range(n):
                    v += A[i * n + j] * x[j]
                resid[i] = v
            gmax = 0.0
            for j in range(n):
                v = 0.0
                for i in range(k):
                    v += A[i * n + j] * resid[i]
                grad[j] = v
                if fabs(v) > gmax:
                    gmax = fabs(v)
            # multipliers of the active bounds: must be >= 0 at the optimum
            best = 0
            lam_min = INFINITY
            for j in range(n):
                lam = grad[j] if W[j] == -1 else (-grad[j] if W[j] == 1 else INFINITY)
                if lam < lam_min:
                    lam_min, best = lam, j
            if lam_min >= -1e-12 * (gmax if gmax > 1.0 else 1.0):
                return it
            W[best] = 0
        else:
            # step to the first bound the direction meets, and hold it
            best = 0
            dist_min = INFINITY
            for j in range(n):
                dist = INFINITY
                if W[j] == 0:
                    if p[j] < 0:
                        dist = (lower[j] - x[j]) / p[j]
                    elif p[j] > 0:
                        dist = (upper[j] - x[j]) / p[j]
                if dist < dist_min:
                    dist_min, best = dist, j
            alpha = 0.0 if dist_min < 0.0 else (1.0 if dist_min > 1.0 else dist_min)
            for j in range(n):
                v = x[j] + alpha * p[j]
                x[j] = lower[j] if v < lower[j] else (upper[j] if v > upper[j] else v)
            if p[best] < 0:
                W[best] = -1
                x[best] = lower[best]
            else:
                W[best] = 1
                x[best] = upper[best]
    return max_iter


def wls_solve_into(const double[:, ::1] A, const double[::1] b, const double[::1] lower,
                   const double[::1] upper, double[::1] x, int max_iter):
    """``allocation.wls_solve``: the solution into ``x``; returns the iterations."""
    cdef Py_ssize_t k = A.shape[0], n = A.shape[1]
    cdef double* scratch = <double*> malloc((k * n + 3 * k + 3 * n) * sizeof(double))
    cdef int* W = <int*> malloc(2 * n * sizeof(int))
    cdef int it
    try:
        it = _wls(&A[0, 0], &b[0], k, n, &lower[0], &upper[0], max_iter, &x[0], scratch, W)
    finally:
        free(scratch)
        free(W)
    return it


# -- the controller ------------------------------------------------------------------------
cdef class ControlKernel:
    """State and constants of one controller for a batch (built by ``Controller``; its
    fields are declared in ``_kernel.pxd``)."""

    def __cinit__(self):
        self.scratch = NULL
        self.work = NULL
        self.wset = NULL

    def __dealloc__(self):
        free(self.scratch)
        free(self.work)
        free(self.wset)

    def __init__(self, *, int kind, int form, bint filtered, lpf, F_u, F_udot, double fs,
                 eps, phi, mean_fraction, eps_a, eps_y, F_udot_fs, int allocation, P, A_wls,
                 wv, int max_iter, ll_gain, ll_zero, ll_pole, u_min, u_max, u0,
                 bint attitude, bint altitude, kp_att, kd_att, max_angular_accel,
                 double kp_alt, double kd_alt, double capture_rate, hover, double gravity):
        cdef int i
        self.kind, self.form, self.allocation = kind, form, allocation
        self.filtered = filtered
        for i in range(5):
            self.lpf[i] = lpf[i] if filtered else 0.0
        self.F_u, self.F_udot = F_u, F_udot
        self.m, self.n = self.F_u.shape[0], self.F_u.shape[1]
        self.fs = fs
        self.eps, self.phi, self.mean_fraction = eps, phi, mean_fraction
        self.eps_a, self.eps_y, self.F_udot_fs = eps_a, eps_y, F_udot_fs
        self.P, self.A_wls, self.wv = P, A_wls, wv
        self.max_iter = max_iter
        self.lead_lag = ll_gain is not None
        if self.lead_lag:
            self.ll_gain, self.ll_zero, self.ll_pole = ll_gain, ll_zero, ll_pole
        self.u_min, self.u_max = u_min, u_max
        self.B = u0.shape[0]
        # constants (1, .): one belief for the whole batch, read once (a tick of a large
        # batch streams its state, not B copies of the same constants)
        self.shared = self.eps.shape[0] == 1
        B, n, m = self.B, self.n, self.m
        self.u = np.array(u0, dtype=float)
        self.u_prev = np.array(u0, dtype=float)
        self.u_c_prev = np.array(u0, dtype=float)
        self.du_prev = np.zeros((B, n))
        self.gyro_prev = np.zeros((B, 3))
        c = m + n if form == SYNCHRONOUS else 2 * m
        self.s1 = np.zeros((B, c))
        self.s2 = np.zeros((B, c))
        self.ll_x = np.array(u0, dtype=float)
        self.ll_y = np.array(u0, dtype=float)
        self.started = False
        k = m + n
        # rhs, lower, upper, b of the WLS problem, then _wls's own scratch
        self.scratch = <double*> malloc((m + 2 * n + k + k * n + 3 * k + 3 * n) * sizeof(double))
        self.work = <double*> malloc(3 * n * sizeof(double))
        self.wset = <int*> malloc(2 * n * sizeof(int))
        cdef vsqp_outer* o = &self.loops
        o.attitude_on, o.altitude_on = attitude, altitude
        for i in range(3):
            o.kp_att[i], o.kd_att[i] = kp_att[i], kd_att[i]
            o.max_acc[i] = max_angular_accel[i]
        o.kp_alt, o.kd_alt, o.capture_rate = kp_alt, kd_alt, capture_rate
        o.gravity = gravity
        for i in range(4):
            o.hover[i] = hover[i]
            self.active_prev[i] = 0
        for i in range(6):
            self.outer_prev[i] = 0
        self.have_outer_prev = False
        self.have_refs = False
        self.any_braking = False
        self.heading_ref = np.zeros(B)
        self.altitude_ref = np.zeros(B)
        self.q_ref_conj = np.zeros((B, 4))
        self.braking = np.zeros(B, dtype=np.uint8)
        o.heading_ref, o.altitude_ref = &self.heading_ref[0], &self.altitude_ref[0]
        o.q_ref_conj, o.braking = &self.q_ref_conj[0, 0], &self.braking[0]
        self._lanes()

    cdef void _lanes(self):
        """The constants and state as ``_inner4.h`` takes them (the memoryviews keep
        the arrays): for a batch of four or more with pseudo-inverse allocation."""
        self.lanes = (self.B >= 4 and self.allocation == PINV and self.n <= VSQP_LAW_MAX_N
                      and self.m <= VSQP_LAW_MAX_M)
        if not self.lanes:
            return
        cdef vsqp_law* k = &self.law
        cdef int i
        k.m, k.n, k.c = self.m, self.n, self.s1.shape[1]
        k.andi, k.complementary = self.kind == ANDI, self.form == COMPLEMENTARY
        k.filtered, k.lead_lag, k.shared = self.filtered, self.lead_lag, self.shared
        k.reset = True
        k.fs = self.fs
        for i in range(5):
            k.lpf[i] = self.lpf[i]
        k.F_u, k.F_udot = &self.F_u[0, 0], &self.F_udot[0, 0]
        k.eps, k.mean_fraction = &self.eps[0, 0], &self.mean_fraction[0, 0]
        k.phi, k.eps_a, k.eps_y = &self.phi[0, 0], &self.eps_a[0, 0], &self.eps_y[0, 0]
        k.F_udot_fs, k.P = &self.F_udot_fs[0, 0, 0], &self.P[0, 0, 0]
        k.ll_gain = k.ll_zero = k.ll_pole = NULL
        if self.lead_lag:
            k.ll_gain, k.ll_zero = &self.ll_gain[0, 0], &self.ll_zero[0, 0]
            k.ll_pole = &self.ll_pole[0, 0]
        k.u_min, k.u_max = &self.u_min[0], &self.u_max[0]
        # the blocks' state by lanes, from the (B, .) arrays: vehicle 4 q + l's value j of
        # a state array at blocks[q, j, l], the arrays one after the other (_law.h)
        blocks = self.B // 4
        state = [self.u, self.u_prev, self.u_c_prev, self.du_prev, self.ll_x, self.ll_y,
                 self.gyro_prev, self.s1, self.s2]
        lanes = np.concatenate([np.asarray(x)[: 4 * blocks] for x in state], axis=1)
        self.blocks = np.ascontiguousarray(
            lanes.reshape(blocks, 4, lanes.shape[1]).transpose(0, 2, 1))
        k.blocks = &self.blocks[0, 0, 0]

    cpdef update(self, cnp.ndarray accel_, cnp.ndarray gyro_, cnp.ndarray attitude_,
               cnp.ndarray position_, cnp.ndarray velocity_, cnp.ndarray ref_values_,
               cnp.ndarray ref_active_, cnp.ndarray outer_, cnp.ndarray outer_active_,
               cnp.ndarray u_c_, cnp.ndarray internals_):
        """One control tick of every vehicle: commands into ``u_c`` (B, n) and
        ``[y_meas, y_used, y_desired, v, du, u_model]`` into ``internals`` (B, 4 m + 2 n).
        The outer loops read ``gyro`` as the body rates. Arrays C-contiguous float64
        (the flags bool), as the sensor packet and the reference hold them."""
        cdef Py_ssize_t B = self.B, m = self.m, n = self.n
        cdef double* accel = _data(accel_, 3 * B, False)
        cdef double* gyro = _data(gyro_, 3 * B, False)
        cdef double* attitude = _data(attitude_, 4 * B, False)
        cdef double* position = _data(position_, 3 * B, False)
        cdef double* velocity = _data(velocity_, 3 * B, False)
        cdef double* ref_values = _data(ref_values_, m, False)
        cdef unsigned char* ref_active = _flags(ref_active_, m, False)
        cdef double* outer = _data(outer_, 6, False)
        cdef unsigned char* outer_active = _flags(outer_active_, 6, False)
        cdef double* u_c = _data(u_c_, n * B, True)
        cdef Py_ssize_t w = 4 * m + 2 * n
        cdef double* internals = _data(internals_, w * B, True)
        self._update(accel, gyro, attitude, position, velocity, ref_values, ref_active, outer,
                     outer_active, u_c, internals)

    cdef void _update(self, const double* accel, const double* gyro, const double* attitude,
                      const double* position, const double* velocity,
                      const double* ref_values, const unsigned char* ref_active,
                      const double* outer, const unsigned char* outer_active, double* u_c,
                      double* internals) noexcept:
        """:meth:`update` on the arrays' data, for a caller in C (``hil/_crossing.pyx``)
        that has checked them once."""
        cdef Py_ssize_t B = self.B, m = self.m, n = self.n
        cdef Py_ssize_t w = 4 * m + 2 * n
        cdef Py_ssize_t b
        cdef unsigned char released[4]
        cdef bint outer_on = False, first
        cdef int i
        for i in range(6):
            if outer_active[i]:
                outer_on = True
        for i in range(4):
            released[i] = self.active_prev[i] and not ref_active[i]
        if outer_on or self.have_outer_prev:
            # a yaw-rate step ends: hold the heading reached
            if self.outer_prev[5] and not outer_active[5]:
                released[3] = 1
            for i in range(6):
                self.outer_prev[i] = outer_active[i] if outer_on else 0
            self.have_outer_prev = outer_on
        for i in range(4):
            self.active_prev[i] = ref_active[i]
        first = not self.have_refs
        self.have_refs = True
        cdef Py_ssize_t blocks = self.B // 4 if self.lanes else 0
        cdef bint held = first or released[0] or released[3] or self.any_braking
        cdef bint any_braking = False
        cdef Py_ssize_t blocks_outer
        if held:
            # each vehicle's held heading and altitude (a tick that releases no step and
            # finds none braking leaves them as they are)
            for b in range(B):
                self._hold(b, first, released, attitude + 4 * b, gyro + 3 * b,
                           position + 3 * b)
                any_braking = any_braking or self.braking[b]
            self.any_braking = any_braking
        if self.lanes:  # the outer loops' demand, then the inner loop, a block at a time
            if outer_on:
                blocks_outer = 0
            else:
                blocks_outer = blocks
                for b in range(blocks):
                    vsqp_outer4(&self.loops, b, attitude, gyro, position, velocity,
                                ref_values, ref_active, internals, w, m)
            for b in range(4 * blocks_outer, B):
                self._demand(b, attitude + 4 * b, gyro + 3 * b, position + 3 * b,
                             velocity + 3 * b, ref_values, ref_active, outer, outer_active,
                             outer_on, internals + w * b + 2 * m)
            self.law.reset = not self.started
            for b in range(blocks):
                vsqp_inner4(&self.law, b, accel, gyro, internals, u_c)
        for b in range(4 * blocks, B):  # (a vehicle at a time: the rest of a batch)
            if not self.lanes:
                self._demand(b, attitude + 4 * b, gyro + 3 * b, position + 3 * b,
                             velocity + 3 * b, ref_values, ref_active, outer, outer_active,
                             outer_on, internals + w * b + 2 * m)
            self._inner(b, accel + 3 * b, gyro + 3 * b, internals + w * b, u_c + n * b)
        self.started = True

    cdef void _hold(self, Py_ssize_t b, bint first, const unsigned char* released,
                    const double* q, const double* w, const double* pos) noexcept:
        """The outer loops' memory of vehicle ``b`` (``outer.py``): the heading and the
        altitude held, and whether the yaw loop brakes."""
        cdef bint capture = False
        cdef double h
        # after a step on the yaw axis the yaw loop brakes the rate alone, and the
        # heading is captured once the rate is small
        if released[3] and not first:
            self.braking[b] = 1
        if self.braking[b]:
            if fabs(w[2]) < self.loops.capture_rate:
                capture = True
                self.braking[b] = 0
        if first or capture:
            self.heading_ref[b] = atan2(2.0 * (q[0] * q[3] + q[1] * q[2]),
                                        1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
            h = 0.5 * self.heading_ref[b]
            self.q_ref_conj[b, 0] = cos(h)
            self.q_ref_conj[b, 1] = 0.0
            self.q_ref_conj[b, 2] = 0.0
            self.q_ref_conj[b, 3] = -sin(h)
        if first or released[0]:
            self.altitude_ref[b] = pos[2]

    cdef void _demand(self, Py_ssize_t b, const double* q, const double* w,
                      const double* pos, const double* vel, const double* ref_values,
                      const unsigned char* ref_active, const double* outer,
                      const unsigned char* outer_active, bint outer_on, double* y_d) noexcept:
        """The outer loops (``outer.py``): vehicle ``b``'s inner-loop demand ``y_d`` (m),
        after :meth:`_hold` (``_inner4.h``'s ``vsqp_outer4`` is this over four lanes)."""
        cdef const vsqp_outer* o = &self.loops
        cdef double qc[4]
        cdef double e[4]
        cdef double demand, err, r33, a_down, lim
        cdef int i
        for i in range(4):
            y_d[i] = o.hover[i]
        if o.attitude_on:
            if outer_on:
                _euler_conj(outer[0] if outer_active[0] else 0.0,
                            outer[1] if outer_active[1] else 0.0,
                            outer[2] if outer_active[2] else 0.0, self.heading_ref[b], qc)
            else:
                for i in range(4):
                    qc[i] = self.q_ref_conj[b, i]
            _quat_multiply(qc, q, e)
            for i in range(3):
                # rotation vector of the error (small angles), shortest way round
                err = copysign(2.0, e[0]) * e[1 + i]
                demand = -o.kp_att[i] * err - o.kd_att[i] * w[i]
                if i == 2 and self.braking[b]:
                    demand = -o.kd_att[2] * w[2]
                if outer_on and outer_active[3 + i]:
                    demand = o.kd_att[i] * (outer[3 + i] - w[i])
                lim = o.max_acc[i]
                y_d[1 + i] = -lim if demand < -lim else (lim if demand > lim else demand)
        if o.altitude_on:
            r33 = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
            a_down = o.kp_alt * (self.altitude_ref[b] - pos[2])
            a_down -= o.kd_alt * vel[2]
            y_d[0] = (a_down - o.gravity) / (r33 if r33 > 0.2 else 0.2)
        for i in range(4):
            if ref_active[i]:
                y_d[i] = ref_values[i]

    cdef void _inner(self, Py_ssize_t b, const double* accel, const double* gyro,
                     double* out, double* u_c) noexcept:
        """The measurement pipeline (``pipeline.py``) and the law (``laws.py``).

        ``out``: ``[y_meas, y_used, y_d (already written), v, du, u_model]``."""
        cdef Py_ssize_t m = self.m, n = self.n, i, j
        cdef double* y_meas = out
        cdef double* y = out + m
        cdef double* y_d = out + 2 * m
        cdef double* v = out + 3 * m
        cdef double* du = out + 4 * m
        cdef double* u = out + 4 * m + n
        cdef double* lpf = self.lpf
        cdef double* rhs = self.scratch
        cdef double* lower = rhs + m
        cdef double* upper = lower + n
        cdef double* bvec = upper + n
        cdef double* wls_scratch = bvec + m + n
        cdef double* ud_ = self.work
        cdef double* mean_ = ud_ + n
        cdef double* dfs_ = mean_ + n
        cdef double x, acc, model, meas
        cdef bint reset = not self.started
        cdef Py_ssize_t cb = 0 if self.shared else b
        cdef bint filtered = self.filtered
        cdef double* s1 = &self.s1[b, 0]
        cdef double* s2 = &self.s2[b, 0]
        # y_meas = [accelerometer z, (w[k] - w[k-1]) f_s]
        if reset:
            for i in range(3):
                self.gyro_prev[b, i] = gyro[i]
        y_meas[0] = accel[2]
        for i in range(3):
            y_meas[1 + i] = (gyro[i] - self.gyro_prev[b, i]) * self.fs
            self.gyro_prev[b, i] = gyro[i]
        if self.form == SYNCHRONOUS:
            # the same low-pass on y_meas and on the modelled actuator state
            for i in range(m):
                y[i] = _lpf(filtered, lpf, s1 + i, s2 + i, y_meas[i], reset)
            for j in range(n):
                u[j] = _lpf(filtered, lpf, s1 + m + j, s2 + m + j, self.u[b, j], reset)
        else:
            # y_est = y_m + LPF(y_meas) - LPF(y_m_meas); the gyro rows' prediction is
            # the model averaged over the last interval, as differentiation averages
            for j in range(n):
                ud_[j] = _model_rate(self.eps[cb, j], self.u_c_prev[b, j], self.u[b, j])
                mean_[j] = _interval_mean(self.mean_fraction[cb, j], self.u_prev[b, j],
                                          self.u_c_prev[b, j])
                dfs_[j] = (self.u[b, j] - self.u_prev[b, j]) * self.fs
            for i in range(m):
                model = 0.0
                meas = 0.0
                for j in range(n):
                    model += self.F_u[i, j] * self.u[b, j] + self.F_udot[i, j] * ud_[j]
                    meas += self.F_u[i, j] * mean_[j] + self.F_udot[i, j] * dfs_[j]
                if i == 0:  # the accelerometer sees the instantaneous state
                    meas = model
                y[i] = (model + _lpf(filtered, lpf, s1 + i, s2 + i, y_meas[i], reset)
                        - _lpf(filtered, lpf, s1 + m + i, s2 + m + i, meas, reset))
            for j in range(n):
                u[j] = self.u[b, j]
        # the law: ANDI (7)-(8) and (5) with F_x x_dot = 0; INDI and LL-INDI (10)
        for j in range(n):
            dfs_[j] = self.du_prev[b, j] * (self.eps_a[cb, j] if self.kind == ANDI else 1.0)
        for i in range(m):
            if self.kind == ANDI:
                v[i] = self.eps_y[cb, i] * (y_d[i] - y[i])
            else:
                v[i] = y_d[i] - y[i]
            acc = v[i]
            for j in range(n):
                acc += self.F_udot_fs[cb, i, j] * dfs_[j]
            rhs[i] = acc
        for j in range(n):
            lower[j] = self.u_min[j] - u[j]
            upper[j] = self.u_max[j] - u[j]
        if self.allocation == PINV:
            for j in range(n):
                acc = 0.0
                for i in range(m):
                    acc += self.P[cb, j, i] * rhs[i]
                du[j] = acc
        else:
            # min ||A du - [W_v rhs; 0]||, A = [W_v B; W_u] (allocation.py)
            for i in range(m):
                bvec[i] = self.wv[cb, i] * rhs[i]
            for i in range(n):
                bvec[m + i] = 0.0
            _wls(&self.A_wls[cb, 0, 0], bvec, m + n, n, lower, upper, self.max_iter, du,
                 wls_scratch, self.wset)
        for j in range(n):
            x = u[j] + du[j]
            x = self.u_min[j] if x < self.u_min[j] else (self.u_max[j] if x > self.u_max[j] else x)
            if self.lead_lag:  # (28), after the allocation, which does not know it
                acc = _lead_lag(self.ll_gain[cb, j], self.ll_zero[cb, j], self.ll_pole[cb, j],
                                &self.ll_x[b, j], &self.ll_y[b, j], x)
                x = self.u_min[j] if acc < self.u_min[j] else (
                    self.u_max[j] if acc > self.u_max[j] else acc)
            u_c[j] = x
            self.du_prev[b, j] = du[j]
            _model_step(self.phi[cb, j], &self.u[b, j], &self.u_prev[b, j], &self.u_c_prev[b, j], x)



cdef inline void _quat_multiply(const double* q, const double* r, double* out) noexcept nogil:
    out[0] = q[0] * r[0] - q[1] * r[1] - q[2] * r[2] - q[3] * r[3]
    out[1] = q[0] * r[1] + q[1] * r[0] + q[2] * r[3] - q[3] * r[2]
    out[2] = q[0] * r[2] - q[1] * r[3] + q[2] * r[0] + q[3] * r[1]
    out[3] = q[0] * r[3] + q[1] * r[2] - q[2] * r[1] + q[3] * r[0]


cdef inline void _euler_conj(double roll, double pitch, double yaw_offset, double heading,
                             double* q) noexcept nogil:
    """conj(q_ref), q_ref = yaw(heading + yaw_offset) pitch(pitch) roll(roll), ZYX Euler
    angles, FRD body to NED."""
    cdef double r = 0.5 * roll, p = 0.5 * pitch, y = 0.5 * (heading + yaw_offset)
    cdef double cr = cos(r), sr = sin(r), cp = cos(p), sp = sin(p), cy = cos(y), sy = sin(y)
    q[0] = cy * cp * cr + sy * sp * sr
    q[1] = -(cy * cp * sr - sy * sp * cr)
    q[2] = -(cy * sp * cr + sy * cp * sr)
    q[3] = -(sy * cp * cr - cy * sp * sr)
