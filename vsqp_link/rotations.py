"""A fixed world vector in body axes, for the navigation sensors (the magnetometer).

Quaternions are ``[w, x, y, z]`` arrays of shape (B, 4), Hamilton convention, rotating
body (FRD) vectors into the world (NED) frame. The rotation is one flattened outer
product of the quaternion with itself times a constant matrix: on arrays of a few
elements numpy's cost is per call, not per element, and for a batch it is one
(B, 16) x (16, 3) matrix product. (The tick's own rotations are in the compiled
kernels.)
"""

from __future__ import annotations

import numpy as np

__all__ = ["FixedWorldVector"]


# the flattened outer products a[:, i] b[:, j], (i, j) row-major, by two column takes:
# faster than broadcasting (B, m, 1) * (B, 1, n) for one vehicle and for a thousand
_I4, _J4 = np.repeat(np.arange(4), 4), np.tile(np.arange(4), 4)


def _outer44(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a.take(_I4, axis=1) * b.take(_J4, axis=1)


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
