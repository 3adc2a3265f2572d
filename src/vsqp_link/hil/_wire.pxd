# cython: language_level=3
"""The wire's rounding as C sees it (``_wire.pyx`` holds the code)."""


cdef void _single(const double* src, double* dst, Py_ssize_t size) noexcept nogil
cdef void _command(const double* u, const double* c_min, const double* scale,
                   const double* u_min, double* out, Py_ssize_t size,
                   Py_ssize_t n) noexcept nogil
