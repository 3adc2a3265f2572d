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

from dataclasses import dataclass

import numpy as np

from vsqp_link.errors import ConfigError

__all__ = ["PseudoInverse", "WeightedLeastSquares", "WlsWeights", "wls_solve"]


class PseudoInverse:
    """``du = B^+ rhs``; the bounds are not used (the command is clipped later)."""

    def __init__(self, B: np.ndarray) -> None:
        self.P = np.linalg.pinv(B)

    def allocate(self, rhs: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        return (self.P @ rhs[..., None])[..., 0]


def wls_solve(
    A: np.ndarray,
    b: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    x0: np.ndarray | None = None,
    max_iter: int = 100,
) -> tuple[np.ndarray, int]:
    """Bounded linear least squares ``min ||A x - b||`` by a primal active-set method.

    Parameters
    ----------
    A : numpy.ndarray, shape (k, n), full column rank
    b : numpy.ndarray, shape (k,)
    lower, upper : numpy.ndarray, shape (n,)
    x0 : numpy.ndarray, shape (n,), optional
        Starting point (clipped into the bounds); the working set starts with the
        bounds it touches.
    max_iter : int
        Iteration limit; the best feasible point so far is returned when reached.

    Returns
    -------
    x : numpy.ndarray, shape (n,)
    iterations : int
    """
    n = A.shape[1]
    x = np.clip(np.zeros(n) if x0 is None else x0, lower, upper)
    # working set: -1 lower bound active, +1 upper bound active, 0 free
    W = np.where(x <= lower, -1, np.where(x >= upper, 1, 0))
    for it in range(1, max_iter + 1):
        free = W == 0
        r = b - A @ x
        p = np.zeros(n)
        if free.any():
            p[free] = np.linalg.lstsq(A[:, free], r, rcond=None)[0]
        x_opt = x + p
        inside = (x_opt >= lower) & (x_opt <= upper)
        if np.all(inside[free]):
            x = x_opt
            grad = A.T @ (A @ x - b)
            # multipliers of the active bounds: must be >= 0 at the optimum
            lam = np.where(W == -1, grad, np.where(W == 1, -grad, np.inf))
            i = int(np.argmin(lam))
            if lam[i] >= -1e-12 * max(1.0, float(np.abs(grad).max())):
                return x, it
            W[i] = 0
        else:
            # step to the first bound the direction meets, and hold it
            with np.errstate(divide="ignore", invalid="ignore"):
                dist = np.where(p < 0, (lower - x) / p, np.where(p > 0, (upper - x) / p, np.inf))
            dist[~free] = np.inf
            i = int(np.argmin(dist))
            alpha = float(np.clip(dist[i], 0.0, 1.0))
            x = np.clip(x + alpha * p, lower, upper)
            W[i] = -1 if p[i] < 0 else 1
            x[i] = lower[i] if p[i] < 0 else upper[i]
    return x, max_iter


@dataclass(frozen=True)
class WlsWeights:
    """Weights of :class:`WeightedLeastSquares`.

    Attributes
    ----------
    output : tuple of float
        Diagonal of ``W_v``, one per output (larger: that output is kept closer to
        its demand when the actuators cannot meet all of them).
    actuator : tuple of float
        Diagonal of ``W_u``, one per actuator (regularisation).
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
        self.iterations = 0

    def allocate(self, rhs: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        batch, n = lower.shape
        out = np.empty_like(lower)
        Bb = np.broadcast_to(self.B, (batch, *self.B.shape[-2:]))
        Wv = np.broadcast_to(self.Wv, rhs.shape)
        reg = np.diag(self.Wu)
        zeros = np.zeros(n)
        for i in range(batch):
            A = np.vstack([Wv[i][:, None] * Bb[i], reg])
            b = np.concatenate([Wv[i] * rhs[i], zeros])
            out[i], self.iterations = wls_solve(A, b, lower[i], upper[i], max_iter=self.max_iter)
        return out
