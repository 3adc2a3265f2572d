"""Step-response figures computed while a run goes, in constant memory.

For each step: the rise time on the stepped axis (time to ``1 - 1/e``, about 63 %, of
the commanded amplitude, interpolated between samples) and the largest deviation of
``a_z`` from its value at the step start (signed, m/s^2, positive down in FRD), both
from the ground truth. The stepped axis is a controlled output or a body rate
(:data:`STEPPED_AXES`): a rate step is how a controller that is given no acceleration
reference (PX4's) is stepped. Also the fraction of the step's ticks in which some
actuator command sat at a limit: figures of a step whose allocation was clipped
compare laws less than they seem to. And how far from hover the stepped axis was at the
step start (``start_offset``): a step that starts while the vehicle has not settled
measures its figures from a moving start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import repeat
from typing import TYPE_CHECKING

import numpy as np

from vsqp_link.airframe import HOVER_OUTPUTS, OUTPUT_UNITS, OUTPUTS
from vsqp_link.kernels import compiled
from vsqp_link.serialize import fields_json, jsonable

if TYPE_CHECKING:
    from vsqp_link.analysis import _kernel as _compiled
else:
    _compiled = compiled("vsqp_link.analysis._kernel")

__all__ = [
    "RISE_FRACTION",
    "STEPPED_AXES",
    "STEPPED_HOVER",
    "STEPPED_UNITS",
    "SETTLE_AVERAGE_S",
    "UNSETTLED_FRACTION",
    "UNSETTLED_SPREADS",
    "HoldObserver",
    "HoldResult",
    "HoverObserver",
    "HoverResult",
    "StepObserver",
    "StepResult",
    "is_unsettled",
    "setpoint_steps",
]

STEPPED_AXES: tuple[str, ...] = (*OUTPUTS, "p", "q", "r")
"""What a step's figures are measured on: the outputs, then the body rates [rad/s]."""
STEPPED_HOVER: tuple[float, ...] = (*HOVER_OUTPUTS, 0.0, 0.0, 0.0)
STEPPED_UNITS: tuple[str, ...] = (*OUTPUT_UNITS, "rad/s", "rad/s", "rad/s")

RISE_FRACTION = 1.0 - math.exp(-1.0)
"""Fraction of the step that defines the rise time: one time constant of a first order."""

UNSETTLED_FRACTION = 0.25
"""A step whose axis starts further than this fraction of its amplitude from hover
started before the vehicle settled (its figures are noted as such)..."""

UNSETTLED_SPREADS = 3.0
"""... if the offset also stands out of the axis's scatter before the step by this many
standard deviations (noise alone does not make a step unsettled)."""

SETTLE_AVERAGE_S = 0.1
"""The start of a step, for telling whether the vehicle had settled, is the stepped
axis over this long before it: its mean and its scatter."""

_HISTORY = 256
"""Ticks a step observer keeps for :data:`SETTLE_AVERAGE_S` when not told its rate (0.1 s
up to 2.5 kHz)."""
_NO_TIME = -(1 << 62)
"""The time of a slot of the ring not written yet: before any window."""


SETPOINT_HOLD_S = 0.1
"""A step found in a setpoint (:func:`setpoint_steps`) holds its level at least this
long."""


def setpoint_steps(
    t_s: np.ndarray, y: np.ndarray, min_amplitude: float = 0.5 * math.pi / 180.0
) -> list[tuple[int, int, float]]:
    """The steps of a logged setpoint: ``(start, end, amplitude)``, ``start`` the index
    of the first sample at the step's level, ``end`` of the first after it.

    A step is a level held (each sample within ``1e-6`` of relative and absolute error
    of the one before, as a scripted setpoint repeats itself) for
    :data:`SETPOINT_HOLD_S` or more, ``min_amplitude`` or more away from the level
    before it, which the setpoint takes again right after it. An attitude loop's
    setpoints hold no level, so they hold no step; nor is a step's return to the level
    before one (what follows that is not the step's level again). How long the level
    before was held is not asked: PX4 takes an offboard rate setpoint only when its
    control mode is next published (2 Hz), so the held zero before a scripted step
    may be short.

    Parameters
    ----------
    t_s : numpy.ndarray
        The samples' times [s], shape (N,).
    y : numpy.ndarray
        The setpoint's samples, shape (N,).
    min_amplitude : float
        The smallest change from the level before that is a step, in the unit of ``y``
        (by default 0.5 deg/s, for a rate setpoint in rad/s).
    """
    y = np.asarray(y, dtype=np.float64)
    if len(y) < 3:
        return []
    t_s = np.asarray(t_s, dtype=np.float64)
    # holds: runs of samples each within the tolerance of the one before
    change = np.abs(np.diff(y)) > 1e-6 * np.maximum(np.abs(y[1:]), 1.0)
    a = np.concatenate([[0], np.nonzero(change)[0] + 1])
    b = np.concatenate([a[1:], [len(y)]])
    level = y[a]
    duration = np.where(b < len(y), t_s[np.minimum(b, len(y) - 1)], t_s[-1]) - t_s[a]
    if len(a) < 3:
        return []
    before, step, after = level[:-2], level[1:-1], level[2:]
    keep = (
        (duration[1:-1] >= SETPOINT_HOLD_S)
        & (np.abs(after - before) <= 1e-6 * np.maximum(np.abs(before), 1.0))
        & (np.abs(step - before) >= min_amplitude)
    )
    return [(int(a[k + 1]), int(b[k + 1]), float(step[k] - before[k])) for k in np.nonzero(keep)[0]]


def is_unsettled(offset: float, spread: float, amplitude: float) -> bool:
    """Whether a step started before the vehicle settled: the mean ``offset`` from hover
    of its axis before it, beyond ``UNSETTLED_FRACTION`` of the ``amplitude`` and beyond
    ``UNSETTLED_SPREADS`` times the axis's standard deviation ``spread`` there.

    Parameters
    ----------
    offset : float
        The stepped axis's mean over the last ``SETTLE_AVERAGE_S`` before the step, minus
        its hover value (SI unit of the axis).
    spread : float
        Its standard deviation over the same time.
    amplitude : float
        The commanded step (SI unit of the axis).
    """
    return abs(offset) > max(UNSETTLED_FRACTION * abs(amplitude), UNSETTLED_SPREADS * spread)


# (not frozen: a frozen dataclass sets each field through object.__setattr__, and a
# batch of 1,000 vehicles makes 1,000 of these at each step's end: 1.0 against 0.14 ms)
@dataclass(slots=True)
class StepResult:
    """Figures of one step of one run (one vehicle of the batch).

    Attributes
    ----------
    controller : str
        The name of the law flown.
    sequence : str
        The name of the sequence flown.
    axis : str
        The stepped axis, one of :data:`STEPPED_AXES`.
    amplitude : float
        The commanded step (SI unit of the axis).
    start_s : float
        Time of the step's start (its ``step_start`` marker) [s].
    rise_time_s : float or None
        Time from the step start until the stepped axis first reached its value there
        plus ``RISE_FRACTION`` of the amplitude, interpolated between ticks [s]; None: it
        never did.
    peak_az : float
        The signed deviation of a_z of largest magnitude from its value at the step
        start [m/s^2].
    peak_abs_deviation : dict[str, float]
        By output (``OUTPUTS``), the largest magnitude of its deviation from its value at
        the step start (SI unit of the output).
    ticks : int
        Control ticks of the step.
    ticks_at_limit : int
        Of these, the ticks with an actuator command at a limit.
    start_offset : float
        The stepped axis just before the step (its mean over ``SETTLE_AVERAGE_S``) minus
        its hover value (SI unit of the axis).
    start_spread : float
        The standard deviation of the stepped axis over the same time.
    """

    controller: str
    sequence: str
    axis: str
    amplitude: float
    start_s: float
    rise_time_s: float | None
    peak_az: float
    peak_abs_deviation: dict[str, float]
    ticks: int = 0
    ticks_at_limit: int = 0
    start_offset: float = 0.0
    start_spread: float = 0.0

    @property
    def at_limit_fraction(self) -> float:
        """Fraction of the step's ticks with an actuator command at a limit."""
        return self.ticks_at_limit / self.ticks if self.ticks else 0.0

    @property
    def unsettled(self) -> bool:
        """Whether the step started before the vehicle settled on its axis."""
        return is_unsettled(self.start_offset, self.start_spread, self.amplitude)

    def as_json(self) -> dict[str, object]:
        return fields_json(
            self, ("controller", "sequence", "axis", "amplitude", "rise_time_s", "peak_az")
        )


def _signals(outputs: np.ndarray, rates: np.ndarray | None, j: int) -> np.ndarray:
    """What a step on axis ``j`` of :data:`STEPPED_AXES` observes: the outputs (B, 4),
    and for a rate step the body rates after them (B, 7)."""
    if j < len(OUTPUTS):
        return outputs
    if rates is None:
        raise ValueError("a rate step needs the body rates")
    return np.concatenate((outputs, rates), axis=1)


class _Open:
    def __init__(self, marker_time_us: int, axis: str, amplitude: float, y0: np.ndarray) -> None:
        self.start_us = marker_time_us
        self.axis = axis
        self.j = STEPPED_AXES.index(axis)
        self.amplitude = amplitude
        self.y0 = y0 = np.array(y0, dtype=float)  # the kernel's own copy
        self.target = y0[:, self.j] + RISE_FRACTION * amplitude
        batch = y0.shape[0]
        self.rise = np.full(batch, np.nan)
        # signed deviation of largest magnitude, per output
        self.peak = np.zeros((batch, len(OUTPUTS)))
        self.sign = math.copysign(1.0, amplitude) if amplitude else 1.0
        self.prev_t = marker_time_us
        self.prev_y = y0[:, self.j].copy()
        self.ticks = 0
        self.at_limit = np.zeros(batch, dtype=np.int64)
        self.start_offset = np.zeros(batch)  # (B,): stepped axis before, mean minus hover
        self.start_spread = np.zeros(batch)  # (B,): and its standard deviation


class StepObserver:
    """Collects :class:`StepResult` from ``step_start`` / ``step_end`` markers and ticks.

    Parameters
    ----------
    rate_hz : float or None
        The rate of the ticks it is shown [Hz], for how many it keeps of the last
        :data:`SETTLE_AVERAGE_S`; None: enough for 2.5 kHz.
    """

    def __init__(self, rate_hz: float | None = None) -> None:
        self._size = _HISTORY if rate_hz is None else math.ceil(SETTLE_AVERAGE_S * rate_hz) + 2
        self.results: list[StepResult] = []
        self._open: dict[int, _Open] = {}
        # the last ticks' outputs and rates, for the stepped axis's mean and scatter
        # before a step: copied into two rings, (S, B, 4) and (S, B, 3), in one compiled
        # call a tick (the loop writes its arrays again next tick), their times and
        # whether rates came
        self._outputs_ring = np.empty((0, 0, 4))
        self._rates_ring = np.empty((0, 0, 3))
        # each row's time, whether it has rates, and the row the next tick takes: arrays
        # the kernel writes (the bridge's compiled segments advance them too)
        self._times = np.full(self._size, _NO_TIME, dtype=np.int64)
        self._with_rates = np.zeros(self._size, dtype=np.uint8)
        self._cursor = np.zeros(1, dtype=np.int64)
        self._rings = self._ring_arrays()
        self._controller = ""
        self._sequence = ""
        k = _compiled  # (what a tick calls, bound once)
        self._remember, self._observe, self._count = k.remember, k.observe, k.count_at_limit

    def observe(self, time_us: int, outputs: np.ndarray, rates: np.ndarray | None = None) -> None:
        """Ground-truth outputs (B, 4) and body rates (B, 3) at ``time_us`` (copied:
        the arrays may be written again after the call).

        Parameters
        ----------
        time_us : int
            The tick's time [us].
        outputs : numpy.ndarray
            The controlled outputs ``[a_z, p_dot, q_dot, r_dot]``, shape (B, 4).
        rates : numpy.ndarray or None
            The body rates ``[p, q, r]`` [rad/s], shape (B, 3); None: not given (a
            ``ValueError`` while a rate step is open).
        """
        try:  # (the kernel checks the arrays: the loop's always pass)
            self._remember(self._rings, time_us, outputs, rates)
        except ValueError:  # the first tick of a batch size, or arrays of other layouts
            outputs = np.ascontiguousarray(outputs, dtype=float)
            if rates is not None:
                rates = np.ascontiguousarray(rates, dtype=float)
            self._rings_for(outputs.shape[0])
            self._remember(self._rings, time_us, outputs, rates)
        if not self._open:
            return
        for s in self._open.values():
            self._observe(
                _signals(outputs, rates, s.j),
                s.y0,
                s.peak,
                s.rise,
                s.target,
                s.prev_y,
                s.j,
                s.sign,
                s.prev_t,
                time_us,
                s.start_us,
            )
            s.prev_t = time_us

    def _rings_for(self, batch: int) -> None:
        """The rings of the last ticks, for ``batch`` vehicles (emptied when it changes)."""
        if self._outputs_ring.shape[1] != batch:
            self._outputs_ring = np.empty((self._size, batch, 4))
            self._rates_ring = np.empty((self._size, batch, 3))
            self._times[:] = _NO_TIME
            self._rings = self._ring_arrays()

    def _ring_arrays(self) -> tuple[np.ndarray, ...]:
        """What the kernel's ``remember`` writes a tick into (its docstring)."""
        return (self._outputs_ring, self._rates_ring, self._times, self._with_rates, self._cursor)

    def command(self, u: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        """The actuator commands (B, n) of a tick, and their limits (n,).

        Parameters
        ----------
        u : numpy.ndarray
            The tick's actuator commands [pprz], shape (B, n).
        lower, upper : numpy.ndarray
            Their limits [pprz], shape (n,): a command at or beyond one is at a limit.
        """
        if not self._open:
            return
        for s in self._open.values():
            s.ticks += 1
            try:  # (the kernel checks the arrays)
                self._count(u, lower, upper, s.at_limit)
            except (ValueError, TypeError):  # commands of other layouts
                u = np.ascontiguousarray(u, dtype=float)
                self._count(u, lower, upper, s.at_limit)

    def segment(self, batch: int, lower: np.ndarray, upper: np.ndarray) -> tuple[object, ...]:
        """What a caller in C that observes ticks as :meth:`observe` and :meth:`command`
        do (the bridge's compiled segments, ``hil/_crossing.pyx``) writes into: the
        rings of ``batch`` vehicles, their times, flags and cursor, each open step's
        ``(y0, peak, rise, target, prev_y, j, sign, prev_t, start_us, at_limit)``, and
        the commands' limits. :meth:`segment_done` then moves the steps on.

        Parameters
        ----------
        batch : int
            Vehicles in the batch (the rings are made anew, empty, when it changes).
        lower, upper : numpy.ndarray
            The actuator commands' limits [pprz], shape (n,), handed on to the caller.
        """
        self._rings_for(batch)
        steps = tuple(
            (s.y0, s.peak, s.rise, s.target, s.prev_y, s.j, s.sign, s.prev_t, s.start_us,
             s.at_limit)
            for s in self._open.values()
        )  # fmt: skip
        return (*self._rings, steps, lower, upper)

    def segment_done(self, ticks: int, last_us: int) -> None:
        """``ticks`` ticks observed through :meth:`segment`'s arrays, the last at
        ``last_us``: each open step's count of ticks and its last time.

        Parameters
        ----------
        ticks : int
            Ticks the caller observed (0: none, nothing moves).
        last_us : int
            Time of the last of them [us].
        """
        if ticks:
            for s in self._open.values():
                s.ticks += ticks
                s.prev_t = last_us

    def step_started(
        self,
        time_us: int,
        index: int,
        axis: str,
        amplitude: float,
        controller: str,
        sequence: str,
        outputs: np.ndarray,
        rates: np.ndarray | None = None,
    ) -> None:
        self._controller, self._sequence = controller, sequence
        j = STEPPED_AXES.index(axis)
        step = _Open(time_us, axis, amplitude, _signals(outputs, rates, j))
        since = time_us - SETTLE_AVERAGE_S * 1e6
        # the rings' ticks in the window, the stepped column of the outputs or the rates
        times = self._times
        kept = (times > since) & (times <= time_us)
        n = len(OUTPUTS)
        if j >= n:
            kept &= self._with_rates.astype(bool)
        ring, column = (self._outputs_ring, j) if j < n else (self._rates_ring, j - n)
        before = ring[kept, :, column] if kept.any() else step.y0[None, :, j]
        step.start_offset = before.mean(axis=0) - STEPPED_HOVER[step.j]
        step.start_spread = before.std(axis=0)
        self._open[index] = step

    def step_ended(self, index: int) -> list[StepResult]:
        s = self._open.pop(index, None)
        if s is None:
            return []
        # each vehicle's figures as Python floats, taken from lists (a numpy scalar a
        # figure cost a batch of 1,000 a fifth of its flight), the results made by one
        # `map` over the columns, in the order of StepResult's fields
        n = s.y0.shape[0]
        same = (self._controller, self._sequence, s.axis, s.amplitude, s.start_us * 1e-6)
        rises = [None if r != r else r for r in s.rise.tolist()]  # (NaN: never rose)
        peaks_az = s.peak[:, 0].tolist()
        # (a dict display per row: dict(zip(...)) cost a batch of 1,000 0.37 ms, this 0.2)
        a_z, p_dot, q_dot, r_dot = OUTPUTS
        deviations = [
            {a_z: d0, p_dot: d1, q_dot: d2, r_dot: d3} for d0, d1, d2, d3 in np.abs(s.peak).tolist()
        ]
        at_limit = s.at_limit.tolist()  # (int64: Python ints)
        columns = (rises, peaks_az, deviations, repeat(s.ticks, n), at_limit)
        firsts = (repeat(v, n) for v in same)
        out = list(
            map(StepResult, *firsts, *columns, s.start_offset.tolist(), s.start_spread.tolist())
        )
        self.results.extend(out)
        return out

    def abandon(self) -> None:
        """Drop steps that never ended (an interrupted run)."""
        self._open.clear()


@dataclass(frozen=True)
class HoldResult:
    """How well a run without steps held its start (one vehicle of the batch).

    Attributes
    ----------
    controller : str
        The name of the law flown.
    sequence : str
        The name of the sequence flown.
    duration_s : float
        How long the run flew [s].
    max_attitude_deg : float
        Largest rotation from the start attitude (any axis) [deg].
    max_altitude_dev_m : float
        Largest change of altitude from the start [m].
    """

    controller: str
    sequence: str
    duration_s: float
    max_attitude_deg: float
    max_altitude_dev_m: float

    def as_json(self) -> dict[str, object]:
        return jsonable(self)  # type: ignore[no-any-return]


class HoldObserver:
    """The largest attitude and altitude excursions of a run from its start state.

    Parameters
    ----------
    attitude : numpy.ndarray
        The start attitudes, quaternions ``[w, x, y, z]`` body to NED, shape (B, 4).
    position_ned_m : numpy.ndarray
        The start positions, NED [m], shape (B, 3): their altitudes are held against.
    """

    def __init__(self, attitude: np.ndarray, position_ned_m: np.ndarray) -> None:
        self.q0 = attitude.copy()
        self.z0 = position_ned_m[:, 2].copy()
        self.cos_half = np.ones(len(attitude))  # smallest |<q, q0>| so far
        self.dz = np.zeros(len(attitude))

    def observe(self, attitude: np.ndarray, position_ned_m: np.ndarray) -> None:
        dot = np.abs(np.sum(attitude * self.q0, axis=1))
        np.minimum(self.cos_half, dot, out=self.cos_half)
        np.maximum(self.dz, np.abs(position_ned_m[:, 2] - self.z0), out=self.dz)

    def results(self, controller: str, sequence: str, duration_s: float) -> list[HoldResult]:
        angle = np.degrees(2.0 * np.arccos(np.clip(self.cos_half, 0.0, 1.0)))
        return [
            HoldResult(controller, sequence, duration_s, float(a), float(d))
            for a, d in zip(angle, self.dz, strict=True)
        ]


@dataclass(frozen=True)
class HoverResult:
    """The altitude band of a hover after a takeoff, before the next step or landing
    (one vehicle of the batch).

    Attributes
    ----------
    controller : str
        The name of the law flown.
    target_m : float
        The height the takeoff climbed to [m above the ground].
    start_s : float
        When the hover began, the takeoff's climb over [s from the start of the sequence].
    duration_s : float
        How long it was flown [s] (the planned :attr:`planned_s`, or less when cut short).
    min_altitude_m, max_altitude_m : float
        The lowest and highest altitude (-z, NED) over the hover's ticks [m].
    planned_s : float or None
        How long the sequence holds it [s].
    cut_short : str or None
        What ended it before :attr:`planned_s` (``abort``, ``interruption``, ``flight
        controller's loss``); None when it was flown whole. After an abort the vehicle
        flies the abort's hold, not the hover: it is not observed.
    """

    controller: str
    target_m: float
    start_s: float
    duration_s: float
    min_altitude_m: float
    max_altitude_m: float
    planned_s: float | None = None
    cut_short: str | None = None

    @property
    def max_error_m(self) -> float:
        """The largest distance from the target height [m]."""
        return max(
            abs(self.min_altitude_m - self.target_m), abs(self.max_altitude_m - self.target_m)
        )

    def as_json(self) -> dict[str, object]:
        return {**jsonable(self), "max_error_m": self.max_error_m}


class HoverObserver:
    """The lowest and highest altitude (-z, NED) over a window of ticks.

    Parameters
    ----------
    batch : int
        Vehicles in the batch.
    """

    def __init__(self, batch: int) -> None:
        self.low = np.full(batch, np.inf)
        self.high = np.full(batch, -np.inf)
        self.ticks = 0

    def observe(self, position_ned_m: np.ndarray) -> None:
        altitude = -position_ned_m[:, 2]
        np.minimum(self.low, altitude, out=self.low)
        np.maximum(self.high, altitude, out=self.high)
        self.ticks += 1

    def results(
        self,
        controller: str,
        target_m: float,
        start_s: float,
        duration_s: float,
        planned_s: float | None = None,
        cut_short: str | None = None,
    ) -> list[HoverResult]:
        # (+ 0.0: the ground is at 0 m, not -0 m)
        return [
            HoverResult(
                controller,
                target_m,
                start_s,
                duration_s,
                float(lo) + 0.0,
                float(hi) + 0.0,
                planned_s,
                cut_short,
            )
            for lo, hi in zip(self.low, self.high, strict=True)
        ]
