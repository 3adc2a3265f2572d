"""Control allocation: from a demanded output increment to actuator increments.

Two allocators with one call, ``allocate(B, rhs, lower, upper) -> du``:

- :class:`PseudoInverse`: ``du = B^+ rhs``, the unconstrained case of (5) and (10);
  limits are applied afterwards by clipping the command.
- :class:`WeightedLeastSquares`: the active-set WLS of Haerkegaard (2002), as used by
  Smeur et al. (2017) and Paparazzi's ``wls_alloc.c``::

      minimise ||gamma W_v (B du - rhs)||^2 + ||W_u (du - du_pref)||^2
      subject to lower <= du <= upper

Shapes: ``B`` is ``(m, n)`` or ``(Bb, m, n)``; ``rhs`` is ``(Bb, m)``; bounds ``(Bb, n)``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vsqp_link.errors import ConfigError
from vsqp_link.kernels import compiled

if TYPE_CHECKING:
    from vsqp_link.control import _kernel as _compiled
else:
    _compiled = compiled("vsqp_link.control._kernel")

__all__ = ["PseudoInverse", "WeightedLeastSquares", "WlsWeights", "wls_solve"]


@functools.lru_cache(maxsize=32)
def _pinv(shape: tuple[int, ...], data: bytes) -> np.ndarray:
    P = np.linalg.pinv(np.frombuffer(data).reshape(shape))
    P.flags.writeable = False  # (shared by every law of the same B)
    return P


class PseudoInverse:
    """``du = B^+ rhs``; the bounds are not used (the command is clipped later).

    One matrix's ``B^+`` is computed once for its values: a flight's setup is most of a
    short flight of one vehicle, and the SVD was more than half of the law's design.
    """

    def __init__(self, B: np.ndarray) -> None:
        B = np.asarray(B, dtype=float)
        if B.ndim == 2:
            self.P = _pinv(B.shape, B.tobytes())
        else:  # (a batch of beliefs: one call for all of them)
            self.P = np.linalg.pinv(B)

    def allocate(self, rhs: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        out: np.ndarray = (self.P @ rhs[..., None])[..., 0]
        return out


def wls_solve(
    A: np.ndarray,
    b: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    max_iter: int = 100,
) -> tuple[np.ndarray, int]:
    """Bounded linear least squares ``min ||A x - b||`` by a primal active-set method
    (compiled: ``control/_kernel.pyx``, ``_wls``, the same solver a control tick runs).

    From ``x = clip(0)``, with the bounds it touches active, each iteration solves the
    unconstrained problem on the free variables (Householder QR); if that stays inside
    the bounds, the bound with the most negative multiplier is freed (done when none
    is negative), otherwise the step stops at the first bound met, which becomes active.

    Parameters
    ----------
    A : numpy.ndarray, shape (k, n), full column rank
    b : numpy.ndarray, shape (k,)
    lower, upper : numpy.ndarray, shape (n,)
    max_iter : int
        Iteration limit; the best feasible point so far is returned when reached.

    Returns
    -------
    x : numpy.ndarray, shape (n,)
    iterations : int
    """
    f = np.ascontiguousarray
    A = f(A, dtype=float)
    x = np.empty(A.shape[1])
    it = _compiled.wls_solve_into(
        A, f(b, dtype=float), f(lower, dtype=float), f(upper, dtype=float), x, max_iter
    )
    return x, it


@dataclass(frozen=True)
class WlsWeights:
    """Weights of :class:`WeightedLeastSquares`.

    Attributes
    ----------
    output : tuple of float
        Diagonal of ``W_v``, one per output (larger: that output is kept closer to
        its demand when the actuators cannot meet all of them).
    actuator : tuple of float or None
        Diagonal of ``W_u``, one per actuator (regularisation); ``None``: 1 for every
        actuator.
    gamma : float
        Priority of the outputs over the actuator regularisation.
    """

    output: tuple[float, ...] = (100.0, 10.0, 10.0, 1.0)
    actuator: tuple[float, ...] | None = None
    gamma: float = 1000.0


class WeightedLeastSquares:
    """Active-set WLS allocation with actuator limits (see the module docstring).

    The output rows are scaled to unit norm before weighting, so that the weights
    compare outputs of different units on equal terms.
    """

    def __init__(self, B: np.ndarray, weights: WlsWeights | None = None, max_iter: int = 100):
        weights = weights or WlsWeights()
        B = np.asarray(B, dtype=float)
        m, n = B.shape[-2:]
        if len(weights.output) != m:
            raise ConfigError(
                f"WLS output weights: expected {m} (one per output), got {len(weights.output)}"
            )
        w_u = np.ones(n) if weights.actuator is None else np.asarray(weights.actuator, float)
        if w_u.shape != (n,):
            raise ConfigError(
                f"WLS actuator weights: expected {n} (one per actuator), got {w_u.size}"
            )
        # rows scaled to unit norm: a residual of 1 then costs as much as 1 pprz on
        # any output, and the weights compare outputs of different units fairly
        row_norm = np.linalg.norm(B, axis=-1)
        self.Wv = weights.gamma * np.asarray(weights.output, float) / row_norm
        self.Wu = w_u
        self.B = B
        self.max_iter = max_iter
        # the stacked problem min ||A du - [W_v rhs; 0]||, A = [W_v B; W_u], (Bb, m + n, n)
        # or (m + n, n): what the control kernel solves each tick
        reg = np.broadcast_to(np.diag(w_u), (*B.shape[:-2], n, n))
        self.A = np.concatenate([self.Wv[..., :, None] * B, reg], axis=-2)

    def allocate(self, rhs: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """``du`` (Bb, n) for demands ``rhs`` (Bb, m) within the bounds (Bb, n)."""
        batch, n = lower.shape
        out = np.empty_like(lower)
        A = np.broadcast_to(self.A, (batch, *self.A.shape[-2:]))
        Wv = np.broadcast_to(self.Wv, rhs.shape)
        zeros = np.zeros(n)
        for i in range(batch):
            b = np.concatenate([Wv[i] * rhs[i], zeros])
            out[i] = wls_solve(A[i], b, lower[i], upper[i], max_iter=self.max_iter)[0]
        return out
