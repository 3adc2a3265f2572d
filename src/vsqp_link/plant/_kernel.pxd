# cython: language_level=3
"""The plant kernel as C sees it: what ``hil/_crossing.pyx`` calls without Python
between (``_kernel.pyx`` holds the code)."""

cimport numpy as cnp


cdef extern from "_plant.h":
    ctypedef struct vsqp_plant:
        int n
        int realistic, bench
        double dt, gravity
        const double* k_over_m
        const double* inv_inertia
        const double* gyro_coeff
        const double* moment_u
        const double* moment_udot
        const double* a_up
        const double* a_down
        const double* m_up
        const double* m_down
        const double* e_up
        const double* e_down
        const double* rate_limit


cdef class PlantKernel:
    cdef int n
    cdef double[::1] k_over_m, inv_inertia, gyro_coeff
    cdef double[:, ::1] moment_u, moment_udot
    cdef double[::1] a_up, a_down, m_up, m_down, e_up, e_down, rate_limit, u_min, u_max
    cdef vsqp_plant consts  # the constants as _step4.h takes them (the memoryviews keep them)

    cpdef step(self, cnp.ndarray p_, cnp.ndarray v_, cnp.ndarray q_, cnp.ndarray w_,
               cnp.ndarray u_, cnp.ndarray u_cmd_, cnp.ndarray was_on_ground_,
               cnp.ndarray p_new_, cnp.ndarray v_new_, cnp.ndarray q_new_, cnp.ndarray w_new_,
               cnp.ndarray u_new_, cnp.ndarray target_, cnp.ndarray on_ground_, int steps=*,
               force_=*, alpha_=*, u_dot_=*, outputs_=*)
    cdef void _step(self, Py_ssize_t B, int steps, const double* p, const double* v,
                    const double* q, const double* w, const double* u, const double* u_cmd,
                    const unsigned char* was_on_ground, double* p_new, double* v_new,
                    double* q_new, double* w_new, double* u_new, double* target,
                    unsigned char* on_ground, double* force, double* alpha, double* u_dot,
                    double* outputs) noexcept


cdef void _imu(Py_ssize_t B, Py_ssize_t n, const double* force, const double* w,
               const double* u, const double* accel_bias, const double* gyro_bias,
               const double* draws, bint imu_noisy, const double* sigma, double motor_sigma,
               double* accel, double* gyro, double* motors) noexcept
