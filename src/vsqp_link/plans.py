"""The sequence language: flight-test plans in TOML (docs/sequences.md).

A plan says what is stepped, how much, for how long, how often, with which controllers
and when to stop for safety. It compiles into *runs*, a control law and a timeline
(:class:`~vsqp_link.timeline.Timeline`) each, that the one bridge loop flies in
loopback, against ``vsqp-link fc`` or against a flight controller; the markers of those
runs are what ``vsqp-link logs analyze`` aligns on.

Every quantity carries its unit (``"1 rad/s^2"``, ``"250 ms"``, ``"30 deg"``); errors
name the file, the line and the key, and say what was expected.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from enum import StrEnum
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vsqp_link.airframe import OUTPUTS, Airframe
from vsqp_link.control import LAWS, LawName, law_of
from vsqp_link.errors import SequenceError, read_text_file
from vsqp_link.timeline import Action, ActionKind, Limits, MotorStepTest, Shape, Step, Timeline
from vsqp_link.usertext import load_toml, toml_string

__all__ = [
    "BUILTIN_NAMES",
    "BUILTIN_PLANS",
    "builtin_timeline",
    "Order",
    "Plan",
    "Segment",
    "SegmentKind",
    "TimelineRow",
    "load_plan",
    "parse_plan",
    "plan_to_toml",
    "resolve_plan",
]


class SegmentKind(StrEnum):
    HOLD = "hold"
    STEP = "step"
    DOUBLET = "doublet"
    RAMP = "ramp"
    CHIRP = "chirp"
    ARM = "arm"
    DISARM = "disarm"
    TAKEOFF = "takeoff"
    LAND = "land"
    MOTOR = "motor"


EXCITATIONS = (SegmentKind.STEP, SegmentKind.DOUBLET, SegmentKind.RAMP, SegmentKind.CHIRP)
ACTIONS = (SegmentKind.ARM, SegmentKind.DISARM, SegmentKind.TAKEOFF, SegmentKind.LAND)
"""Segments that command the flight controller: ``takeoff`` and ``land`` fly on PX4."""
PX4_ONLY = (SegmentKind.TAKEOFF, SegmentKind.LAND)


class Order(StrEnum):
    """How repetitions of several controllers are flown."""

    BLOCKED = "blocked"  # all repetitions of one law, then the next law
    INTERLEAVED = "interleaved"  # repetition 1 of every law, then repetition 2, ...
    RANDOM = "random"  # interleaved, the laws in a seeded random order per repetition


# -- units ----------------------------------------------------------------------------
_UNITS: dict[str, tuple[str, float]] = {
    "m/s^2": ("acceleration", 1.0),
    "g": ("acceleration", 9.80665),
    "rad/s^2": ("angular acceleration", 1.0),
    "deg/s^2": ("angular acceleration", math.pi / 180),
    "rad": ("angle", 1.0),
    "deg": ("angle", math.pi / 180),
    "rad/s": ("rate", 1.0),
    "deg/s": ("rate", math.pi / 180),
    "s": ("time", 1.0),
    "ms": ("time", 1e-3),
    "min": ("time", 60.0),
    "m": ("length", 1.0),
    "cm": ("length", 0.01),
    "Hz": ("frequency", 1.0),
    "pprz": ("command", 1.0),
}
_EXAMPLE = {
    "acceleration": "m/s^2",
    "angular acceleration": "rad/s^2",
    "angle": "deg",
    "rate": "deg/s",
    "time": "s",
    "length": "m",
    "frequency": "Hz",
    "command": "pprz",
}
AXIS_DIMENSION = {
    "a_z": "acceleration",
    "p_dot": "angular acceleration",
    "q_dot": "angular acceleration",
    "r_dot": "angular acceleration",
    "roll": "angle",
    "pitch": "angle",
    "yaw": "angle",
    "p": "rate",
    "q": "rate",
    "r": "rate",
}
AXES = tuple(AXIS_DIMENSION)
AMPLITUDE_LIMIT = {
    "acceleration": 200.0,
    "angular acceleration": 1e4,
    "angle": math.pi,
    "rate": 50.0,
}
"""The largest amplitude of each dimension a plan may ask for, saturation tests
included (SI): a vertical acceleration of 20 g, an angular acceleration no motor set
gives, half a turn (yaw is relative to the held heading), half the rate the HIL link
carries (its gyro limit, 100 rad/s); beyond them the plant's float64 state would not
stay finite, and the wire's float32 not exact."""
_SI = {
    "acceleration": "m/s^2",
    "angular acceleration": "rad/s^2",
    "angle": "rad",
    "rate": "rad/s",
}


def _a(noun: str) -> str:
    """The noun with its indefinite article: "an angular acceleration", "a time"."""
    return f"{'an' if noun[:1] in 'aeiou' else 'a'} {noun}"


_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z/^0-9]+)\s*$")


# -- where in the file ----------------------------------------------------------------
class _Locator:
    """Line numbers of keys in the TOML text, for error messages."""

    def __init__(self, text: str, source: str) -> None:
        self.lines = text.splitlines()
        self.source = source
        self._tables: list[tuple[int, str]] = []  # (line index, header)
        for i, line in enumerate(self.lines):
            m = re.match(r"^\s*\[\[?\s*([A-Za-z0-9_.]+)\s*\]\]?", line)
            if m:
                self._tables.append((i, m.group(1)))

    def _block(self, table: str | None, index: int) -> tuple[int, int]:
        if table is None:
            end = self._tables[0][0] if self._tables else len(self.lines)
            return 0, end
        starts = [i for i, name in self._tables if name == table]
        if index >= len(starts):
            return 0, len(self.lines)
        start = starts[index]
        later = [i for i, _ in self._tables if i > start]
        return start, later[0] if later else len(self.lines)

    def line(self, table: str | None = None, index: int = 0, key: str | None = None) -> int:
        start, end = self._block(table, index)
        if key is not None:
            pattern = re.compile(rf"^\s*{re.escape(key)}\s*=")
            for i in range(start, end):
                if pattern.match(self.lines[i]):
                    return i + 1
        return start + 1

    def error(
        self, message: str, table: str | None = None, index: int = 0, key: str | None = None
    ) -> SequenceError:
        where = f"{self.source}:{self.line(table, index, key)}"
        label = key if table is None else f"{table}[{index}].{key}" if key else f"{table}[{index}]"
        if table == "limits":
            label = f"limits.{key}" if key else "limits"
        return SequenceError(f"{where}: {label}: {message}" if label else f"{where}: {message}")


# -- values -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Segment:
    """One segment of a repetition.

    Attributes
    ----------
    kind : SegmentKind
    duration_s : float
        0 for ``arm`` and ``disarm``.
    axis : str or None
        The stepped output (excitations).
    amplitude : float
        SI unit of the axis; the offset from hover (excitations).
    f0_hz, f1_hz : float
        Start and end frequency of a chirp.
    command_pprz : float
        Motor command of a ``motor`` segment (test bench).
    motors : tuple of str
        Motors a ``motor`` segment commands (empty: all).
    name : str
    saturate : bool
        The amplitude is beyond what the airframe can hold, on purpose.
    height_m : float
        Height above the ground a ``takeoff`` climbs to.
    """

    kind: SegmentKind
    duration_s: float = 0.0
    axis: str | None = None
    amplitude: float = 0.0
    f0_hz: float = 0.0
    f1_hz: float = 0.0
    command_pprz: float = 0.0
    motors: tuple[str, ...] = ()
    name: str = ""
    saturate: bool = False
    height_m: float = 0.0


@dataclass(frozen=True)
class TimelineRow:
    """One row of ``vsqp-link sequence show``.

    Attributes
    ----------
    segment : str
        The segment's name, or its kind where it has none.
    axis : str
        The stepped axis; ``all`` for a ``motor`` segment, ``-`` for any other segment
        that steps none.
    start_s : float
        Start on the session's clock, the runs one after another [s].
    duration_s : float
        The segment's duration [s].
    amplitude : str
        The amplitude as printed, with its unit (also in degrees for an angle or a rate,
        with the band of a chirp, in pprz for a ``motor`` segment); ``-`` for a segment
        that steps nothing.
    controller : str
        The law that flies the run; ``px4`` for a plan PX4 flies with its own laws.
    repetition : int
        The repetition, from 1.
    """

    segment: str
    axis: str
    start_s: float
    duration_s: float
    amplitude: str
    controller: str
    repetition: int


@dataclass(frozen=True)
class Plan:
    """A flight-test plan: segments, repetitions, controllers, order and limits.

    Attributes
    ----------
    name : str
        The sequence's name, which every run's timeline takes.
    segments : tuple of Segment
        One repetition's segments, in the order they fly.
    description : str
        Free text, which every run's timeline takes.
    repetitions : int
        How many times the segments are flown (1 to 10,000 in a sequence file).
    lead_s : float
        Hover before a run's first segment [s].
    rest_s : float
        Hover after each repetition [s].
    controllers : tuple of str
        The laws that fly, by name; empty: every law of :data:`~vsqp_link.control.LAWS`.
    order : Order
        How the repetitions of several laws are split into runs.
    seed : int
        Seed of the ``random`` order.
    limits : Limits
        Abort limits of every run.
    source : str
        Where the plan was read from (a file's path, or ``NAME (built-in)``), for error
        messages; not compared.
    """

    name: str
    segments: tuple[Segment, ...]
    description: str = ""
    repetitions: int = 1
    lead_s: float = 1.0
    rest_s: float = 1.0
    controllers: tuple[str, ...] = ()
    order: Order = Order.BLOCKED
    seed: int = 0
    limits: Limits = field(default_factory=Limits)
    source: str = field(default="", compare=False)

    @property
    def bench(self) -> bool:
        """A motor test-bench plan (``motor`` segments, the vehicle clamped)."""
        return any(s.kind is SegmentKind.MOTOR for s in self.segments)

    @property
    def flies_px4(self) -> bool:
        """A flight of PX4 (``takeoff`` and ``land`` segments), through offboard."""
        return any(s.kind in PX4_ONLY for s in self.segments)

    @property
    def changes_every_tick(self) -> bool:
        """Whether a ramp or chirp changes the reference at every tick."""
        return any(s.kind in (SegmentKind.RAMP, SegmentKind.CHIRP) for s in self.segments)

    def kinds(self, override: list[LawName] | None = None) -> list[LawName]:
        """The laws that fly: ``override`` (``--controller``), the plan's, or every law
        of :data:`~vsqp_link.control.LAWS`.

        Parameters
        ----------
        override : list of str or None
            Laws to fly in place of the plan's, by name; ``None`` or empty: the plan's.
        """
        if override:
            return list(override)
        if self.controllers:
            return [law_of(c).name for c in self.controllers]
        return list(LAWS)

    # -- compiling ------------------------------------------------------------------------
    def _timeline(self, repetitions: list[int]) -> Timeline:
        """One run: ``lead``, then each repetition's segments followed by ``rest``."""
        steps: list[Step] = []
        actions: list[Action] = []
        t = self.lead_s
        for r in repetitions:
            for s in self.segments:
                if s.kind in EXCITATIONS:
                    assert s.axis is not None
                    label = f"rep {r + 1}" + (f" {s.name}" if s.name else "")
                    steps.append(
                        Step(
                            s.axis,
                            s.amplitude,
                            t,
                            s.duration_s,
                            Shape(s.kind.value),
                            s.f0_hz,
                            s.f1_hz,
                            label,
                        )
                    )
                elif s.kind in ACTIONS:
                    actions.append(Action(t, ActionKind(s.kind.value), s.height_m, s.duration_s))
                t += s.duration_s
            t += self.rest_s
        return Timeline(
            self.name,
            max(t, 1e-3),
            tuple(steps),
            self.description,
            self.source,
            self.limits,
            tuple(actions),
        )

    def _order(self, override: list[LawName] | None) -> list[tuple[LawName, list[int]]]:
        """Which law flies which repetitions, run by run."""
        kinds = self.kinds(override)
        reps = list(range(self.repetitions))
        if self.bench or self.flies_px4:  # one run: the bench's, or PX4's own controllers
            return [(kinds[0], reps)]
        if self.order is Order.BLOCKED:
            return [(k, reps) for k in kinds]
        rng = np.random.default_rng(self.seed)
        out = []
        for r in reps:
            order = list(kinds)
            if self.order is Order.RANDOM:
                order = [order[i] for i in rng.permutation(len(order))]
            out += [(k, [r]) for k in order]
        return out

    def runs(self, override: list[LawName] | None = None) -> tuple[tuple[LawName, Timeline], ...]:
        """The runs to fly, in order: a law and its timeline each (each from hover).

        Parameters
        ----------
        override : list of str or None
            Laws to fly in place of the plan's (:meth:`kinds`); ``None`` or empty: the
            plan's. A bench or PX4 plan flies one run, with the first of them.
        """
        return tuple((k, self._timeline(reps)) for k, reps in self._order(override))

    def timeline_rows(self, override: list[LawName] | None = None) -> list[TimelineRow]:
        """Every segment of every run, with its start on the session's clock.

        Parameters
        ----------
        override : list of str or None
            Laws to fly in place of the plan's (:meth:`kinds`); ``None`` or empty: the
            plan's.
        """
        rows = []
        start = 0.0
        for kind, reps in self._order(override):
            # times within the run summed as _timeline sums them, then offset by the run's
            # start: float addition is monotone, so no row starts before the one above it
            t = self.lead_s
            for r in reps:
                for s in self.segments:
                    rows.append(
                        TimelineRow(
                            s.name or s.kind.value,
                            s.axis or ("all" if s.kind is SegmentKind.MOTOR else "-"),
                            start + t,
                            s.duration_s,
                            _amplitude_text(s),
                            "px4" if self.flies_px4 else str(kind),  # its own laws
                            r + 1,
                        )
                    )
                    t += s.duration_s
                t += self.rest_s
            start += self._timeline(reps).duration_s
        return rows

    def motor_test(self, airframe: Airframe) -> MotorStepTest:
        """The :class:`~vsqp_link.timeline.MotorStepTest` of a bench plan.

        Parameters
        ----------
        airframe : Airframe
            The vehicle on the bench: its motors by name, and the limits each command is
            clipped to.
        """
        names = [m.name for m in airframe.motors]
        current = np.clip(
            np.full(airframe.n_actuators, self.segments[0].command_pprz),
            airframe.u_min,
            airframe.u_max,
        )
        starts, commands = [], []
        t = 0.0
        for _ in range(self.repetitions):
            for s in self.segments:
                if s.kind is not SegmentKind.MOTOR:
                    t += s.duration_s
                    continue
                current = current.copy()
                which = [names.index(m) for m in s.motors] if s.motors else range(len(names))
                for j in which:
                    current[j] = np.clip(s.command_pprz, airframe.u_min[j], airframe.u_max[j])
                starts.append(t)
                commands.append(current)
                t += s.duration_s
        return MotorStepTest(np.array(starts), np.array(commands), t)


def _amplitude_text(s: Segment) -> str:
    if s.kind is SegmentKind.MOTOR:
        return f"{s.command_pprz:g} pprz"
    if s.kind not in EXCITATIONS:
        return "-"
    assert s.axis is not None
    unit = _SI[AXIS_DIMENSION[s.axis]]
    text = f"{s.amplitude:+g} {unit}"
    if unit in ("rad", "rad/s"):  # attitude and rate steps are written in degrees
        text = f"{s.amplitude:+.4g} {unit} ({math.degrees(s.amplitude):+.4g} deg{unit[3:]})"
    if s.kind is SegmentKind.CHIRP:
        text += f", {s.f0_hz:g}-{s.f1_hz:g} Hz"
    return text


# -- parsing ----------------------------------------------------------------------------
MAX_REPETITIONS = 10_000
MAX_SEGMENTS = 100_000
"""The most segments a run of a plan may fly (its segments times its repetitions): a
run's timeline is built in memory, a segment at a time (about 2 kB each)."""

_TOP = {
    "name",
    "description",
    "controllers",
    "order",
    "seed",
    "repetitions",
    "lead",
    "rest",
    "limits",
    "segments",
}
_LIMITS = {
    "max_attitude": ("angle", "max_attitude_rad"),
    "max_rate": ("rate", "max_rate_rad_s"),
    "max_accel": ("acceleration", "max_accel_m_s2"),
    "min_altitude": ("length", "min_altitude_m"),
    "max_time": ("time", "max_time_s"),
}
_SEGMENT_KEYS: dict[SegmentKind, set[str]] = {
    SegmentKind.HOLD: {"duration"},
    SegmentKind.STEP: {"axis", "amplitude", "duration", "saturate"},
    SegmentKind.DOUBLET: {"axis", "amplitude", "duration", "saturate"},
    SegmentKind.RAMP: {"axis", "amplitude", "duration", "saturate"},
    SegmentKind.CHIRP: {"axis", "amplitude", "duration", "f0", "f1", "saturate"},
    SegmentKind.ARM: set(),
    SegmentKind.DISARM: set(),
    SegmentKind.TAKEOFF: {"height", "duration"},
    SegmentKind.LAND: {"duration"},
    SegmentKind.MOTOR: {"command", "duration", "motors"},
}


class _Parser:
    def __init__(self, text: str, source: str, airframe: Airframe | None) -> None:
        self.loc = _Locator(text, source)
        self.source = source
        self.airframe = airframe

    def quantity(
        self, value: Any, dimension: str, table: str | None, index: int, key: str
    ) -> float:
        unit = _EXAMPLE[dimension]
        if isinstance(value, float) and not math.isfinite(value):
            raise self.loc.error(f"expected a finite number, got {value!r}", table, index, key)
        if isinstance(value, bool) or isinstance(value, int | float):
            raise self.loc.error(
                f'missing unit: write it with the number, as {key} = "{value} {unit}"',
                table,
                index,
                key,
            )
        if not isinstance(value, str):
            raise self.loc.error(
                f'expected {_a(dimension)} with its unit, like "1 {unit}", got '
                f"{type(value).__name__}",
                table,
                index,
                key,
            )
        m = _QUANTITY.match(value)
        if not m:
            raise self.loc.error(
                f'expected a number and a unit, like "1 {unit}", got {value!r}',
                table,
                index,
                key,
            )
        number, unit_text = float(m.group(1)), m.group(2)
        if not math.isfinite(number):
            raise self.loc.error(f"expected a finite number, got {value!r}", table, index, key)
        if unit_text not in _UNITS:
            known = ", ".join(u for u, (d, _) in _UNITS.items() if d == dimension)
            raise self.loc.error(
                f"unknown unit {unit_text!r} ({_a(dimension)}: {known})", table, index, key
            )
        got_dimension, scale = _UNITS[unit_text]
        if got_dimension != dimension:
            known = ", ".join(u for u, (d, _) in _UNITS.items() if d == dimension)
            raise self.loc.error(
                f"{unit_text} is a unit of {got_dimension}, expected {_a(dimension)} ({known})",
                table,
                index,
                key,
            )
        if not math.isfinite(number):
            raise self.loc.error("must be finite", table, index, key)
        return number * scale

    def parse(self, data: dict[str, Any]) -> Plan:
        loc = self.loc
        extra = sorted(set(data) - _TOP)
        if extra:
            raise loc.error(
                f"unknown key (expected one of: {', '.join(sorted(_TOP))})", None, 0, extra[0]
            )
        if "name" not in data:
            raise loc.error("missing key 'name' (the sequence's name)")
        name = data["name"]
        if not isinstance(name, str) or not name.strip():
            raise loc.error("expected a non-empty string", None, 0, "name")
        description = data.get("description", "")
        if not isinstance(description, str):
            raise loc.error("expected a string", None, 0, "description")
        repetitions = data.get("repetitions", 1)
        if (
            isinstance(repetitions, bool)
            or not isinstance(repetitions, int)
            or not 1 <= repetitions <= MAX_REPETITIONS
        ):
            raise loc.error(
                f"expected a whole number from 1 to {MAX_REPETITIONS}, got {repetitions!r}",
                None,
                0,
                "repetitions",
            )
        lead = self.quantity(data.get("lead", "1 s"), "time", None, 0, "lead")
        rest = self.quantity(data.get("rest", "1 s"), "time", None, 0, "rest")
        for key, value in (("lead", lead), ("rest", rest)):
            if value < 0:
                raise loc.error(f"must not be negative, got {value:g} s", None, 0, key)
        controllers = data.get("controllers", [])
        if not isinstance(controllers, list) or not all(isinstance(c, str) for c in controllers):
            raise loc.error("expected a list of law names", None, 0, "controllers")
        if "controllers" in data and not controllers:
            raise loc.error(
                "an empty list flies no law (leave the key out to fly every law)",
                None,
                0,
                "controllers",
            )
        choices = list(LAWS)
        for c in controllers:
            if c not in choices:
                raise loc.error(
                    f"unknown control law {c!r} (expected {', '.join(choices)})",
                    None,
                    0,
                    "controllers",
                )
        if len(set(controllers)) != len(controllers):
            dup = next(c for c in controllers if controllers.count(c) > 1)
            raise loc.error(f"{dup!r} is listed twice", None, 0, "controllers")
        order_text = data.get("order", "blocked")
        try:
            order = Order(order_text)
        except ValueError:
            raise loc.error(
                f"unknown order {order_text!r} (expected blocked, interleaved or random)",
                None,
                0,
                "order",
            ) from None
        seed = data.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise loc.error(f"expected a whole number >= 0, got {seed!r}", None, 0, "seed")
        limits = self.limits(data.get("limits", {}))
        raw = data.get("segments")
        if raw is None:
            raise loc.error("no segments: an empty sequence flies nothing ([[segments]])")
        if not isinstance(raw, list) or not all(isinstance(s, dict) for s in raw):
            raise loc.error(
                "segments must be an array of tables ([[segments]])", None, 0, "segments"
            )
        if not raw:
            raise loc.error("no segments: an empty sequence flies nothing ([[segments]])")
        if len(raw) * repetitions > MAX_SEGMENTS:
            raise loc.error(
                f"{len(raw)} segments x {repetitions} repetitions: at most {MAX_SEGMENTS} "
                "segments a run",
                None,
                0,
                "repetitions",
            )
        segments = tuple(self.segment(i, s) for i, s in enumerate(raw))
        seen: set[str] = set()
        for i, s in enumerate(segments):
            if s.name and s.name in seen:
                raise loc.error(f"duplicate segment name {s.name!r}", "segments", i, "name")
            seen.add(s.name)
        motor = [s.kind is SegmentKind.MOTOR for s in segments]
        if any(motor) and not all(
            m or s.kind is SegmentKind.HOLD for m, s in zip(motor, segments, strict=True)
        ):
            i = next(
                i
                for i, s in enumerate(segments)
                if s.kind not in (SegmentKind.MOTOR, SegmentKind.HOLD)
            )
            raise loc.error(
                "a motor test-bench sequence takes only motor and hold segments",
                "segments",
                i,
                "kind",
            )
        if not any(s.duration_s > 0 for s in segments):
            raise loc.error("the segments last no time at all: nothing to fly")
        return Plan(
            name=name,
            segments=segments,
            description=description,
            repetitions=repetitions,
            lead_s=lead,
            rest_s=rest,
            controllers=tuple(controllers),
            order=order,
            seed=seed,
            limits=limits,
            source=self.source,
        )

    def limits(self, raw: Any) -> Limits:
        if not isinstance(raw, dict):
            raise self.loc.error("limits must be a table ([limits])", None, 0, "limits")
        extra = sorted(set(raw) - set(_LIMITS))
        if extra:
            raise self.loc.error(
                f"unknown limit (expected one of: {', '.join(_LIMITS)})", "limits", 0, extra[0]
            )
        values: dict[str, float] = {}
        for key, value in raw.items():
            dimension, attr = _LIMITS[key]
            q = self.quantity(value, dimension, "limits", 0, key)
            if q <= 0 and key != "min_altitude":
                raise self.loc.error(f"must be positive, got {value!r}", "limits", 0, key)
            values[attr] = q
        return Limits(**values)

    def segment(self, i: int, raw: dict[str, Any]) -> Segment:
        loc = self.loc
        if "kind" not in raw:
            raise loc.error(
                f"missing key 'kind' (one of {', '.join(k.value for k in SegmentKind)})",
                "segments",
                i,
            )
        try:
            kind = SegmentKind(raw["kind"])
        except (ValueError, TypeError):
            raise loc.error(
                f"unknown kind {raw['kind']!r} (expected one of "
                f"{', '.join(k.value for k in SegmentKind)})",
                "segments",
                i,
                "kind",
            ) from None
        allowed = _SEGMENT_KEYS[kind] | {"kind", "name"}
        extra = sorted(set(raw) - allowed)
        if extra:
            raise loc.error(
                f"unknown key for a {kind.value} segment (expected: {', '.join(sorted(allowed))})",
                "segments",
                i,
                extra[0],
            )
        name = raw.get("name", "")
        if not isinstance(name, str):
            raise loc.error("expected a string", "segments", i, "name")
        kw: dict[str, Any] = {"kind": kind, "name": name}
        if kind in (SegmentKind.ARM, SegmentKind.DISARM):
            return Segment(**kw)
        for key in sorted(_SEGMENT_KEYS[kind] & {"duration", "axis", "amplitude", "command"}):
            if key not in raw:
                raise loc.error(f"missing key {key!r} for a {kind.value} segment", "segments", i)
        duration = self.quantity(raw["duration"], "time", "segments", i, "duration")
        if duration <= 0:
            raise loc.error(f"must be positive, got {raw['duration']!r}", "segments", i, "duration")
        if self.airframe is not None and duration * self.airframe.control_rate_hz < 1:
            rate = self.airframe.control_rate_hz
            raise loc.error(
                f"{raw['duration']!r} is shorter than one control tick "
                f"({1e3 / rate:g} ms at {rate:g} Hz): the segment would vanish",
                "segments",
                i,
                "duration",
            )
        kw["duration_s"] = duration
        if kind is SegmentKind.TAKEOFF:
            if "height" not in raw:
                raise loc.error("missing key 'height' for a takeoff segment", "segments", i)
            height = self.quantity(raw["height"], "length", "segments", i, "height")
            if not 0 < height <= 100:
                raise loc.error(
                    f"must be above 0 and at most 100 m, got {raw['height']!r}",
                    "segments",
                    i,
                    "height",
                )
            kw["height_m"] = height
            return Segment(**kw)
        if kind is SegmentKind.LAND:
            return Segment(**kw)
        if kind is SegmentKind.MOTOR:
            kw["command_pprz"] = self.quantity(raw["command"], "command", "segments", i, "command")
            motors = raw.get("motors", [])
            if not isinstance(motors, list) or not all(isinstance(m, str) for m in motors):
                raise loc.error("expected a list of motor names", "segments", i, "motors")
            if self.airframe is not None:
                known = [m.name for m in self.airframe.motors]
                for m in motors:
                    if m not in known:
                        raise loc.error(
                            f"unknown motor {m!r} (the airframe has {', '.join(known)})",
                            "segments",
                            i,
                            "motors",
                        )
            kw["motors"] = tuple(motors)
            return Segment(**kw)
        if kind is SegmentKind.HOLD:
            return Segment(**kw)
        axis = raw["axis"]
        if axis not in AXES:
            raise loc.error(
                f"unknown axis {axis!r} (expected one of {', '.join(AXES)})",
                "segments",
                i,
                "axis",
            )
        kw["axis"] = axis
        kw["amplitude"] = self.quantity(
            raw["amplitude"], AXIS_DIMENSION[axis], "segments", i, "amplitude"
        )
        saturate = raw.get("saturate", False)
        if not isinstance(saturate, bool):
            raise loc.error("expected true or false", "segments", i, "saturate")
        kw["saturate"] = saturate
        if kind is SegmentKind.CHIRP:
            for key in ("f0", "f1"):
                if key not in raw:
                    raise loc.error(f"missing key {key!r} for a chirp", "segments", i)
                kw[f"{key}_hz"] = self.quantity(raw[key], "frequency", "segments", i, key)
                if kw[f"{key}_hz"] <= 0:
                    raise loc.error(f"must be positive, got {raw[key]!r}", "segments", i, key)
        limit = AMPLITUDE_LIMIT[AXIS_DIMENSION[axis]]
        if not abs(kw["amplitude"]) <= limit:
            unit = _SI[AXIS_DIMENSION[axis]]
            raise loc.error(
                f"{abs(kw['amplitude']):g} {unit} on {axis} is beyond any test's range "
                f"(at most {limit:.4g} {unit}, saturation tests included)",
                "segments",
                i,
                "amplitude",
            )
        if axis in ("roll", "pitch") and abs(kw["amplitude"]) >= math.radians(60):
            raise loc.error(
                f"{math.degrees(abs(kw['amplitude'])):g} deg of {axis}: the outer loops fly "
                "small angles (below 60 deg)",
                "segments",
                i,
                "amplitude",
            )
        if self.airframe is not None and not saturate and axis in OUTPUTS:
            j = OUTPUTS.index(axis)
            # within the pseudo-inverse's reach it is within any allocation's; only above
            # it is the linear programme (and scipy.optimize's import) needed
            reach = float(self.airframe.authority[j])
            if abs(kw["amplitude"]) > reach * (1 + 1e-9):
                reach = float(self.airframe.capability[j])
            if abs(kw["amplitude"]) > reach * (1 + 1e-9):
                unit = _SI[AXIS_DIMENSION[axis]]
                raise loc.error(
                    f"{abs(kw['amplitude']):g} {unit} on {axis} is beyond what "
                    f"{self.airframe.name} can hold from hover ({reach:.3g} {unit}); lower it, "
                    "or set saturate = true for a saturation test",
                    "segments",
                    i,
                    "amplitude",
                )
        return Segment(**kw)


def parse_plan(text: str, source: str = "<sequence>", airframe: Airframe | None = None) -> Plan:
    """Build a :class:`Plan` from TOML text; errors name ``source``, line and key.

    With ``airframe``, amplitudes are checked against what it can hold.

    Parameters
    ----------
    text : str
        The sequence, as TOML.
    source : str
        Where the text comes from (a file's path), as errors name it.
    airframe : Airframe or None
        The vehicle to check the plan against: inner-loop amplitudes within what it can
        hold from hover (unless ``saturate``), durations of at least one control tick,
        motor names it has; ``None``: none of these checks.
    """
    data = load_toml(text, source, SequenceError)
    return _Parser(text, source, airframe).parse(data)


def load_plan(path: str | Path, airframe: Airframe | None = None) -> Plan:
    path = Path(path)
    return parse_plan(read_text_file(path, "sequence file", SequenceError), str(path), airframe)


def _q(value: float, unit: str) -> str:
    return f'"{value!r} {unit}"'


def plan_to_toml(plan: Plan) -> str:
    """The plan as TOML that :func:`parse_plan` reads back to an equal plan.

    Parameters
    ----------
    plan : Plan
        The plan to write (its ``source`` is not written).
    """
    lines = [f"name = {toml_string(plan.name)}"]
    if plan.description:
        lines.append(f"description = {toml_string(plan.description)}")
    if plan.controllers:
        lines.append(f"controllers = [{', '.join(toml_string(c) for c in plan.controllers)}]")
    lines += [
        f'order = "{plan.order.value}"',
        f"seed = {plan.seed}",
        f"repetitions = {plan.repetitions}",
        f"lead = {_q(plan.lead_s, 's')}",
        f"rest = {_q(plan.rest_s, 's')}",
    ]
    lim = plan.limits
    limit_lines = []
    for key, (dimension, attr) in _LIMITS.items():
        value = getattr(lim, attr)
        if value is not None:
            unit = {
                "angle": "rad",
                "rate": "rad/s",
                "acceleration": "m/s^2",
                "length": "m",
                "time": "s",
            }[dimension]
            limit_lines.append(f"{key} = {_q(value, unit)}")
    for s in plan.segments:
        lines += ["", "[[segments]]", f'kind = "{s.kind.value}"']
        if s.name:
            lines.append(f"name = {toml_string(s.name)}")
        if s.kind in (SegmentKind.ARM, SegmentKind.DISARM):
            continue
        lines.append(f"duration = {_q(s.duration_s, 's')}")
        if s.kind is SegmentKind.TAKEOFF:
            lines.append(f"height = {_q(s.height_m, 'm')}")
        if s.kind is SegmentKind.MOTOR:
            lines.append(f"command = {_q(s.command_pprz, 'pprz')}")
            if s.motors:
                lines.append(f"motors = [{', '.join(toml_string(m) for m in s.motors)}]")
        elif s.kind in EXCITATIONS:
            assert s.axis is not None
            lines += [
                f'axis = "{s.axis}"',
                f"amplitude = {_q(s.amplitude, _SI[AXIS_DIMENSION[s.axis]])}",
            ]
            if s.saturate:
                lines.append("saturate = true")
            if s.kind is SegmentKind.CHIRP:
                lines += [f"f0 = {_q(s.f0_hz, 'Hz')}", f"f1 = {_q(s.f1_hz, 'Hz')}"]
    if limit_lines:
        lines += ["", "[limits]", *limit_lines]
    return "\n".join(lines) + "\n"


# -- the library -------------------------------------------------------------------------
def _builtin(name: str) -> Plan:
    text = (
        resources.files("vsqp_link.data")
        .joinpath(f"sequences/{name}.toml")
        .read_text(encoding="utf-8")
    )
    return parse_plan(text, f"{name} (built-in)")


BUILTIN_NAMES = (
    "yaw-step",
    "roll-step",
    "yaw-step-large",
    "hover",
    "paper",
    "motor-id",
    "yaw-rate-step",
    "px4-yaw-step",
)


class _Library(dict[str, Plan]):
    def __missing__(self, key: str) -> Plan:
        if key not in BUILTIN_NAMES:
            raise KeyError(key)
        plan = _builtin(key)
        self[key] = plan
        return plan

    def all(self) -> list[Plan]:
        return [self[n] for n in BUILTIN_NAMES]


BUILTIN_PLANS = _Library()
"""The built-in sequences by name (``vsqp_link/data/sequences/*.toml``)."""


def builtin_text(name: str) -> str:
    return (
        resources.files("vsqp_link.data")
        .joinpath(f"sequences/{name}.toml")
        .read_text(encoding="utf-8")
    )


def builtin_timeline(name: str) -> Timeline:
    """The timeline one law flies in the built-in sequence ``name`` (its first run).

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_NAMES`.
    """
    return BUILTIN_PLANS[name].runs()[0][1]


def resolve_plan(name_or_path: str, airframe: Airframe | None = None) -> Plan:
    """A built-in sequence by name, or a sequence file by path.

    Parameters
    ----------
    name_or_path : str
        One of :data:`BUILTIN_NAMES`, or the path of a sequence file.
    airframe : Airframe or None
        The vehicle to check the plan against, as :func:`parse_plan` does; ``None``:
        none of those checks.
    """
    if name_or_path in BUILTIN_NAMES:
        plan = BUILTIN_PLANS[name_or_path]
        if airframe is not None:  # check the amplitudes against this airframe
            plan = parse_plan(builtin_text(name_or_path), plan.source, airframe)
        return plan
    path = Path(name_or_path)
    if path.suffix == ".toml" or os.path.exists(path):  # (False, not an error, for any name)
        return load_plan(path, airframe)
    raise SequenceError(
        f"unknown sequence {name_or_path!r}: not a built-in "
        f"({', '.join(BUILTIN_NAMES)}) and no such file"
    )
