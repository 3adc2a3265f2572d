"""Studies that fly the control laws through the bridge and report figures.

- :func:`filtering_study`: ANDI's yaw-to-a_z coupling relative to INDI's under both
  measurement-pipeline forms and several cut-offs (docs/math.md, "The control laws": filtering).
- :func:`saturation_study`: a yaw step that drives the fast motors into their limits,
  WLS allocation weighted to keep a_z (paper section 6).

Both run the same loop as ``vsqp-link hil``, without a log.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np

from vsqp_link.airframe import OUTPUTS, Airframe
from vsqp_link.analysis.montecarlo import (
    MonteCarloSummary,
    beliefs,
    draw_factors,
    parse_parameters,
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
from vsqp_link.hil.trace import OutputWindow, Trace
from vsqp_link.plans import builtin_timeline
from vsqp_link.timeline import Step, Timeline
from vsqp_link.workers import Shared, run, split

__all__ = [
    "FilteringRow",
    "MonteCarloRun",
    "SATURATION_LAWS",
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
    laws: Sequence[Mapping[str, object]] = ({},),
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> list[FilteringRow]:
    """ANDI/INDI a_z peak on a unit yaw-acceleration step, perfect sensors, inner loop only.

    A row per law of ``laws`` (overrides of other :class:`LawConfig` fields, e.g.
    ``{"andi_gain": ActuatorGain.FIXED}``), form and cut-off, in that order. The rows
    fly on ``workers`` processes; ``progress`` is told of each row done.
    """
    pieces = [
        (airframe, FilterForm(form), cutoff, dict(law))
        for law in laws
        for form in forms
        for cutoff in cutoffs_hz
    ]
    return run(_filtering_row, pieces, workers, progress)


def _filtering_row(
    piece: tuple[Airframe, FilterForm, float | None, dict[str, object]],
    count: Callable[[int], None],
) -> FilteringRow:
    airframe, form, cutoff, law = piece
    pipe = PipelineConfig(form=form, cutoff_hz=cutoff)
    peaks = {}
    for kind in (ControllerKind.INDI, ControllerKind.ANDI):
        cfg = ControllerConfig(LawConfig(kind=kind, pipeline=pipe, **law), INNER_ONLY)  # type: ignore[arg-type]
        peaks[kind], _ = fly(airframe, cfg, UNIT_YAW_STEP)
    count(1)
    return FilteringRow(form.value, cutoff, peaks[ControllerKind.INDI], peaks[ControllerKind.ANDI])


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


SATURATION_LAWS = (ControllerKind.ANDI, ControllerKind.INDI, ControllerKind.LL_INDI)


def saturation_study(
    airframe: Airframe,
    sequence: Timeline | None = None,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> SaturationResult:
    """Fly the large yaw step with WLS allocation (a_z weighted above yaw), each law of
    :data:`SATURATION_LAWS` on one of ``workers`` processes; ``progress`` is told of
    each law done."""
    sequence = sequence or builtin_timeline("yaw-step-large")
    step = sequence.steps[0]
    axis = OUTPUTS.index(step.axis)
    sign = float(np.sign(step.amplitude))
    attainable = attainable_output(airframe, axis, sign)
    target = ATTAIN_FRACTION * min(abs(step.amplitude), abs(attainable))
    pieces = [(airframe, sequence, kind, target) for kind in SATURATION_LAWS]
    figures = dict(
        zip(SATURATION_LAWS, run(_saturation_flight, pieces, workers, progress), strict=True)
    )
    return SaturationResult(
        step.amplitude,
        attainable,
        max_az_error={k.value: f[0] for k, f in figures.items()},
        time_to_attain_s={k.value: f[1] for k, f in figures.items()},
        saturated_fraction={k.value: f[2] for k, f in figures.items()},
    )


def _saturation_flight(
    piece: tuple[Airframe, Timeline, ControllerKind, float], count: Callable[[int], None]
) -> tuple[float, float | None, float]:
    """One law of :func:`saturation_study`: its largest |a_z error|, its time to
    attain ``target`` (None: never), its share of ticks with a motor at a limit."""
    airframe, sequence, kind, target = piece
    step = sequence.steps[0]
    axis = OUTPUTS.index(step.axis)
    sign = float(np.sign(step.amplitude))
    trace = Trace()
    cfg = ControllerConfig(LawConfig(kind=kind, allocation=Allocation.WLS))
    fly(airframe, cfg, sequence, trace)
    t, y = trace.window("outputs", step.start_s, step.end_s)
    _, yd = trace.window("y_desired", step.start_s, step.end_s)
    _, cmd = trace.window("command", step.start_s, step.end_s)
    error = float(np.abs(y[:, 0, 0] - yd[:, 0, 0]).max())
    step_from_hover = y[:, 0, axis] - airframe.hover_outputs[axis]
    reached = np.nonzero(sign * step_from_hover >= target)[0]
    attained = float(t[reached[0]] - step.start_s) if len(reached) else None
    at_limit = (cmd <= airframe.u_min + 1e-6) | (cmd >= airframe.u_max - 1e-6)
    count(1)
    return error, attained, float(at_limit.any(axis=-1).mean())


@dataclass(frozen=True)
class MonteCarloRun:
    """A Monte Carlo run: its summary and the a_z traces for the envelope figure."""

    summary: MonteCarloSummary
    t_s: np.ndarray
    indi_az: np.ndarray
    andi_nominal_az: np.ndarray
    andi_az: np.ndarray  # (T, n)


MONTE_CARLO_BYTES_PER_REALISATION = 3_000
"""Memory a realisation of :func:`monte_carlo` keeps at most: its draws, its a_z over
the step (2 kB, written in place) and its step result; a batch's arrays are
:data:`MONTE_CARLO_LANES` realisations' at a time (measured: 2.0 kB each, peak
resident memory at 10,000 and 40,000 realisations on one worker)."""


MONTE_CARLO_LANES = 1000
"""Realisations flown as one batch at most. A tick's arrays of 1,000 vehicles stay in
the caches, and a worker's first batch faults in fewer fresh pages: 10,000
realisations on one worker took 1.43 s in one batch and 1.26 s in ten (measured before
the control tick ran in lanes; ``vsqp_link.bench.loop.montecarlo_workers`` times one
and several workers)."""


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
    workers: int = 1,
) -> MonteCarloRun:
    """Yaw step (Fig. 8): INDI, nominal ANDI, and ``n`` ANDI with perturbed inversions.

    The plant keeps the true parameters; each realisation's ANDI inverts perturbed ones
    (its actuator model and estimator keep the true ones, as in the paper). The
    realisations fly in batches of at most :data:`MONTE_CARLO_LANES`, shared equally
    among ``workers`` processes, through the same bridge, plant and law code as a
    single vehicle: a vehicle of a batch flies alone, so the figures do not depend on
    ``workers``. Each batch writes its a_z over the step into the run's array, shared
    with the workers. Perfect sensors, inner loop only, default pipeline.
    ``progress`` counts realisation-ticks: ``n`` times the step's ticks in all.
    """
    parsed = parse_parameters(airframe, parameters)
    factors = draw_factors(parsed, uncertainty, n, np.random.default_rng(seed))
    step = UNIT_YAW_STEP.steps[0]
    rows = int(step.duration_s * airframe.control_rate_hz) + 2  # the step's ticks, at most
    # the two nominal flights first: they are short, and the batches end together
    pieces: list[_MonteCarloPiece] = [
        (airframe, None, ControllerKind.INDI, range(0, 1)),
        (airframe, None, ControllerKind.ANDI, range(1, 2)),
    ]
    per_worker = -(-n // (MONTE_CARLO_LANES * workers))  # batches a worker flies
    pieces += [(airframe, parsed, factors[r], r) for r in split(n, per_worker * workers)]
    with Shared((rows, 2), workers) as laws, Shared((rows, n), workers) as realisations:
        flown = run(partial(_fly_monte_carlo_piece, laws, realisations), pieces, workers, progress)
        (indi_peak, t), (nominal_peak, _), *batches = flown
        if {len(ticks) for _, ticks in flown} != {len(t)}:
            raise RuntimeError("monte_carlo: the flights' windows differ in their ticks")
        nominal_az, batch_az = laws.result()[: len(t)], realisations.result()[: len(t)]
    batch_peaks = np.concatenate([peaks for peaks, _ in batches])
    summary = summarize(
        parameters, uncertainty, seed, float(indi_peak[0]), float(nominal_peak[0]), batch_peaks
    )
    return MonteCarloRun(summary, t, nominal_az[:, 0], nominal_az[:, 1], batch_az)


_MonteCarloPiece = tuple[
    Airframe, "list[tuple[str, np.ndarray]] | None", "np.ndarray | ControllerKind", range
]


def _fly_monte_carlo_piece(
    laws: Shared, realisations: Shared, piece: _MonteCarloPiece, count: Callable[[int], None]
) -> tuple[np.ndarray, np.ndarray]:
    """One piece of :func:`monte_carlo`: the batch of realisations of the rows of
    multipliers given, or one nominal law (``(airframe, None, kind, column)``). Its
    a_z over the step, less its value at the step's start, goes into its columns of
    ``realisations`` (a nominal law's into ``laws``); it returns its step's signed a_z
    peaks and the step's times from its start."""
    airframe, parsed, what, columns = piece
    step = UNIT_YAW_STEP.steps[0]
    if isinstance(what, ControllerKind):
        law, batch, out = LawConfig(kind=what), 1, laws.array
    else:
        assert parsed is not None
        # as in the paper, the perturbed values enter ANDI's inversion only
        believed = beliefs(airframe, parsed, what)
        law = LawConfig(
            kind=ControllerKind.ANDI,
            inversion_eps_u=believed.eps_u,
            inversion_F_u=believed.F_u,
            inversion_F_udot=believed.F_udot,
        )
        batch, out = len(what), realisations.array
    window = OutputWindow(
        out, slice(columns.start, columns.stop), OUTPUTS.index("a_z"), step.start_s, step.end_s
    )
    bridge = Bridge(airframe, sinks=[window], batch=batch)
    fc = LoopbackFlightController(airframe, {law.kind: ControllerConfig(law, INNER_ONLY)})
    outcome = bridge.fly(
        fc,
        law.kind,
        UNIT_YAW_STEP,
        progress=None if batch == 1 else (lambda k: count(k * batch)),
    )
    t = window.t_s
    az = out[: len(t), window.columns]
    az -= az[0].copy()
    peaks = np.array([s.peak_az for s in outcome.steps])
    return peaks, t - t[0]
