# cython: language_level=3
"""The step observer's kernel as C sees it: what ``hil/_crossing.pyx`` calls without
Python between (``_kernel.pyx`` holds the code)."""

cimport numpy as cnp


cdef void _observe(Py_ssize_t B, const double* outputs, Py_ssize_t ow, const double* rates,
                   Py_ssize_t rw, const double* y0, Py_ssize_t W, double* peak, double* rise,
                   const double* target, double* prev_y, int j, double sign, double prev_t,
                   double t, double start) noexcept nogil
cdef void _count_at_limit(Py_ssize_t B, Py_ssize_t n, const double* u, const double* lower,
                          const double* upper, cnp.int64_t* counts) noexcept nogil
cdef void _remember(Py_ssize_t S, Py_ssize_t B, double* y_ring, double* w_ring,
                    cnp.int64_t* times, unsigned char* with_rates, cnp.int64_t* cursor,
                    long long time_us, const double* y, const double* w) noexcept nogil
