"""Actuator identification from step data (paper section 4).

The corner frequency of each actuator is the value that minimises the sum of squared
errors between a first-order model driven by the recorded commands and the measured
motor state, over the whole data set (``scipy.optimize.least_squares``). The model is
the zero-order-hold discretisation at the sample rate,
``u[k+1] = u[k] + (1 - exp(-e dt)) (c[k] - u[k])``, started from a fitted initial
state in every segment: a log of several runs starts each run from hover again, and a
sample missing from the log breaks the recursion, so the data are cut there (at the
``breaks_s`` given and wherever the time steps by more than 1.5 sample periods), and
each piece gets its own initial state while the corner frequency is shared. With
``asymmetric``, spin-up and spin-down have their own corner frequencies
(``e_up`` while the command is above the state, ``e_down`` below). Confidence intervals
come from the Jacobian at the optimum (95 %, normal approximation).

The two-phase fit is made in any case: where its spin-up and spin-down intervals do not
overlap, the actuator is not first-order (``phases_differ``), and the single corner
frequency is a compromise whose interval, computed as if the model were right,
understates its error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from vsqp_link._imports import imported
from vsqp_link.errors import ConfigError

__all__ = ["ActuatorFit", "fit_first_order"]


@dataclass(frozen=True)
class ActuatorFit:
    """The fit of one actuator (rad/s; ``*_ci95`` are half-widths)."""

    actuator: str
    corner_frequency_rad_s: float
    corner_frequency_ci95: float
    spin_up_rad_s: float | None
    spin_up_ci95: float | None
    spin_down_rad_s: float | None
    spin_down_ci95: float | None
    residual_rms_pprz: float
    samples: int
    phases_differ: bool = False
    """Spin-up and spin-down corner frequencies differ beyond both 95 % intervals."""

    def as_json(self) -> dict[str, object]:
        return dict(self.__dict__)


def _simulate(c: np.ndarray, u0: float, e_up: float, e_down: float, dt: float) -> np.ndarray:
    a_up, a_down = 1.0 - np.exp(-e_up * dt), 1.0 - np.exp(-e_down * dt)
    if e_up == e_down:  # linear: a first-order recursion, u[k+1] = (1 - a) u[k] + a c[k]
        signal = imported("scipy.signal")
        out: np.ndarray = signal.lfilter([0.0, a_up], [1.0, a_up - 1.0], c, zi=[u0])[0]
        return out
    u = np.empty_like(c)
    x = u0
    for k in range(len(c)):
        u[k] = x
        x += (a_up if c[k] > x else a_down) * (c[k] - x)
    return u


def _fit(
    c: np.ndarray, y: np.ndarray, bounds: list[int], dt: float, asymmetric: bool, e0: float
) -> tuple[np.ndarray, np.ndarray, float]:
    pieces = list(zip(bounds[:-1], bounds[1:], strict=True))
    n_e = 2 if asymmetric else 1

    def residual(p: np.ndarray) -> np.ndarray:
        e_up, e_down = (p[0], p[1]) if asymmetric else (p[0], p[0])
        return np.concatenate(
            [
                _simulate(c[a:b], u0, e_up, e_down, dt) - y[a:b]
                for (a, b), u0 in zip(pieces, p[n_e:], strict=True)
            ]
        )

    p0 = np.array([e0] * n_e + [y[a] for a, _ in pieces])
    lower = [1e-3] * n_e + [-np.inf] * len(pieces)
    res = optimize.least_squares(residual, p0, bounds=(lower, np.inf), x_scale="jac")
    dof = max(len(y) - len(p0), 1)
    sigma2 = float(res.fun @ res.fun) / dof
    try:
        cov = np.linalg.inv(res.jac.T @ res.jac) * sigma2
        ci = 1.96 * np.sqrt(np.diag(cov))
    except np.linalg.LinAlgError:
        ci = np.full(len(p0), np.inf)
    return res.x, ci, float(np.sqrt(np.mean(res.fun**2)))


def _pieces(t_s: np.ndarray, dt: float, breaks_s: np.ndarray | None) -> list[int]:
    """Start indices of the pieces the recursion runs over, and the end."""
    cuts = set((np.flatnonzero(np.diff(t_s) > 1.5 * dt) + 1).tolist())
    if breaks_s is not None:
        cuts.update(np.searchsorted(t_s, breaks_s).tolist())
    # a piece needs two samples: one for its fitted start, one for the recursion
    bounds = [0]
    for k in sorted(cuts):
        if 0 < k < len(t_s) and k - bounds[-1] >= 2:
            bounds.append(k)
    if len(t_s) - bounds[-1] < 2 and len(bounds) > 1:
        bounds.pop()
    return [*bounds, len(t_s)]


def fit_first_order(
    t_s: np.ndarray,
    commands: np.ndarray,
    measured: np.ndarray,
    names: list[str],
    asymmetric: bool = False,
    breaks_s: np.ndarray | None = None,
) -> list[ActuatorFit]:
    """Fit every actuator (columns of ``commands`` and ``measured``, shape (T, n)).

    ``breaks_s`` are the times where the actuators may have been reset (the starts of
    a log's runs): the recursion starts afresh there.
    """
    if len(t_s) < 10:
        raise ConfigError("too few samples to identify the actuators")
    dt = float(np.median(np.diff(t_s)))
    bounds = _pieces(t_s, dt, breaks_s)
    fits = []
    for j, name in enumerate(names):
        c, y = commands[:, j], measured[:, j]
        # a hover log's commands wander by a fraction of a pprz (float32 controls, the
        # loops' corrections): steps worth fitting move the command by more than 1 %
        if np.ptp(c) < 0.01 * max(float(np.max(np.abs(c))), 1.0):
            raise ConfigError(
                f"actuator {name!r} was never stepped (its command moved by "
                f"{np.ptp(c):.3g}): nothing to identify"
            )
        p_sym, ci_sym, rms = _fit(c, y, bounds, dt, False, 20.0)
        p_asym, ci_asym, rms_asym = _fit(c, y, bounds, dt, True, float(p_sym[0]))
        differ = bool(abs(p_asym[0] - p_asym[1]) > ci_asym[0] + ci_asym[1])
        up = down = up_ci = down_ci = None
        if asymmetric:
            up, down = float(p_asym[0]), float(p_asym[1])
            up_ci, down_ci = float(ci_asym[0]), float(ci_asym[1])
            rms = rms_asym
        fits.append(
            ActuatorFit(
                name,
                float(p_sym[0]),
                float(ci_sym[0]),
                up,
                up_ci,
                down,
                down_ci,
                rms,
                len(y),
                differ,
            )
        )
    return fits
