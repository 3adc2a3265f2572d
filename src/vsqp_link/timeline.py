"""Timelines: what is stepped, how much, when; and the timed schedule they give.

A timeline is a duration and a list of steps on the controlled outputs. A step's
amplitude is relative to the hover demand of its axis (``a_z`` relative to ``-g``,
angular accelerations relative to zero), in the axis' SI unit. While an axis is
stepped the outer loop of that axis is out of the way; the others hold hover.

These are what the bridge flies; the sequence *files* (repetitions, order, shapes,
units, abort limits) are :mod:`vsqp_link.plans`, which compiles them into timelines;
the built-in ones are TOML files too (``vsqp_link/data/sequences/``,
``plans.builtin_timeline``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from vsqp_link.airframe import OUTPUTS
from vsqp_link.errors import SequenceError
from vsqp_link.signals import OUTER_AXES, Reference

__all__ = [
    "MotorStepTest",
    "ActionKind",
    "Shape",
    "Event",
    "EventKind",
    "Action",
    "Limits",
    "Schedule",
    "Timeline",
    "Step",
]


class Shape(StrEnum):
    """The waveform of a step (:meth:`Step.value`)."""

    STEP = "step"
    DOUBLET = "doublet"
    RAMP = "ramp"
    CHIRP = "chirp"


class ActionKind(StrEnum):
    """What an :class:`Action` asks of the flight controller."""

    ARM = "arm"
    DISARM = "disarm"
    TAKEOFF = "takeoff"
    LAND = "land"


@dataclass(frozen=True)
class Step:
    """One step on one output.

    Attributes
    ----------
    axis : str
        One of :data:`~vsqp_link.airframe.OUTPUTS`.
    amplitude : float
        Relative to the hover demand of the axis, SI unit of the axis.
    start_s, duration_s : float
        [s] from the start of the sequence.
    shape : Shape
        The waveform (:meth:`value`).
    f0_hz, f1_hz : float
        A ``chirp``'s frequencies at its start and its end [Hz]; other shapes ignore
        them.
    label : str
        A note the step's log markers carry (a plan's ``rep 2`` and segment name); may
        be empty.
    """

    axis: str
    amplitude: float
    start_s: float
    duration_s: float
    shape: Shape = Shape.STEP
    f0_hz: float = 0.0
    f1_hz: float = 0.0
    label: str = ""

    def value(self, t_s: float) -> float:
        """The step's offset from hover at ``t_s`` into it (the shape's waveform).

        ``step``: the amplitude; ``doublet``: the amplitude for the first half, its
        opposite for the second; ``ramp``: from 0 to the amplitude, linearly;
        ``chirp``: a sine of the amplitude sweeping linearly from ``f0_hz`` to ``f1_hz``.

        Parameters
        ----------
        t_s : float
            Time since the step's start [s].
        """
        a, d = self.amplitude, self.duration_s
        if self.shape == Shape.DOUBLET:
            return a if t_s < 0.5 * d else -a
        if self.shape == Shape.RAMP:
            return a * min(max(t_s / d, 0.0), 1.0)
        if self.shape == Shape.CHIRP:
            phase = self.f0_hz * t_s + 0.5 * (self.f1_hz - self.f0_hz) * t_s * t_s / d
            return a * math.sin(2.0 * math.pi * phase)
        return a

    @property
    def axis_index(self) -> int:
        """Index in the reference: outputs 0-3, then the outer-loop axes 4-9."""
        if self.axis in OUTPUTS:
            return OUTPUTS.index(self.axis)
        return len(OUTPUTS) + OUTER_AXES.index(self.axis)

    @property
    def inner(self) -> bool:
        """A step on an inner-loop output (``a_z``, ``p_dot``, ...)."""
        return self.axis in OUTPUTS

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class Limits:
    """Abort limits of a flight test; ``None`` is no limit.

    Attributes
    ----------
    max_attitude_rad : float or None
        Largest tilt from level (roll and pitch together) [rad].
    max_rate_rad_s : float or None
        Largest body rate on any axis [rad/s].
    max_accel_m_s2 : float or None
        Largest acceleration relative to the ground (NED), any direction [m/s^2].
    min_altitude_m : float or None
        Lowest altitude above the ground [m].
    max_time_s : float or None
        Longest time from the start of the session [s].
    """

    max_attitude_rad: float | None = None
    max_rate_rad_s: float | None = None
    max_accel_m_s2: float | None = None
    min_altitude_m: float | None = None
    max_time_s: float | None = None

    @property
    def any(self) -> bool:
        return any(
            v is not None
            for v in (
                self.max_attitude_rad,
                self.max_rate_rad_s,
                self.max_accel_m_s2,
                self.min_altitude_m,
                self.max_time_s,
            )
        )

    def breach(
        self,
        tilt_rad: float,
        rate_rad_s: float,
        accel_m_s2: float,
        altitude_m: float,
        time_s: float,
    ) -> str | None:
        """The first limit past, as a sentence, or None, for the batch's extremes at
        ``time_s`` (``Plant.extremes``): the largest tilt from level, the largest body
        rate on any axis, the largest acceleration relative to the ground, and the
        lowest altitude.

        Parameters
        ----------
        tilt_rad : float
            Largest tilt from level [rad].
        rate_rad_s : float
            Largest body rate on any axis [rad/s].
        accel_m_s2 : float
            Largest acceleration relative to the ground [m/s^2].
        altitude_m : float
            Lowest altitude above the ground [m].
        time_s : float
            Time from the start of the session [s].
        """
        if self.max_time_s is not None and time_s > self.max_time_s:
            return f"time {time_s:.4g} s beyond the limit {self.max_time_s:g} s"
        if self.max_attitude_rad is not None and tilt_rad > self.max_attitude_rad:
            return (
                f"tilt {math.degrees(tilt_rad):.4g} deg beyond the limit "
                f"{math.degrees(self.max_attitude_rad):g} deg"
            )
        if self.max_rate_rad_s is not None and rate_rad_s > self.max_rate_rad_s:
            return (
                f"body rate {math.degrees(rate_rad_s):.4g} deg/s beyond the limit "
                f"{math.degrees(self.max_rate_rad_s):g} deg/s"
            )
        if self.max_accel_m_s2 is not None and accel_m_s2 > self.max_accel_m_s2:
            return (
                f"acceleration {accel_m_s2:.4g} m/s^2 beyond the limit "
                f"{self.max_accel_m_s2:g} m/s^2"
            )
        if self.min_altitude_m is not None and altitude_m < self.min_altitude_m:
            return f"altitude {altitude_m:.4g} m below the limit {self.min_altitude_m:g} m"
        return None


@dataclass(frozen=True)
class Action:
    """A command to the flight controller at ``time_s``: ``arm``, ``disarm``, and on
    PX4 ``takeoff`` (to ``height_m`` above the ground) and ``land``.

    Attributes
    ----------
    time_s : float
        When, from the start of the sequence [s].
    kind : ActionKind
    height_m : float
        A takeoff's height above the ground [m].
    duration_s : float
        How long the segment lasts (a takeoff's climb, a landing) [s].
    """

    time_s: float
    kind: ActionKind
    height_m: float = 0.0
    duration_s: float = 0.0


@dataclass(frozen=True)
class Timeline:
    """A named list of steps over a fixed duration; validated when built.

    ``limits`` end the run (and the session) when breached; ``actions`` arm and
    disarm the flight controller on the way.

    Attributes
    ----------
    name : str
        The timeline's name (errors name it when there is no ``source``).
    duration_s : float
        Length of the sequence [s], positive; every step ends within it.
    steps : tuple of Step
        The steps; steps on one axis may not overlap.
    description : str
        A line of free text about the sequence.
    source : str
        Where it was read from (a sequence file's path), named in errors.
    limits : Limits
        The abort limits; the default has none.
    actions : tuple of Action
        The commands to the flight controller.
    """

    name: str
    duration_s: float
    steps: tuple[Step, ...] = ()
    description: str = ""
    source: str = ""
    limits: Limits = Limits()
    actions: tuple[Action, ...] = ()

    def __post_init__(self) -> None:
        where = self.source or self.name
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise SequenceError(f"{where}: duration_s must be positive, got {self.duration_s}")
        for i, s in enumerate(self.steps):
            label = f"{where}: steps[{i}]"
            if s.axis not in OUTPUTS + OUTER_AXES:
                raise SequenceError(
                    f"{label}: unknown axis {s.axis!r} (expected one of "
                    f"{', '.join(OUTPUTS + OUTER_AXES)})"
                )
            if not np.isfinite(s.amplitude):
                raise SequenceError(f"{label}: amplitude must be a finite number")
            if not (s.start_s >= 0 and s.duration_s > 0):
                raise SequenceError(
                    f"{label}: start_s must be >= 0 and duration_s > 0, "
                    f"got {s.start_s} and {s.duration_s}"
                )
            if s.end_s > self.duration_s + 1e-9:
                raise SequenceError(
                    f"{label}: ends at {s.end_s:g} s, after the sequence ({self.duration_s:g} s)"
                )
        by_axis: dict[str, list[Step]] = {}
        for s in self.steps:
            by_axis.setdefault(s.axis, []).append(s)
        for axis, steps in by_axis.items():
            steps.sort(key=lambda s: s.start_s)
            for a, b in zip(steps, steps[1:], strict=False):
                if b.start_s < a.end_s - 1e-9:
                    raise SequenceError(
                        f"{where}: steps on {axis} overlap ({a.start_s:g}-{a.end_s:g} s and "
                        f"{b.start_s:g}-{b.end_s:g} s)"
                    )

    def hover_window(self) -> tuple[float, float, float] | None:
        """After the first takeoff: (height [m], start [s], end [s]) of the hover from
        the takeoff segment's end to the next step or landing; None without one."""
        takeoff = next((a for a in self.actions if a.kind == ActionKind.TAKEOFF), None)
        if takeoff is None:
            return None
        start = takeoff.time_s + takeoff.duration_s
        later = [s.start_s for s in self.steps if s.start_s >= start - 1e-9]
        later += [a.time_s for a in self.actions if a.kind == ActionKind.LAND and a.time_s >= start]
        end = min(later, default=self.duration_s)
        return (takeoff.height_m, start, end) if end > start + 1e-9 else None

    @property
    def flies_px4(self) -> bool:
        """Whether it takes off or lands: a flight of PX4 through offboard setpoints."""
        return any(a.kind in (ActionKind.TAKEOFF, ActionKind.LAND) for a in self.actions)

    def schedule(self, rate_hz: float, hover_outputs: np.ndarray) -> Schedule:
        return Schedule(self, rate_hz, hover_outputs)


class EventKind(StrEnum):
    STEP_START = "step_start"
    STEP_END = "step_end"
    ARM = "arm"
    DISARM = "disarm"
    TAKEOFF = "takeoff"
    LAND = "land"


@dataclass(frozen=True)
class Event:
    """A step boundary or an action, at the control tick ``tick`` of the sequence.

    Attributes
    ----------
    tick : int
        Control tick, from the start of the sequence.
    kind : EventKind
    step_index : int
        Index of the step in ``Timeline.steps``; -1 for an action.
    step : Step or None
        The step that starts or ends; ``None`` for an action.
    action : Action or None
        The action; ``None`` for a step's start or end.
    """

    tick: int
    kind: EventKind
    step_index: int
    step: Step | None
    action: Action | None = None


def _reference(values: np.ndarray, active: np.ndarray) -> Reference:
    n = len(OUTPUTS)
    return Reference(values[:n].copy(), active[:n].copy(), values[n:].copy(), active[n:].copy())


class Schedule:
    """A timeline turned into control ticks: the reference at each tick, and events.

    The reference is piecewise constant while only ``step`` and ``doublet`` shapes
    are active; :meth:`reference` returns the same object until it changes, so a
    caller can tell a change by identity. During a ``ramp`` or ``chirp`` it changes
    every tick.

    Parameters
    ----------
    timeline : Timeline
        What flies.
    rate_hz : float
        Control rate [Hz]: ticks per second.
    hover_outputs : numpy.ndarray
        The demand of the outputs in hover, shape (4,) (``Airframe.hover_outputs``),
        which the steps' amplitudes are relative to.
    """

    def __init__(self, timeline: Timeline, rate_hz: float, hover_outputs: np.ndarray) -> None:
        self.timeline = timeline
        self.rate_hz = rate_hz
        self.n_ticks = int(round(timeline.duration_s * rate_hz))
        events = []
        for i, s in enumerate(timeline.steps):
            events.append(Event(int(round(s.start_s * rate_hz)), EventKind.STEP_START, i, s))
            events.append(Event(int(round(s.end_s * rate_hz)), EventKind.STEP_END, i, s))
        for a in timeline.actions:
            events.append(Event(int(round(a.time_s * rate_hz)), EventKind(a.kind), -1, None, a))
        # at one tick, ends before starts, so that back-to-back steps hand over cleanly
        events.sort(key=lambda e: (e.tick, e.kind is EventKind.STEP_START))
        self.events = tuple(events)
        self._hover = np.asarray(hover_outputs, dtype=float)
        # piecewise-constant pieces: every boundary, and the middle of each doublet
        bounds: list[tuple[int, int, Step | None]] = []  # (tick, +1 start / -1 end, step)
        self._dynamic: list[tuple[int, int, Step]] = []
        for s in timeline.steps:
            t0, t1 = int(round(s.start_s * rate_hz)), int(round(s.end_s * rate_hz))
            if s.shape in (Shape.RAMP, Shape.CHIRP):
                self._dynamic.append((t0, t1, s))
            bounds.append((t0, 1, s))
            bounds.append((t1, -1, s))
            if s.shape == Shape.DOUBLET:
                bounds.append((int(round((s.start_s + 0.5 * s.duration_s) * rate_hz)), 0, s))
        bounds.sort(key=lambda b: (b[0], b[1] > 0))
        self._segments: list[tuple[int, Reference]] = []
        # outputs, then the outer-loop axes (offsets from hover: zero attitude and rate)
        self._base = np.concatenate([self._hover, np.zeros(len(OUTER_AXES))])
        values = self._base.copy()
        active = np.zeros(len(values), dtype=bool)
        self._segments.append((0, _reference(values, active)))
        for tick, what, step in bounds:
            assert step is not None
            j = step.axis_index
            if what > 0:
                values[j] = self._base[j] + step.value(0.0)
                active[j] = True
            elif what == 0:
                values[j] = self._base[j] + step.value(0.75 * step.duration_s)
            else:
                values[j] = self._base[j]
                active[j] = False
            ref = _reference(values, active)
            if self._segments[-1][0] == tick:
                self._segments[-1] = (tick, ref)
            else:
                self._segments.append((tick, ref))
        self._starts = np.array([t for t, _ in self._segments])

    @property
    def dynamic_ticks(self) -> frozenset[int]:
        """Ticks at which a ramp or chirp changes the reference."""
        return frozenset(t for t0, t1, _ in self._dynamic for t in range(t0, t1))

    def reference(self, tick: int) -> Reference:
        i = int(np.searchsorted(self._starts, tick, side="right")) - 1
        ref = self._segments[i][1]
        live = [(t0, s) for t0, t1, s in self._dynamic if t0 <= tick < t1]
        if not live:
            return ref
        values = np.concatenate([ref.values, ref.outer])
        for t0, s in live:
            values[s.axis_index] = self._base[s.axis_index] + s.value((tick - t0) / self.rate_hz)
        n = len(OUTPUTS)
        return Reference(values[:n], ref.active, values[n:], ref.outer_active)


@dataclass(frozen=True)
class MotorStepTest:
    """A motor test bench's schedule: commands over time, ``commands[i]`` (n,) from
    ``start_s[i]`` on, open loop (``hil/motorbench.py`` plays it).

    Attributes
    ----------
    start_s : numpy.ndarray
        Start of each command, shape (k,), ascending, from the start of the test [s].
    commands : numpy.ndarray
        The motor commands, shape (k, n) [pprz].
    duration_s : float
        Length of the test [s].
    """

    start_s: np.ndarray
    commands: np.ndarray
    duration_s: float

    def timeline(self) -> Timeline:
        """What the bridge flies for the test: its length, with no steps (the bench
        plays the commands)."""
        return Timeline("motor-step-test", self.duration_s, (), "motor test bench, open loop")
