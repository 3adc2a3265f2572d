# cython: language_level=3
"""How the kernels take numpy arrays: a checked pointer to the data, through numpy's C
API (a typed memoryview costs about half a microsecond per argument and call)."""

cimport numpy as cnp


cdef inline double* _data(cnp.ndarray a, Py_ssize_t size, bint write) except NULL:
    """The data of a C-contiguous float64 array of ``size`` elements (writable when
    ``write``): taking it costs far less than a typed memoryview."""
    if (cnp.PyArray_TYPE(a) != cnp.NPY_DOUBLE or not cnp.PyArray_IS_C_CONTIGUOUS(a)
            or cnp.PyArray_SIZE(a) != size or (write and not cnp.PyArray_ISWRITEABLE(a))):
        raise ValueError(f"kernel argument: expected {size} contiguous float64"
                         f"{' writable' if write else ''}, got {(<object> a).dtype} "
                         f"{(<object> a).shape}")
    return <double*> cnp.PyArray_DATA(a)


cdef inline unsigned char* _flags(cnp.ndarray a, Py_ssize_t size, bint write) except NULL:
    """The same for an array of flags (bool or uint8)."""
    if (cnp.PyArray_ITEMSIZE(a) != 1 or not cnp.PyArray_IS_C_CONTIGUOUS(a)
            or cnp.PyArray_SIZE(a) != size or (write and not cnp.PyArray_ISWRITEABLE(a))):
        raise ValueError(f"kernel argument: expected {size} contiguous bytes, "
                         f"got {(<object> a).dtype}")
    return <unsigned char*> cnp.PyArray_DATA(a)


cdef inline cnp.int64_t* _int64s(object a, Py_ssize_t size) except NULL:
    """The data of a C-contiguous writable int64 array of ``size`` elements (a count,
    a time, a cursor the kernel moves on)."""
    cdef cnp.ndarray x = <cnp.ndarray?> a
    if (cnp.PyArray_TYPE(x) != cnp.NPY_INT64 or not cnp.PyArray_IS_C_CONTIGUOUS(x)
            or cnp.PyArray_SIZE(x) != size or not cnp.PyArray_ISWRITEABLE(x)):
        raise ValueError(f"kernel argument: expected {size} contiguous writable int64")
    return <cnp.int64_t*> cnp.PyArray_DATA(x)


cdef inline cnp.ndarray _matrix(cnp.npy_intp rows, cnp.npy_intp cols):
    """A new C-contiguous float64 array (rows, cols), not initialised: a kernel's output."""
    cdef cnp.npy_intp d[2]
    d[0] = rows
    d[1] = cols
    return <cnp.ndarray> cnp.PyArray_SimpleNew(2, d, cnp.NPY_DOUBLE)


cdef inline cnp.ndarray _vector(cnp.npy_intp size, int typenum=cnp.NPY_DOUBLE):
    """A new array (size,) of ``typenum`` (float64 by default), not initialised."""
    cdef cnp.npy_intp d[1]
    d[0] = size
    return <cnp.ndarray> cnp.PyArray_SimpleNew(1, d, typenum)
