"""Monte Carlo sensitivity of ANDI to the actuator model it inverts (paper section 7.1).

The plant keeps the true airframe; the controller believes a perturbed one: each
uncertain parameter is multiplied by ``1 + U(-uncertainty, +uncertainty)``,
independently per parameter and realisation, from a seeded generator.

Parameter names refer to *motor types*, numbered by corner frequency (type 1 is the
slowest; on the VSQP type 1 is front/back, type 2 right/left): ``e1, e2`` (corner
frequency), ``k1, k2`` (thrust), ``tau1, tau2`` (drag torque), ``beta1, beta2``
(propeller inertia).
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass

import numpy as np

from vsqp_link.airframe import MAX_CORNER_FREQUENCY_RAD_S, Airframe
from vsqp_link.errors import ConfigError

__all__ = [
    "Beliefs",
    "MonteCarloSummary",
    "beliefs",
    "draw_factors",
    "parse_parameters",
    "summarize",
]

_FIELDS = {
    "e": "corner_frequency_rad_s",
    "k": "thrust_n_per_pprz",
    "tau": "yaw_torque_nm_per_pprz",
    "beta": "prop_inertia_nm_per_pprz_s",
}
_NAME = re.compile(r"^(e|k|tau|beta)([1-9][0-9]*)$")


def motor_types(airframe: Airframe) -> list[np.ndarray]:
    """Motor indices per type, types ordered by corner frequency (slowest first)."""
    return [np.nonzero(airframe.eps_u == e)[0] for e in np.unique(airframe.eps_u)]


def parse_parameters(airframe: Airframe, names: list[str]) -> list[tuple[str, np.ndarray]]:
    """``[(field, motor indices)]`` for names like ``e2`` or ``k1``; errors name the bad one."""
    types = motor_types(airframe)
    out = []
    for name in names:
        match = _NAME.match(name.strip())
        if not match:
            raise ConfigError(
                f"--parameter: unknown parameter {name!r} (expected e, k, tau or beta followed "
                f"by a motor type 1..{len(types)}, e.g. e2)"
            )
        kind, index = match.group(1), int(match.group(2))
        if index > len(types):
            raise ConfigError(f"--parameter: {name!r}: the airframe has {len(types)} motor type(s)")
        out.append((_FIELDS[kind], types[index - 1]))
    if not out:
        raise ConfigError("--parameter: name at least one uncertain parameter")
    return out


@dataclass(frozen=True)
class Beliefs:
    """What each realisation's controller believes: (n, ...) arrays."""

    eps_u: np.ndarray
    F_u: np.ndarray
    F_udot: np.ndarray
    factors: np.ndarray  # (n, parameters): the multipliers drawn


def draw_factors(
    parameters: list[tuple[str, np.ndarray]],
    uncertainty: float,
    n: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """The multipliers of ``n`` realisations, ``(n, parameters)``: uniform in
    ``1 +/- uncertainty``, row after row from ``rng``."""
    if not 0 < uncertainty < 1:
        raise ConfigError(f"--uncertainty must be in (0, 1), got {uncertainty}")
    if n < 1:
        raise ConfigError(f"--n must be at least 1, got {n}")
    return 1.0 + rng.uniform(-uncertainty, uncertainty, size=(n, len(parameters)))


def beliefs(
    airframe: Airframe, parameters: list[tuple[str, np.ndarray]], factors: np.ndarray
) -> Beliefs:
    """What a controller believes of ``airframe`` with each row of ``factors`` applied:
    the motors' values multiplied, parameter after parameter, and the effectiveness of
    each realisation from :meth:`~vsqp_link.airframe.Airframe.effectiveness` (the
    batch in one call). A belief must be an airframe that could fly (its motors'
    corner frequencies in range, every output controllable, its hover trim within
    the motors' ranges); the error names the first realisation that is not."""
    factors = np.asarray(factors, dtype=float)
    columns = {
        name: np.tile([float(getattr(m, name)) for m in airframe.motors], (len(factors), 1))
        for name in _FIELDS.values()
    }
    for (name, idx), f in zip(parameters, factors.T, strict=True):
        columns[name][:, idx] *= f[:, None]
    eps = columns["corner_frequency_rad_s"]
    F_u, F_udot = airframe.effectiveness(
        columns["thrust_n_per_pprz"],
        columns["yaw_torque_nm_per_pprz"],
        columns["prop_inertia_nm_per_pprz_s"],
    )
    _check_flyable(airframe, eps, F_u)
    return Beliefs(eps, F_u, F_udot, factors)


def _check_flyable(airframe: Airframe, eps: np.ndarray, F_u: np.ndarray) -> None:
    """:func:`beliefs`' checks, those an airframe of the believed values would fail."""
    bad = np.flatnonzero((eps > MAX_CORNER_FREQUENCY_RAD_S).any(axis=1))
    if bad.size:
        raise ConfigError(
            f"--uncertainty: realisation {bad[0]} believes a corner frequency beyond any "
            f"motor's ({eps[bad[0]].max():g} rad/s, at most {MAX_CORNER_FREQUENCY_RAD_S:g})"
        )
    bad = np.flatnonzero(np.linalg.matrix_rank(F_u) < F_u.shape[-2])
    if bad.size:
        raise ConfigError(
            f"--uncertainty: realisation {bad[0]} believes an effectiveness that is "
            "rank-deficient: its motors could not control every output independently"
        )
    trim = np.linalg.pinv(F_u) @ airframe.hover_outputs
    out = np.flatnonzero(((trim < airframe.u_min) | (trim > airframe.u_max)).any(axis=1))
    if out.size:
        raise ConfigError(
            f"--uncertainty: realisation {out[0]} believes a vehicle that cannot hover (a "
            f"hover trim of {trim[out[0]].round().tolist()} pprz, outside the motors' ranges)"
        )


@dataclass(frozen=True)
class MonteCarloSummary:
    """The figures of a Monte Carlo run (peaks signed, m/s^2, positive down)."""

    parameters: list[str]
    uncertainty: float
    n: int
    seed: int
    indi_peak_az: float
    andi_nominal_peak_az: float
    andi_worst_peak_az: float
    fraction_worse_than_indi: float
    percentiles: dict[str, float]

    def as_json(self) -> dict[str, object]:
        return asdict(self)


def summarize(
    parameters: list[str],
    uncertainty: float,
    seed: int,
    indi_peak: float,
    nominal_peak: float,
    peaks: np.ndarray,
) -> MonteCarloSummary:
    """Worst realisation (largest |peak|), fraction above INDI's, percentiles of |peak|."""
    worst = float(peaks[np.argmax(np.abs(peaks))])
    pct = {
        f"p{q}": float(v)
        for q, v in zip(
            (5, 25, 50, 75, 95), np.percentile(np.abs(peaks), (5, 25, 50, 75, 95)), strict=True
        )
    }
    return MonteCarloSummary(
        parameters=parameters,
        uncertainty=uncertainty,
        n=len(peaks),
        seed=seed,
        indi_peak_az=indi_peak,
        andi_nominal_peak_az=nominal_peak,
        andi_worst_peak_az=worst,
        fraction_worse_than_indi=float(np.mean(np.abs(peaks) > abs(indi_peak))),
        percentiles=pct,
    )
