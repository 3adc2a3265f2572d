# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""The step observer's per-tick statistics (``analysis/steps.py``, ``StepObserver``),
every vehicle of the batch in one call: the peak deviation of each output, the time
the stepped output first reaches its rise target, and the ticks with a command at a
limit."""

cimport numpy as cnp
from libc.math cimport NAN, fabs, isnan
from libc.string cimport memcpy

from vsqp_link._arrays cimport _data

cnp.import_array()


def observe(cnp.ndarray outputs_, cnp.ndarray y0_, cnp.ndarray peak_, cnp.ndarray rise_,
            cnp.ndarray target_, cnp.ndarray prev_y_, int j, double sign, double prev_t,
            double t, double start):
    """One tick of an open step, for signals (B, W) at ``t`` [us]: the four outputs,
    then (W = 7) the body rates. ``peak`` (B, 4) keeps each output's signed deviation
    from ``y0`` (B, W) of largest magnitude; ``rise`` (B,), NaN until the
    output ``j`` crosses ``target`` (B,) in the direction ``sign``, then the crossing's
    time after ``start`` [s], interpolated linearly between the previous tick
    (``prev_t``, ``prev_y``) and this one; ``prev_y`` becomes this tick's output ``j``."""
    cdef Py_ssize_t B = cnp.PyArray_DIM(outputs_, 0), b, i
    cdef Py_ssize_t W = cnp.PyArray_DIM(outputs_, 1) if cnp.PyArray_NDIM(outputs_) == 2 else 0
    if W < 4 or not 0 <= j < W:
        raise ValueError(f"kernel argument: expected (B, W >= 4) signals and 0 <= j < W")
    cdef double* y = _data(outputs_, W * B, False)
    cdef double* y0 = _data(y0_, W * B, False)
    cdef double* peak = _data(peak_, 4 * B, True)
    cdef double* rise = _data(rise_, B, True)
    cdef double* target = _data(target_, B, False)
    cdef double* prev_y = _data(prev_y_, B, True)
    cdef double dev, yj, frac, crossing
    for b in range(B):
        for i in range(4):
            dev = y[W * b + i] - y0[W * b + i]
            if fabs(dev) > fabs(peak[4 * b + i]):
                peak[4 * b + i] = dev
        yj = y[W * b + j]
        if isnan(rise[b]) and sign * (yj - target[b]) >= 0:
            frac = (target[b] - prev_y[b]) / (1.0 if yj == prev_y[b] else yj - prev_y[b])
            if frac < 0.0:
                frac = 0.0
            elif frac > 1.0:
                frac = 1.0
            crossing = prev_t + frac * (t - prev_t)
            rise[b] = (crossing - start) * 1e-6
        prev_y[b] = yj


def count_at_limit(cnp.ndarray u_, cnp.ndarray lower_, cnp.ndarray upper_,
                   cnp.ndarray counts_):
    """Add one to ``counts`` (B,) int64 for each vehicle with a command of ``u`` (B, n)
    at or beyond a limit ``lower`` / ``upper`` (n,)."""
    cdef Py_ssize_t B = cnp.PyArray_DIM(u_, 0), n = cnp.PyArray_DIM(u_, 1), b, i
    cdef double* u = _data(u_, n * B, False)
    cdef double* lower = _data(lower_, n, False)
    cdef double* upper = _data(upper_, n, False)
    if (cnp.PyArray_TYPE(counts_) != cnp.NPY_INT64 or not cnp.PyArray_IS_C_CONTIGUOUS(counts_)
            or cnp.PyArray_SIZE(counts_) != B or not cnp.PyArray_ISWRITEABLE(counts_)):
        raise ValueError(f"kernel argument: expected {B} contiguous writable int64")
    cdef cnp.int64_t* counts = <cnp.int64_t*> cnp.PyArray_DATA(counts_)
    for b in range(B):
        for i in range(n):
            if u[n * b + i] <= lower[i] or u[n * b + i] >= upper[i]:
                counts[b] += 1
                break


def remember(cnp.ndarray outputs_ring_, cnp.ndarray rates_ring_, Py_ssize_t slot,
             cnp.ndarray outputs_, rates_):
    """Copy one tick's outputs (B, 4) and body rates (B, 3) into row ``slot`` of the
    rings (S, B, 4) and (S, B, 3) of the last ticks (NaN rates where ``rates`` is None):
    the observer keeps values, not the arrays the loop writes again next tick."""
    cdef Py_ssize_t S = cnp.PyArray_DIM(outputs_ring_, 0)
    cdef Py_ssize_t B = cnp.PyArray_DIM(outputs_, 0), i
    if (cnp.PyArray_NDIM(outputs_ring_) != 3 or cnp.PyArray_NDIM(rates_ring_) != 3
            or cnp.PyArray_DIM(rates_ring_, 0) != S or not 0 <= slot < S):
        raise ValueError("kernel argument: expected rings (S, B, 4), (S, B, 3), 0 <= slot < S")
    cdef double* y_ring = _data(outputs_ring_, S * B * 4, True) + slot * B * 4
    cdef double* w_ring = _data(rates_ring_, S * B * 3, True) + slot * B * 3
    cdef double* y = _data(outputs_, 4 * B, False)
    memcpy(y_ring, y, 4 * B * sizeof(double))
    if rates_ is None:
        for i in range(3 * B):
            w_ring[i] = NAN
    else:
        memcpy(w_ring, _data(<cnp.ndarray?> rates_, 3 * B, False), 3 * B * sizeof(double))
