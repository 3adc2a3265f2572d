"""Quaternion helpers shared by the plant and the controllers.

Quaternions are ``[w, x, y, z]`` arrays of shape (B, 4), Hamilton convention, rotating
body (FRD) vectors into the world (NED) frame. Each product is one flattened outer
product times a constant matrix: on arrays of a few elements numpy's cost is per call,
not per element, so fewer calls is faster; and for a batch it is one (B, 16) x (16, k)
matrix product, where a stack of B tiny matrix products would go one by one.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "FixedWorldVector",
    "heading_rad",
    "ned_to_body",
    "quat_multiply",
]


def _product_tensor() -> np.ndarray:
    # (q r)[row] = sum over i, j of q[i] r[j] P[4 i + j, row]
    T = np.zeros((4, 4, 4))
    signs = {
        (0, 0, 0): 1,
        (0, 1, 1): -1,
        (0, 2, 2): -1,
        (0, 3, 3): -1,
        (1, 1, 0): 1,
        (1, 0, 1): 1,
        (1, 3, 2): -1,
        (1, 2, 3): 1,
        (2, 2, 0): 1,
        (2, 3, 1): 1,
        (2, 0, 2): 1,
        (2, 1, 3): -1,
        (3, 3, 0): 1,
        (3, 2, 1): -1,
        (3, 1, 2): 1,
        (3, 0, 3): 1,
    }  # (row of the product, component of q, component of r)
    for (row, qi, ri), s in signs.items():
        T[qi, ri, row] = s
    return T.reshape(16, 4)


_PRODUCT = _product_tensor()

# the flattened outer products a[:, i] b[:, j], (i, j) row-major, by two column takes:
# faster than broadcasting (B, m, 1) * (B, 1, n) for one vehicle and for a thousand
_I4, _J4 = np.repeat(np.arange(4), 4), np.tile(np.arange(4), 4)


def _outer44(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a.take(_I4, axis=1) * b.take(_J4, axis=1)


def quat_multiply(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Hamilton product ``q r``, shape (B, 4)."""
    return _outer44(q, r) @ _PRODUCT


def heading_rad(q: np.ndarray) -> np.ndarray:
    """Yaw angle (ZYX Euler), shape (B,) [rad]."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def ned_to_body(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate NED vectors ``v`` (3,) or (B, 3) into body axes, shape (B, 3)."""
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    pure = np.zeros_like(q)
    pure[:, 1:] = v
    return quat_multiply(quat_multiply(conj, pure), q)[:, 1:]


def _rotation_forms() -> np.ndarray:
    """``S`` (3, 3, 16): ``R(q)[i, j] = outer(q, q).ravel() @ S[i, j]`` for unit ``q``.

    ``R`` is the body-to-NED rotation matrix, each entry written as a homogeneous
    quadratic form (``1 = w^2 + x^2 + y^2 + z^2``).
    """
    S = np.zeros((3, 3, 4, 4))
    w, x, y, z = range(4)

    def put(i: int, j: int, terms: list[tuple[int, int, float]]) -> None:
        for a, b, c in terms:
            if a == b:
                S[i, j, a, a] += c
            else:  # c a b, split over the two symmetric entries of the outer product
                S[i, j, a, b] += c / 2
                S[i, j, b, a] += c / 2

    put(0, 0, [(w, w, 1), (x, x, 1), (y, y, -1), (z, z, -1)])
    put(0, 1, [(x, y, 2), (w, z, -2)])
    put(0, 2, [(x, z, 2), (w, y, 2)])
    put(1, 0, [(x, y, 2), (w, z, 2)])
    put(1, 1, [(w, w, 1), (x, x, -1), (y, y, 1), (z, z, -1)])
    put(1, 2, [(y, z, 2), (w, x, -2)])
    put(2, 0, [(x, z, 2), (w, y, -2)])
    put(2, 1, [(y, z, 2), (w, x, 2)])
    put(2, 2, [(w, w, 1), (x, x, -1), (y, y, -1), (z, z, 1)])
    return S.reshape(3, 3, 16)


_ROTATION_FORMS = _rotation_forms()


class FixedWorldVector:
    """A constant NED vector ``v`` (3,), seen in body axes: ``R(q)^T v`` as one flattened
    outer product times a (16, 3) matrix made once (the magnetic field, gravity)."""

    def __init__(self, v: np.ndarray) -> None:
        self.ned = np.asarray(v, dtype=float)
        # (R^T v)_i = sum_j R[j, i] v_j
        self._form = np.einsum("jik,j->ki", _ROTATION_FORMS, self.ned)

    def in_body(self, q: np.ndarray) -> np.ndarray:
        """The vector in the body axes of attitudes ``q`` (B, 4), shape (B, 3)."""
        return _outer44(q, q) @ self._form
