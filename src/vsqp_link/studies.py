"""Studies that fly the control laws through the bridge and report figures.

- :func:`filtering_study`: ANDI's yaw-to-a_z coupling relative to INDI's under both
  measurement-pipeline forms and several cut-offs (docs/math.md, "The control laws": filtering).
- :func:`saturation_study`: a yaw step that drives the fast motors into their limits,
  WLS allocation weighted to keep a_z (paper section 6).

Both run the same loop as ``vsqp-link hil``, without a log.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from vsqp_link.airframe import OUTPUTS, Airframe
from vsqp_link.analysis.montecarlo import (
    MonteCarloSummary,
    parse_parameters,
    sample_beliefs,
    summarize,
)
from vsqp_link.control import (
    Allocation,
    ControllerConfig,
    ControllerKind,
    FilterForm,
    LawConfig,
    OuterLoopConfig,
    PipelineConfig,
)
from vsqp_link.errors import ConfigError
from vsqp_link.hil.bridge import Bridge
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.hil.trace import Trace
from vsqp_link.plans import builtin_timeline
from vsqp_link.timeline import Step, Timeline

__all__ = [
    "FilteringRow",
    "MonteCarloRun",
    "monte_carlo",
    "SaturationResult",
    "attainable_output",
    "filtering_study",
    "fly",
    "saturation_study",
]

UNIT_YAW_STEP = Timeline(
    "unit-yaw-step", 0.6, (Step("r_dot", 1.0, 0.1, 0.5),), "Unit yaw-acceleration step"
)
INNER_ONLY = OuterLoopConfig(attitude=False, altitude=False)


def fly(
    airframe: Airframe,
    config: ControllerConfig,
    sequence: Timeline,
    trace: Trace | None = None,
    **bridge_kwargs: object,
) -> tuple[float, float | None]:
    """Fly one law over one sequence; ``(peak_az, rise_time_s)`` of its first step."""
    sinks = [trace] if trace is not None else []
    bridge = Bridge(airframe, sinks=sinks, **bridge_kwargs)  # type: ignore[arg-type]
    fc = LoopbackFlightController(airframe, {config.kind: config})
    outcome = bridge.fly(fc, config.kind, sequence)
    step = outcome.steps[0]
    return step.peak_az, step.rise_time_s


@dataclass(frozen=True)
class FilteringRow:
    """One line of the filtering study."""

    form: str
    cutoff_hz: float | None
    indi_peak_az: float
    andi_peak_az: float

    @property
    def ratio(self) -> float:
        return abs(self.andi_peak_az) / abs(self.indi_peak_az)


def filtering_study(
    airframe: Airframe,
    cutoffs_hz: Iterable[float | None] = (5.0, 10.0, 20.0, 50.0),
    forms: Iterable[FilterForm] = (FilterForm.SYNCHRONOUS, FilterForm.COMPLEMENTARY),
    **law: object,
) -> list[FilteringRow]:
    """ANDI/INDI a_z peak on a unit yaw-acceleration step, perfect sensors, inner loop only.

    ``law`` overrides other :class:`LawConfig` fields (e.g. ``andi_gain``).
    """
    rows = []
    for form in forms:
        for cutoff in cutoffs_hz:
            pipe = PipelineConfig(form=FilterForm(form), cutoff_hz=cutoff)
            peaks = {}
            for kind in (ControllerKind.INDI, ControllerKind.ANDI):
                cfg = ControllerConfig(LawConfig(kind=kind, pipeline=pipe, **law), INNER_ONLY)  # type: ignore[arg-type]
                peaks[kind], _ = fly(airframe, cfg, UNIT_YAW_STEP)
            rows.append(
                FilteringRow(
                    form.value, cutoff, peaks[ControllerKind.INDI], peaks[ControllerKind.ANDI]
                )
            )
    return rows


@dataclass(frozen=True)
class SaturationResult:
    """How each law flies a step beyond what the motors allow.

    Attributes
    ----------
    amplitude : float
        The demanded step.
    attainable : float
        The largest steady step from hover on the stepped axis, of the step's sign,
        that the motor limits allow with the other outputs at hover
        (:func:`attainable_output`).
    max_az_error : dict
        Per law, the largest |a_z - a_z demand| during the step [m/s^2].
    time_to_attain_s : dict
        Per law, the time from the step start until the stepped output first reaches
        95 % of ``attainable`` (of the amplitude, if that is smaller) [s]; None: never.
    saturated_fraction : dict
        Per law, the share of the step's ticks with a motor command at a limit.
    """

    amplitude: float
    attainable: float
    max_az_error: dict[str, float]
    time_to_attain_s: dict[str, float | None]
    saturated_fraction: dict[str, float]


ATTAIN_FRACTION = 0.95


def attainable_output(airframe: Airframe, axis: int, sign: float) -> float:
    """The largest (``sign`` > 0) or most negative steady step from hover of output
    ``axis`` within the motor limits while the other outputs hold hover: a linear
    programme over ``F_u u`` with ``u_min <= u <= u_max`` (scipy's HiGHS)."""
    from scipy.optimize import linprog

    F_u = airframe.F_u
    others = [i for i in range(F_u.shape[0]) if i != axis]
    result = linprog(
        -np.sign(sign) * F_u[axis],
        A_eq=F_u[others],
        b_eq=airframe.hover_outputs[others],
        bounds=list(zip(airframe.u_min, airframe.u_max, strict=True)),
    )
    if not result.success:
        raise ConfigError(f"{airframe.name}: no motor command holds hover ({result.message})")
    return float(F_u[axis] @ result.x - airframe.hover_outputs[axis])


def saturation_study(airframe: Airframe, sequence: Timeline | None = None) -> SaturationResult:
    """Fly the large yaw step with WLS allocation (a_z weighted above yaw)."""
    sequence = sequence or builtin_timeline("yaw-step-large")
    step = sequence.steps[0]
    axis = OUTPUTS.index(step.axis)
    sign = float(np.sign(step.amplitude))
    attainable = attainable_output(airframe, axis, sign)
    target = ATTAIN_FRACTION * min(abs(step.amplitude), abs(attainable))
    errors, saturated, attained = {}, {}, {}
    for kind in (ControllerKind.ANDI, ControllerKind.INDI, ControllerKind.LL_INDI):
        trace = Trace()
        cfg = ControllerConfig(LawConfig(kind=kind, allocation=Allocation.WLS))
        fly(airframe, cfg, sequence, trace)
        t, y = trace.window("outputs", step.start_s, step.end_s)
        _, yd = trace.window("y_desired", step.start_s, step.end_s)
        _, cmd = trace.window("command", step.start_s, step.end_s)
        errors[kind.value] = float(np.abs(y[:, 0, 0] - yd[:, 0, 0]).max())
        step_from_hover = y[:, 0, axis] - airframe.hover_outputs[axis]
        reached = np.nonzero(sign * step_from_hover >= target)[0]
        attained[kind.value] = float(t[reached[0]] - step.start_s) if len(reached) else None
        at_limit = (cmd <= airframe.u_min + 1e-6) | (cmd >= airframe.u_max - 1e-6)
        saturated[kind.value] = float(at_limit.any(axis=-1).mean())
    return SaturationResult(step.amplitude, attainable, errors, attained, saturated)


@dataclass(frozen=True)
class MonteCarloRun:
    """A Monte Carlo run: its summary and the a_z traces for the envelope figure."""

    summary: MonteCarloSummary
    t_s: np.ndarray
    indi_az: np.ndarray
    andi_nominal_az: np.ndarray
    andi_az: np.ndarray  # (T, n)


MONTE_CARLO_BYTES_PER_REALISATION = 40_000
"""Memory a realisation of :func:`monte_carlo` takes at most: its beliefs and the law's
constants, the plant's and the law's state, its a_z over the step and its step result
(measured: 30 kB each, peak resident memory at 2,000 and 8,000 realisations)."""


def monte_carlo_memory_bytes(n: int) -> int:
    """About the peak memory [bytes] :func:`monte_carlo` takes for ``n`` realisations."""
    return 200_000_000 + n * MONTE_CARLO_BYTES_PER_REALISATION


def monte_carlo(
    airframe: Airframe,
    parameters: list[str],
    uncertainty: float = 0.25,
    n: int = 500,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> MonteCarloRun:
    """Yaw step (Fig. 8): INDI, nominal ANDI, and ``n`` ANDI with perturbed inversions.

    The plant keeps the true parameters; each realisation's ANDI inverts perturbed ones
    (its actuator model and estimator keep the true ones, as in the paper). The ``n``
    realisations fly as one batch through the same bridge, plant and law code as a
    single vehicle. Perfect sensors, inner loop only, default pipeline.
    """
    parsed = parse_parameters(airframe, parameters)
    beliefs = sample_beliefs(airframe, parsed, uncertainty, n, np.random.default_rng(seed))
    sequence = UNIT_YAW_STEP
    step = sequence.steps[0]

    def az(trace: Trace) -> tuple[np.ndarray, np.ndarray]:
        t, y = trace.window("outputs", step.start_s, step.end_s)
        return t - t[0], y[:, :, 0] - y[:1, :, 0]

    traces = {}
    peaks = {}
    for kind in (ControllerKind.INDI, ControllerKind.ANDI):
        trace = Trace()
        cfg = ControllerConfig(LawConfig(kind=kind), INNER_ONLY)
        peaks[kind], _ = fly(airframe, cfg, sequence, trace)
        traces[kind] = trace
    # as in the paper, the perturbed values enter ANDI's inversion only
    law = LawConfig(
        kind=ControllerKind.ANDI,
        inversion_eps_u=beliefs.eps_u,
        inversion_F_u=beliefs.F_u,
        inversion_F_udot=beliefs.F_udot,
    )
    batch_trace = Trace(fields=("outputs",))  # a_z over the step is all the envelope needs
    bridge = Bridge(airframe, sinks=[batch_trace], batch=n)
    fc = LoopbackFlightController(
        airframe, {ControllerKind.ANDI: ControllerConfig(law, INNER_ONLY)}
    )
    outcome = bridge.fly(fc, ControllerKind.ANDI, sequence, progress=progress)
    batch_peaks = np.array([s.peak_az for s in outcome.steps])
    summary = summarize(
        parameters,
        uncertainty,
        seed,
        peaks[ControllerKind.INDI],
        peaks[ControllerKind.ANDI],
        batch_peaks,
    )
    t, indi = az(traces[ControllerKind.INDI])
    _, nominal = az(traces[ControllerKind.ANDI])
    _, batch = az(batch_trace)
    return MonteCarloRun(summary, t, indi[:, 0], nominal[:, 0], batch)
