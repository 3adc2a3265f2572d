# cython: language_level=3
"""The wire's rounding and the tick's writer as C sees them (``_wire.pyx`` holds the
code)."""

cimport numpy as cnp


cdef void _single(const double* src, double* dst, Py_ssize_t size) noexcept nogil
cdef void _command(const double* u, const double* c_min, const double* scale,
                   const double* u_min, double* out, Py_ssize_t size,
                   Py_ssize_t n) noexcept nogil


cdef class TickWriter:
    cdef tuple rows, tails, topics, logs, frames
    cdef bytes header, template
    cdef Py_ssize_t count
    cdef object scales, written, live, fallback, ticks_
    cdef const double* scale
    cdef cnp.int64_t* ticks
    cdef long long pose_every
    cdef const unsigned char* ground[2]
    cdef const double* position[2]
    cdef const double* attitude[2]
    cdef tuple keep

    cdef int _write(self, int parity, long long time_us) except -1
    cdef int _hand(self, int which, long long t_ns, data) except -1
