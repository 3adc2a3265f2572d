# cython: language_level=3
"""The control kernel as C sees it: what ``hil/_crossing.pyx`` calls without Python
between (``_kernel.pyx`` holds the code)."""

cimport numpy as cnp


cdef extern from "_law.h":
    ctypedef struct vsqp_law:
        Py_ssize_t m, n, c
        int andi, complementary, filtered, lead_lag, shared, reset
        double fs
        double lpf[5]
        const double* F_u
        const double* F_udot
        const double* eps
        const double* mean_fraction
        const double* phi
        const double* eps_a
        const double* eps_y
        const double* F_udot_fs
        const double* P
        const double* ll_gain
        const double* ll_zero
        const double* ll_pole
        const double* u_min
        const double* u_max
        double* blocks
    ctypedef struct vsqp_outer:
        int attitude_on, altitude_on
        double kp_att[3]
        double kd_att[3]
        double max_acc[3]
        double kp_alt, kd_alt, capture_rate, gravity
        double hover[4]
        double* heading_ref
        double* altitude_ref
        double* q_ref_conj
        unsigned char* braking
    int VSQP_LAW_MAX_N
    int VSQP_LAW_MAX_M


cdef class ControlKernel:
    cdef Py_ssize_t B, n, m
    cdef double fs
    cdef int kind, form, allocation, max_iter
    cdef bint filtered, started
    cdef double lpf[5]
    # the pipeline's model of the outputs: the airframe's effectiveness (m, n)
    cdef double[:, ::1] F_u, F_udot
    # per vehicle: the actuator model, the law's inversion, the allocator
    cdef double[:, ::1] eps, phi, mean_fraction, eps_a, eps_y, wv
    cdef double[:, :, ::1] F_udot_fs, P, A_wls
    cdef double[::1] u_min, u_max
    cdef double[:, ::1] ll_gain, ll_zero, ll_pole
    cdef bint lead_lag, shared
    # state (B, .), of the vehicles the scalar path flies (a batch's last, or all)
    cdef double[:, ::1] u, u_prev, u_c_prev, du_prev, gyro_prev, s1, s2, ll_x, ll_y
    # outer loops: their constants and each vehicle's held heading, altitude and braking
    # (vsqp_outer, the arrays below kept alive), whether any vehicle brakes
    cdef vsqp_outer loops
    cdef bint have_refs, have_outer_prev, any_braking
    cdef double[::1] heading_ref, altitude_ref
    cdef double[:, ::1] q_ref_conj
    cdef unsigned char[::1] braking
    cdef unsigned char active_prev[4]
    cdef unsigned char outer_prev[6]
    cdef double* scratch
    cdef double* work
    cdef int* wset
    # the inner loop of four vehicles at once (_inner4.h), for a batch with pinv allocation
    cdef bint lanes
    cdef vsqp_law law
    # the state of the vehicles the lanes fly (blocks, vectors, 4): vsqp_law.blocks
    cdef double[:, :, ::1] blocks

    cdef void _lanes(self)
    cpdef update(self, cnp.ndarray accel_, cnp.ndarray gyro_, cnp.ndarray attitude_,
                 cnp.ndarray position_, cnp.ndarray velocity_, cnp.ndarray ref_values_,
                 cnp.ndarray ref_active_, cnp.ndarray outer_, cnp.ndarray outer_active_,
                 cnp.ndarray u_c_, cnp.ndarray internals_)
    cdef void _update(self, const double* accel, const double* gyro, const double* attitude,
                      const double* position, const double* velocity,
                      const double* ref_values, const unsigned char* ref_active,
                      const double* outer, const unsigned char* outer_active, double* u_c,
                      double* internals) noexcept
    cdef void _hold(self, Py_ssize_t b, bint first, const unsigned char* released,
                    const double* q, const double* w, const double* pos) noexcept
    cdef void _demand(self, Py_ssize_t b, const double* q, const double* w,
                      const double* pos, const double* vel, const double* ref_values,
                      const unsigned char* ref_active, const double* outer,
                      const unsigned char* outer_active, bint outer_on, double* y_d) noexcept
    cdef void _inner(self, Py_ssize_t b, const double* accel, const double* gyro,
                     double* out, double* u_c) noexcept
