"""Step responses over repetitions, processed as in the paper's flight tests (section 8).

Each repetition is a window of the ground-truth outputs around one step, aligned on the
step's start marker. Signals are taken as deviations from their raw value at the step
start, post-filtered with a second-order Butterworth (40 rad/s by default) applied
forward and backward (``scipy.signal.filtfilt``, zero phase), and averaged per time
step with one standard deviation.

Figures on the stepped axis: rise time to ``1 - 1/e`` of the commanded amplitude (per
repetition, then mean and std), and of the mean response, overshoot beyond the amplitude
(fraction of it) and settling time into a band of 5 % of the amplitude around it. On
every other axis: the signed peak deviation, per repetition (mean and std), and of the
mean response. Signals a sensor measured (a flight controller's log) are noisy: their
baseline is the mean of the samples before the step, and the peak of the mean response
is the figure to read (the noise's own peaks are in every single repetition's). Where
the repetitions carry their count of ticks with an actuator command at a limit, the
share of such ticks over all of them. And the repetitions that started before the
vehicle settled (``steps.is_unsettled``: the stepped axis over the last
``SETTLE_AVERAGE_S`` before the step, off its hover value by more than a quarter of
the amplitude and more than its own scatter there allows).

A peak of a_z is held against INDI's on the same step only where INDI's is above the
resolution of a peak of a_z (:func:`az_peak_resolution`): below it, INDI's figure may be
the rounding alone, and a ratio to it (1346 for a law's 3e-3 against 2e-6) says nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from vsqp_link._imports import imported
from vsqp_link.airframe import HOVER_OUTPUTS, OUTPUTS
from vsqp_link.analysis.steps import (
    RISE_FRACTION,
    SETTLE_AVERAGE_S,
    STEPPED_AXES,
    STEPPED_HOVER,
    StepResult,
    is_unsettled,
)
from vsqp_link.control.laws import ControllerKind
from vsqp_link.errors import ConfigError
from vsqp_link.serialize import fields_json

__all__ = [
    "NO_RATIO_AZ_STEP",
    "NO_RATIO_NO_INDI",
    "NO_RATIO_UNRESOLVED",
    "RATE_PER_CUTOFF",
    "Comparison",
    "StepAccumulator",
    "compare_steps",
    "Repetition",
    "StepStatistics",
    "StepSummary",
    "az_peak_resolution",
    "explain_peak_az_ratios",
    "group_steps",
    "indi_peaks",
    "peak_az_ratio_reasons",
    "peak_az_ratios",
    "unresolved_note",
    "step_statistics",
    "summarize_steps",
]

SETTLING_BAND = 0.05
RATE_PER_CUTOFF = 2.5
"""A log is fine enough for step figures at a post-filter cut-off ``w`` [rad/s] when
it is sampled at ``RATE_PER_CUTOFF * w`` Hz or faster: then a component at the
cut-off moves by at most ``w T / 2 = 0.2`` rad between samples, and a peak read from
the samples is off by at most ``1 - cos(0.2)``, 2 % (100 Hz for the default 40 rad/s)."""

NO_RATIO_UNRESOLVED = "INDI's peak a_z is within the resolution"
"""Why a step has no ratio to INDI: INDI's peak a_z is not above
:func:`az_peak_resolution` (``n/a`` in the tables)."""
NO_RATIO_AZ_STEP = "a step of a_z: its peak is the step itself"
NO_RATIO_NO_INDI = "INDI flew no such step"


def az_peak_resolution(peak: float = 0.0) -> float:
    """The resolution of a peak ``peak`` of a_z [m/s^2]: what rounding alone can make of
    one.

    a_z is float32 where it is kept and where the law is given it: the tick's
    ``truth.specific_force_m_s2`` keeps float32 as it is (docs/logs.md, "What a tick
    keeps": no coarser rounding), and the law is sent its accelerometer as float32
    (``HIL_SENSOR``, rounded by the wire in a loopback run too). Near hover a value
    ``|a_z| ~ g`` is one of float32's steps ``e = spacing(float32(g + |peak|))`` apart,
    2^-20 (9.5e-7) m/s^2 from 8 to 16. Each value a figure is made of is thus rounded by
    up to ``e / 2`` in the log, and held by the law to within the ``e / 2`` its
    measurement is rounded by: ``e``; a peak is the difference of two such values (the
    one at the step start and the one of largest deviation), so it is known to ``2 e``
    (1.9e-6 m/s^2 near g). The loop's own figures are of the truth in float64, but
    of the same loop: the law's rounding is in them, and they are what the log holds.

    Parameters
    ----------
    peak : float
        The peak of a_z [m/s^2], of either sign; by default 0: a small peak, at
        ``|a_z| = g``.
    """
    return 2.0 * float(np.spacing(np.float32(abs(HOVER_OUTPUTS[0]) + abs(peak))))


def _resolved(reference: float) -> bool:
    return abs(reference) > az_peak_resolution(reference)


_STATISTICS_JSON = (
    "controller",
    "sequence",
    "axis",
    "amplitude",
    "repetitions",
    "rise_time_s",
    "rise_time_std_s",
    "overshoot",
    "settling_time_s",
    "peak_az_mean",
    "peak_az_std",
    "peak_az_ratio_to_indi",
    "at_limit_fraction",
    "unsettled_repetitions",
    "start_offset_max",
    "peak_mean",
    "peak_std",
    "peak_of_mean",
    "peak_az_ratio_reason",
    "reference_peak_az",
    "peak_az_resolution",
)
"""The keys of :meth:`StepStatistics.as_json` (``logs analyze --json``), in order."""


@dataclass(frozen=True)
class Repetition:
    """One step of one run: times from the step start [s] and the signals of
    :data:`~vsqp_link.analysis.steps.STEPPED_AXES` (T, 7): the outputs, then the body
    rates (T, 4: the outputs only, in a log that steps no rate).

    Attributes
    ----------
    controller : str
        The name of the law flown.
    sequence : str
        The name of the sequence flown.
    axis : str
        The stepped axis, one of :data:`~vsqp_link.analysis.steps.STEPPED_AXES`.
    amplitude : float
        The commanded step (SI unit of the axis).
    duration_s : float
        The step's duration, from its ``step_start`` marker to its ``step_end`` [s].
    t_s : numpy.ndarray
        The samples' times from the step start [s], shape (T,): negative before it.
    outputs : numpy.ndarray
        The signals at ``t_s``, shape (T, 7) or (T, 4) (above).
    ticks : int or None
        Control ticks of the step, where the log says (its ``step_end`` marker).
    ticks_at_limit : int or None
        Of these, the ticks with an actuator command at a limit.
    measured : bool
        The signals are a sensor's (a flight controller's log), not the truth: noisy, so
        their baseline is the mean of the samples before the step, not the one at it.
    """

    controller: str
    sequence: str
    axis: str
    amplitude: float
    duration_s: float
    t_s: np.ndarray
    outputs: np.ndarray
    ticks: int | None = None
    ticks_at_limit: int | None = None
    measured: bool = False


@dataclass(frozen=True)
class StepStatistics:
    """Statistics of the repetitions of one step of one controller.

    Attributes
    ----------
    controller : str
        The name of the law flown.
    sequence : str
        The name of the sequence flown.
    axis : str
        The stepped axis, one of :data:`~vsqp_link.analysis.steps.STEPPED_AXES`.
    amplitude : float
        The commanded step (SI unit of the axis).
    repetitions : int
        Repetitions of the step.
    t_s : numpy.ndarray
        Times from the step start [s], shape (T,): the first repetition's, to the
        shortest's length.
    mean : numpy.ndarray
        The repetitions' deviations from the step start, filtered, averaged per time
        step: the signals of :class:`Repetition`, shape (T, 7) or (T, 4).
    std : numpy.ndarray
        Their standard deviation per time step, shape of :attr:`mean`; NaN with one
        repetition (no spread to estimate).
    rise_time_s : float or None
        Mean over the repetitions that reached the rise target [s] (None: none did).
    rise_time_std_s : float or None
        Their standard deviation [s] (None from fewer than two).
    overshoot : float or None
        How far the mean response on the stepped axis went beyond the amplitude, as a
        fraction of it; 0 where it did not.
    settling_time_s : float or None
        Time from the step start after which the mean response on the stepped axis stays
        within 5 % of the amplitude around it until the step's end [s]; None where it is
        outside that band at the end.
    peak_mean : dict[str, float]
        By output (``OUTPUTS``), the mean over the repetitions of the signed peak
        deviation during the step (SI unit of the output).
    peak_std : dict[str, float or None]
        Their standard deviation; None with one repetition.
    peak_of_mean : dict[str, float]
        The signed peak of the mean response (:attr:`mean`) on each output: where the
        signals are a sensor's, the peaks of single repetitions hold the noise's own
        peaks, the mean's are ``sqrt(repetitions)`` times smaller.
    peak_az_ratio_to_indi : float or None
        ``|peak a_z|`` (:attr:`peak_az_mean`) over INDI's on the same step (this log's,
        or another's); None where there is no ratio (:attr:`peak_az_ratio_reason`).
    at_limit_fraction : float or None
        Share of the repetitions' ticks with an actuator command at a limit; None when
        some repetition does not say (a log written before the count was recorded).
    unsettled_repetitions : int
        Repetitions that started before the vehicle settled from what came before
        (``steps.is_unsettled``).
    start_offset_max : float
        Of those, the start offset (mean of the axis before the step, minus its hover
        value) of largest magnitude, signed, SI unit of the axis; 0 when none.
    peak_az_ratio_reason : str or None
        Why :attr:`peak_az_ratio_to_indi` is None (``NO_RATIO_*``), once
        :func:`explain_peak_az_ratios` has said; None where there is a ratio.
    reference_peak_az : float or None
        INDI's mean peak a_z the ratio is held against (this log's, or another's), once
        :func:`explain_peak_az_ratios` has said; None where INDI flew no such step.
    """

    controller: str
    sequence: str
    axis: str
    amplitude: float
    repetitions: int
    t_s: np.ndarray  # (T,)
    mean: np.ndarray  # (T, 7), deviations from the step start, filtered (STEPPED_AXES)
    std: np.ndarray  # (T, 7); NaN with one repetition (no spread to estimate)
    rise_time_s: float | None
    rise_time_std_s: float | None
    overshoot: float | None
    settling_time_s: float | None
    peak_mean: dict[str, float]
    peak_std: dict[str, float | None]
    peak_of_mean: dict[str, float]
    peak_az_ratio_to_indi: float | None = None
    at_limit_fraction: float | None = None
    unsettled_repetitions: int = 0
    start_offset_max: float = 0.0
    peak_az_ratio_reason: str | None = None
    reference_peak_az: float | None = None

    @property
    def peak_az_resolution(self) -> float:
        """The resolution of :attr:`peak_az_mean` (:func:`az_peak_resolution`)."""
        return az_peak_resolution(self.peak_az_mean)

    @property
    def peak_az_mean(self) -> float:
        return self.peak_mean["a_z"]

    @property
    def peak_az_std(self) -> float | None:
        return self.peak_std["a_z"]

    def as_json(self) -> dict[str, object]:
        return fields_json(self, _STATISTICS_JSON)


def _rise_time(t: np.ndarray, y: np.ndarray, amplitude: float) -> float | None:
    target = RISE_FRACTION * amplitude
    sign = math.copysign(1.0, amplitude)
    after = np.nonzero(sign * (y - target) >= 0)[0]
    if len(after) == 0:
        return None
    i = int(after[0])
    if i == 0:
        return float(t[0])
    frac = (target - y[i - 1]) / (y[i] - y[i - 1])
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def _settling_time(t: np.ndarray, y: np.ndarray, amplitude: float) -> float | None:
    outside = np.nonzero(np.abs(y - amplitude) > SETTLING_BAND * abs(amplitude))[0]
    if len(outside) == 0:
        return float(t[0])
    if outside[-1] == len(y) - 1:
        return None
    return float(t[outside[-1] + 1])


def _signed_peak(dev: np.ndarray) -> np.ndarray:
    """Per column, the deviation of largest magnitude, with its sign."""
    idx = np.argmax(np.abs(dev), axis=0)
    out: np.ndarray = dev[idx, np.arange(dev.shape[1])]
    return out


def step_statistics(
    reps: list[Repetition],
    rate_hz: float,
    cutoff_rad_s: float | None = 40.0,
) -> StepStatistics:
    """Align, filter and average the repetitions of one step.

    Parameters
    ----------
    reps : list of Repetition
        Same controller, sequence, axis and amplitude.
    rate_hz : float
        Sample rate of the outputs [Hz].
    cutoff_rad_s : float or None
        Post-filter cut-off [rad/s]; ``None``: no post-filter.
    """
    if not reps:
        raise ConfigError("no repetitions to analyse")
    acc = StepAccumulator(min(len(r.t_s) for r in reps), rate_hz, cutoff_rad_s)
    for r in reps:
        acc.add(r)
    return acc.result()


class StepAccumulator:
    """:func:`step_statistics` one repetition at a time, in memory of one: each is
    filtered and its figures taken as it is added, the mean and spread per time step
    kept as running sums (Welford's), so a group of any size costs its length.

    Parameters
    ----------
    n : int
        The samples every repetition is taken to (the shortest's: the caller knows it,
        from a first read of the windows' lengths).
    rate_hz : float
        Sample rate of the repetitions' signals [Hz].
    cutoff_rad_s : float or None
        Post-filter cut-off [rad/s], below the Nyquist frequency ``pi rate_hz`` (a
        ``ConfigError`` else); ``None``: no post-filter.
    """

    def __init__(self, n: int, rate_hz: float, cutoff_rad_s: float | None = 40.0) -> None:
        if cutoff_rad_s is not None and not 0 < cutoff_rad_s < np.pi * rate_hz:
            raise ConfigError(
                f"--cutoff {cutoff_rad_s:g} rad/s is not below the Nyquist frequency "
                f"{np.pi * rate_hz:.0f} rad/s of the log's {rate_hz:.0f} Hz"
            )
        self.n, self.rate_hz, self.cutoff_rad_s = n, rate_hz, cutoff_rad_s
        self.first: Repetition | None = None
        self.count = 0
        self._mean: np.ndarray | None = None
        self._m2: np.ndarray | None = None
        self._rises: list[float | None] = []
        self._peaks: list[np.ndarray] = []
        self._offsets: list[tuple[float, float]] = []
        self._ticks: list[tuple[int | None, int | None]] = []
        self._filter: tuple[np.ndarray, np.ndarray] | None = None
        if cutoff_rad_s is not None:
            # imported here, once: scipy.signal takes a second to import
            signal = imported("scipy.signal")
            self._filter = signal.butter(2, cutoff_rad_s / (2 * np.pi), fs=rate_hz)

    def add(self, r: Repetition) -> None:
        n = self.n
        if self.first is None:
            self.first = r
        first = self.first
        j = STEPPED_AXES.index(first.axis)
        # deviation from the raw value at the step start (the last sample before the step
        # acts), then the zero-phase filter: a filtered baseline would already hold part
        # of the step, smeared backwards
        at_start = int(np.argmin(np.abs(r.t_s[:n])))
        if r.measured:  # a noisy sensor: the mean before the step (none of it acts yet)
            base = r.outputs[:n][r.t_s[:n] <= r.t_s[at_start]].mean(axis=0)
        else:
            base = r.outputs[at_start]
        dev = r.outputs[:n] - base
        # the axis before the step, as the loop's observer takes it: mean and scatter
        before = (r.t_s[:n] > -SETTLE_AVERAGE_S) & (r.t_s[:n] <= r.t_s[at_start])
        y0 = r.outputs[:n][before, j] if before.any() else r.outputs[at_start : at_start + 1, j]
        self._offsets.append((float(y0.mean()) - STEPPED_HOVER[j], float(y0.std())))
        if self._filter is not None:
            b, a = self._filter
            dev = imported("scipy.signal").filtfilt(b, a, dev, axis=0)
        t = first.t_s[:n]
        during = (t >= 0) & (t <= first.duration_s + 1e-9)
        self._rises.append(_rise_time(t[during], dev[during, j], first.amplitude))
        self._peaks.append(_signed_peak(dev[during, : len(OUTPUTS)]))
        self._ticks.append((r.ticks, r.ticks_at_limit))
        # Welford: the running mean and sum of squared deviations per time step
        self.count += 1
        if self._mean is None:
            self._mean, self._m2 = dev.copy(), np.zeros_like(dev)
        else:
            assert self._m2 is not None
            delta = dev - self._mean
            self._mean += delta / self.count
            self._m2 += delta * (dev - self._mean)

    def result(self) -> StepStatistics:
        if self.first is None or self._mean is None or self._m2 is None:
            raise ConfigError("no repetitions to analyse")
        first, n = self.first, self.n
        j = STEPPED_AXES.index(first.axis)
        t = first.t_s[:n]
        during = (t >= 0) & (t <= first.duration_s + 1e-9)
        mean = self._mean
        # one repetition has no spread to estimate: NaN and None, never a reassuring 0
        std = np.sqrt(self._m2 / (self.count - 1)) if self.count > 1 else np.full_like(mean, np.nan)
        ok = [r for r in self._rises if r is not None]
        y_mean = mean[during, j]
        sign = math.copysign(1.0, first.amplitude)
        peak_stepped = float(np.max(sign * y_mean))
        overshoot = max(0.0, (peak_stepped - abs(first.amplitude)) / abs(first.amplitude))
        peaks_arr = np.array(self._peaks)
        unsettled = [o for o, sd in self._offsets if is_unsettled(o, sd, first.amplitude)]
        counted = [(k, lim) for k, lim in self._ticks if k is not None and lim is not None]
        ticks = sum(k or 0 for k, _ in counted)
        at_limit = (
            sum(lim or 0 for _, lim in counted) / ticks
            if len(counted) == self.count and ticks
            else None
        )
        return StepStatistics(
            controller=first.controller,
            sequence=first.sequence,
            axis=first.axis,
            amplitude=first.amplitude,
            repetitions=self.count,
            t_s=t,
            mean=mean,
            std=std,
            rise_time_s=float(np.mean(ok)) if ok else None,
            rise_time_std_s=float(np.std(ok, ddof=1)) if len(ok) > 1 else None,
            overshoot=overshoot,
            settling_time_s=_settling_time(t[during], y_mean, first.amplitude),
            peak_mean={name: float(peaks_arr[:, i].mean()) for i, name in enumerate(OUTPUTS)},
            peak_std={
                name: float(peaks_arr[:, i].std(ddof=1)) if self.count > 1 else None
                for i, name in enumerate(OUTPUTS)
            },
            peak_of_mean=dict(
                zip(OUTPUTS, _signed_peak(mean[during, : len(OUTPUTS)]).tolist(), strict=True)
            ),
            at_limit_fraction=at_limit,
            unsettled_repetitions=len(unsettled),
            start_offset_max=max(unsettled, key=abs, default=0.0),
        )


@dataclass(frozen=True)
class StepSummary:
    """The repetitions of one step of one controller as the loop's observer measured
    them (``analysis.steps.StepResult``): what ``vsqp-link hil`` prints a row of.

    Attributes
    ----------
    controller : str
        The name of the law flown.
    axis : str
        The stepped axis, one of :data:`~vsqp_link.analysis.steps.STEPPED_AXES`.
    amplitude : float
        The commanded step (SI unit of the axis).
    results : tuple of StepResult
        The repetitions' figures, in the order they flew.
    rise_time_s : float or None
        Mean over the repetitions that reached the rise target (None: none did).
    rise_time_std_s : float or None
        Their standard deviation (None from fewer than two).
    rises : int
        Repetitions that reached the rise target.
    peak_az : float
        Mean of the repetitions' signed peak a_z (``StepResult.peak_az``) [m/s^2].
    peak_az_std : float or None
        The standard deviation of the repetitions' peak a_z [m/s^2] (None from fewer
        than two).
    peak_az_ratio_to_indi : float or None
        ``|peak_az|`` over INDI's on the same step (this run's or another log's); None
        where there is no ratio (:attr:`peak_az_ratio_reason`).
    peak_az_ratio_reason : str or None
        Why there is no ratio (``NO_RATIO_*``); None where there is one.
    reference_peak_az : float or None
        INDI's peak a_z the ratio is held against (this run's or another log's); None
        where INDI flew no such step.
    """

    controller: str
    axis: str
    amplitude: float
    results: tuple[StepResult, ...]
    rise_time_s: float | None
    rise_time_std_s: float | None
    rises: int
    peak_az: float
    peak_az_std: float | None
    peak_az_ratio_to_indi: float | None
    peak_az_ratio_reason: str | None = None
    reference_peak_az: float | None = None

    @property
    def repetitions(self) -> int:
        return len(self.results)

    @property
    def at_limit_fraction(self) -> float:
        """Share of the repetitions' ticks with an actuator command at a limit."""
        ticks = sum(r.ticks for r in self.results)
        return sum(r.ticks_at_limit for r in self.results) / ticks if ticks else 0.0

    def as_json(self) -> dict[str, object]:
        """The row of ``vsqp-link hil``'s table (``--json``'s ``steps``)."""
        return {
            "controller": self.controller,
            "sequence": self.results[0].sequence,
            "axis": self.axis,
            "amplitude": self.amplitude,
            "repetitions": self.repetitions,
            "rise_time_s": self.rise_time_s,
            "rise_time_std_s": self.rise_time_std_s,
            "rises": self.rises,
            "peak_az": self.peak_az,
            "peak_az_std": self.peak_az_std,
            "peak_az_ratio_to_indi": self.peak_az_ratio_to_indi,
            "peak_az_ratio_reason": self.peak_az_ratio_reason,
            "reference_peak_az": self.reference_peak_az,
            "peak_az_resolution": az_peak_resolution(self.peak_az),
            "at_limit_fraction": self.at_limit_fraction,
            "unsettled_repetitions": sum(r.unsettled for r in self.results),
        }


def group_steps(steps: list[StepResult]) -> dict[tuple[str, str, float], list[StepResult]]:
    """The steps by controller, axis and amplitude (the repetitions of one step), in the
    order they first flew.

    Parameters
    ----------
    steps : list of StepResult
        The steps' figures, as the loop's observer measured them.
    """
    groups: dict[tuple[str, str, float], list[StepResult]] = {}
    for s in steps:
        groups.setdefault((s.controller, s.axis, s.amplitude), []).append(s)
    return groups


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    return float(np.mean(values)), float(np.std(values, ddof=1)) if len(values) > 1 else None


def peak_az_ratio_reasons(
    peaks: dict[tuple[str, str, Any], float],
) -> dict[tuple[str, str, Any], tuple[float | None, str | None, float | None]]:
    """Each step's peak a_z against INDI's on the same step: keys ``(controller, axis,
    step)``, ``step`` telling the step apart beyond its axis (its amplitude, and the
    sequence where a log holds several); values ``(ratio, reason, reference)``. No ratio
    (None, and the reason why, ``NO_RATIO_*``) on an a_z step (the peak is the step
    itself), where INDI did not fly the step, nor where INDI's peak is within
    :func:`az_peak_resolution`. ``reference``: INDI's peak, where it flew the step.

    Parameters
    ----------
    peaks : dict[tuple[str, str, Any], float]
        Each step's peak a_z [m/s^2], keyed as above.
    """
    indi = {
        (axis, step): p
        for (c, axis, step), p in peaks.items()
        if c == ControllerKind.INDI and axis != "a_z"
    }
    out: dict[tuple[str, str, Any], tuple[float | None, str | None, float | None]] = {}
    for (c, axis, step), p in peaks.items():
        ref = indi.get((axis, step))
        out[c, axis, step] = _ratio(p, ref, axis)
    return out


def _ratio(
    peak: float, ref: float | None, axis: str
) -> tuple[float | None, str | None, float | None]:
    if axis == "a_z":
        return None, NO_RATIO_AZ_STEP, None
    if ref is None:
        return None, NO_RATIO_NO_INDI, None
    if not _resolved(ref):
        return None, NO_RATIO_UNRESOLVED, ref
    return abs(peak) / abs(ref), None, ref


def peak_az_ratios(
    peaks: dict[tuple[str, str, Any], float],
) -> dict[tuple[str, str, Any], float | None]:
    """The ratios of :func:`peak_az_ratio_reasons` (None where there is none).

    Parameters
    ----------
    peaks : dict[tuple[str, str, Any], float]
        Each step's peak a_z [m/s^2], keyed ``(controller, axis, step)`` as
        :func:`peak_az_ratio_reasons` takes them.
    """
    return {key: ratio for key, (ratio, _, _) in peak_az_ratio_reasons(peaks).items()}


def unresolved_note(references: list[tuple[str, float, float]], whose: str = "INDI's") -> str:
    """The one line under a table with ``n/a`` ratios: the steps ``(axis, amplitude,
    reference peak a_z)`` whose reference (``whose`` peak: INDI's) is within the
    resolution, and why that leaves no ratio.

    Parameters
    ----------
    references : list of tuple[str, float, float]
        The steps, each ``(axis, amplitude, reference peak a_z [m/s^2])``; not empty.
    whose : str
        Whose peaks the references are, as the line names them (``logs analyze
        --compare``: ``the compared log's mean``).
    """
    steps = ", ".join(
        f"{axis} {amplitude:+g} ({ref:+.1e} m/s^2)" for axis, amplitude, ref in references
    )
    resolution = max(az_peak_resolution(ref) for _, _, ref in references)
    return (
        f"n/a: {whose} peak a_z on {steps} is within the resolution of a peak of a_z, "
        f"{resolution:.1e} m/s^2 (two of float32's steps near g: the log's rounding and "
        "the law's): a ratio to it would be a ratio to rounding"
    )


def _step_key(axis: str, amplitude: float) -> tuple[str, float]:
    """A step told apart by its axis and amplitude, to 6 digits: what float32 keeps of
    it (a flight controller's log holds its setpoints so)."""
    return axis, float(f"{amplitude:.6g}")


@dataclass(frozen=True)
class Comparison:
    """One step of one log beside the same step (axis and amplitude) of another: a
    flight against its simulation, the paper's real-against-simulated table.

    Attributes
    ----------
    axis : str
        The stepped axis, one of :data:`~vsqp_link.analysis.steps.STEPPED_AXES`.
    amplitude : float
        The commanded step (SI unit of the axis), as this log's step has it.
    controller, other_controller : str
        The name of the law that flew it, in this log and in the other.
    repetitions, other_repetitions : int
        Its repetitions in each.
    rise_time_s, other_rise_time_s : float or None
        Its mean rise time in each (:attr:`StepStatistics.rise_time_s`) [s]; None where
        no repetition reached the rise target.
    peak_of_mean_az, other_peak_of_mean_az : float
        The signed peak a_z of its mean response in each
        (:attr:`StepStatistics.peak_of_mean`) [m/s^2].
    """

    axis: str
    amplitude: float
    controller: str
    other_controller: str
    repetitions: int
    other_repetitions: int
    rise_time_s: float | None
    other_rise_time_s: float | None
    peak_of_mean_az: float
    other_peak_of_mean_az: float

    @property
    def rise_time_difference_s(self) -> float | None:
        if self.rise_time_s is None or self.other_rise_time_s is None:
            return None
        return self.rise_time_s - self.other_rise_time_s

    @property
    def peak_az_ratio(self) -> float | None:
        """This log's peak of the mean a_z over the other's (None where that is within
        :func:`az_peak_resolution`: :attr:`peak_az_ratio_reason`)."""
        if self.peak_az_ratio_reason is not None:
            return None
        return self.peak_of_mean_az / self.other_peak_of_mean_az

    @property
    def peak_az_ratio_reason(self) -> str | None:
        """Why there is no :attr:`peak_az_ratio`; None where there is one."""
        if self.axis == "a_z":
            return NO_RATIO_AZ_STEP
        if not _resolved(self.other_peak_of_mean_az):
            return "the compared peak a_z is within the resolution"
        return None

    def as_json(self) -> dict[str, object]:
        return {
            **self.__dict__,
            "rise_time_difference_s": self.rise_time_difference_s,
            "peak_az_ratio": self.peak_az_ratio,
            "peak_az_ratio_reason": self.peak_az_ratio_reason,
        }


def compare_steps(stats: list[StepStatistics], other: list[StepStatistics]) -> list[Comparison]:
    """Each step of ``stats`` beside every step of ``other`` on the same axis and
    amplitude (each controller of ``other``: INDI and ANDI in a loopback log, PX4's in a
    bridge log of a PX4 flight).

    Parameters
    ----------
    stats : list of StepStatistics
        This log's steps.
    other : list of StepStatistics
        The other log's steps.
    """
    rows = []
    for s in stats:
        for o in other:
            if _step_key(o.axis, o.amplitude) != _step_key(s.axis, s.amplitude):
                continue
            rows.append(
                Comparison(
                    s.axis,
                    s.amplitude,
                    s.controller,
                    o.controller,
                    s.repetitions,
                    o.repetitions,
                    s.rise_time_s,
                    o.rise_time_s,
                    s.peak_of_mean["a_z"],
                    o.peak_of_mean["a_z"],
                )
            )
    return rows


def indi_peaks(stats: list[StepStatistics]) -> dict[tuple[str, float], float]:
    """INDI's mean peak a_z by step (axis, amplitude): what another run's coupling is
    held against when its own log has no INDI (``--compare LOG``).

    Parameters
    ----------
    stats : list of StepStatistics
        A log's steps, of every controller: INDI's on an axis other than a_z are taken.
    """
    return {
        _step_key(s.axis, s.amplitude): s.peak_az_mean
        for s in stats
        if s.controller == ControllerKind.INDI and s.axis != "a_z"
    }


def against_indi(
    ratio: float | None,
    controller: str,
    axis: str,
    amplitude: float,
    peak: float,
    indi: dict[tuple[str, float], float] | None,
) -> float | None:
    """``ratio``, or where it is None, ``peak`` against INDI's on the same step in
    ``indi`` (:func:`indi_peaks` of another log), where that is above the resolution."""
    return _against_indi((ratio, None, None), controller, axis, amplitude, peak, indi)[0]


def _against_indi(
    explained: tuple[float | None, str | None, float | None],
    controller: str,
    axis: str,
    amplitude: float,
    peak: float,
    indi: dict[tuple[str, float], float] | None,
) -> tuple[float | None, str | None, float | None]:
    """:func:`against_indi` with the reason and the reference (``(ratio, reason,
    reference)`` of :func:`peak_az_ratio_reasons`)."""
    if (
        explained[0] is not None
        or indi is None
        or controller == ControllerKind.INDI
        or axis == "a_z"
    ):
        return explained
    ref = indi.get(_step_key(axis, amplitude))
    if ref is None:
        return explained
    return _ratio(peak, ref, axis)


def explain_peak_az_ratios(
    stats: list[StepStatistics], other: list[StepStatistics] | None = None
) -> list[StepStatistics]:
    """``stats`` with the reason of each missing ``peak_az_ratio_to_indi``
    (``peak_az_ratio_reason``), as :func:`peak_az_ratio_reasons` and
    :func:`against_indi` (INDI's steps in ``other``, another log's) made them.

    Parameters
    ----------
    stats : list of StepStatistics
        A log's steps, with their ratios to INDI (``peak_az_ratio_to_indi``) as found:
        one with a ratio is given no reason.
    other : list of StepStatistics or None
        Another log's steps (``--compare LOG``); ``None``: no other log.
    """
    peaks = {(s.controller, s.axis, (s.sequence, s.amplitude)): s.peak_az_mean for s in stats}
    explained = peak_az_ratio_reasons(peaks)
    indi = None if other is None else indi_peaks(other)
    out = []
    for s in stats:
        key = (s.controller, s.axis, (s.sequence, s.amplitude))
        _, reason, reference = _against_indi(
            explained[key], s.controller, s.axis, s.amplitude, s.peak_az_mean, indi
        )
        if s.peak_az_ratio_to_indi is not None:
            reason = None
        out.append(replace(s, peak_az_ratio_reason=reason, reference_peak_az=reference))
    return out


def summarize_steps(
    steps: list[StepResult], indi: dict[tuple[str, float], float] | None = None
) -> list[StepSummary]:
    """The repetitions of each step (controller, axis, amplitude): mean and spread of the
    rise time and of the peak a_z, and the peak against INDI's on the same step (in
    ``steps``, or else in ``indi``, :func:`indi_peaks` of another log), where INDI's is
    above the resolution (:func:`az_peak_resolution`).

    Parameters
    ----------
    steps : list of StepResult
        The steps' figures, as the loop's observer measured them (every controller's).
    indi : dict[tuple[str, float], float] or None
        INDI's mean peak a_z [m/s^2] by step ``(axis, amplitude)`` in another log
        (:func:`indi_peaks`); ``None``: no other log.
    """
    groups = group_steps(steps)
    peaks = {
        (c, axis, amp): float(np.mean([s.peak_az for s in g]))
        for (c, axis, amp), g in groups.items()
    }
    ratios = {
        key: _against_indi(r, *key, peaks[key], indi)
        for key, r in peak_az_ratio_reasons(peaks).items()
    }
    out = []
    for key, group in groups.items():
        rises = [s.rise_time_s for s in group if s.rise_time_s is not None]
        rise, rise_std = _mean_std(rises)
        _, peak_std = _mean_std([s.peak_az for s in group])
        ratio, reason, reference = ratios[key]
        out.append(
            StepSummary(
                *key,
                results=tuple(group),
                rise_time_s=rise,
                rise_time_std_s=rise_std,
                rises=len(rises),
                peak_az=peaks[key],
                peak_az_std=peak_std,
                peak_az_ratio_to_indi=ratio,
                peak_az_ratio_reason=reason,
                reference_peak_az=reference,
            )
        )
    return out
