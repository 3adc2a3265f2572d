"""Step sequences: what is stepped, how much, when; and the timed schedule they give.

A sequence is a duration and a list of steps on the controlled outputs. A step's
amplitude is relative to the hover demand of its axis (``a_z`` relative to ``-g``,
angular accelerations relative to zero), in the axis' SI unit. While an axis is
stepped the outer loop of that axis is out of the way; the others hold hover.

Files are TOML::

    name = "my-yaw-step"
    duration_s = 4.0

    [[steps]]
    axis = "r_dot"        # a_z, p_dot, q_dot or r_dot
    amplitude = 1.0       # rad/s^2 (m/s^2 for a_z)
    start_s = 1.0
    duration_s = 1.0

(The full sequence language, with repetitions, doublets, abort limits and more, is
a later extension of this format.)
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from vsqp_link.airframe import OUTPUTS
from vsqp_link.errors import SequenceError
from vsqp_link.signals import Reference

__all__ = [
    "BUILTIN_SEQUENCES",
    "Event",
    "EventKind",
    "Schedule",
    "Sequence",
    "Step",
    "load_sequence",
    "parse_sequence",
    "resolve_sequence",
]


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
    """

    axis: str
    amplitude: float
    start_s: float
    duration_s: float

    @property
    def axis_index(self) -> int:
        return OUTPUTS.index(self.axis)

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class Sequence:
    """A named list of steps over a fixed duration; validated when built."""

    name: str
    duration_s: float
    steps: tuple[Step, ...] = ()
    description: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        where = self.source or self.name
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise SequenceError(f"{where}: duration_s must be positive, got {self.duration_s}")
        for i, s in enumerate(self.steps):
            label = f"{where}: steps[{i}]"
            if s.axis not in OUTPUTS:
                raise SequenceError(
                    f"{label}: unknown axis {s.axis!r} (expected one of {', '.join(OUTPUTS)})"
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

    def schedule(self, rate_hz: float, hover_outputs: np.ndarray) -> Schedule:
        return Schedule(self, rate_hz, hover_outputs)


class EventKind(StrEnum):
    STEP_START = "step_start"
    STEP_END = "step_end"


@dataclass(frozen=True)
class Event:
    """A step boundary, at the control tick ``tick`` of the sequence."""

    tick: int
    kind: EventKind
    step_index: int
    step: Step


class Schedule:
    """A sequence turned into control ticks: the reference at each tick, and events.

    The reference is piecewise constant; :meth:`reference` returns the same object
    until it changes, so a caller can tell a change by identity.
    """

    def __init__(self, sequence: Sequence, rate_hz: float, hover_outputs: np.ndarray) -> None:
        self.sequence = sequence
        self.rate_hz = rate_hz
        self.n_ticks = int(round(sequence.duration_s * rate_hz))
        events = []
        for i, s in enumerate(sequence.steps):
            events.append(Event(int(round(s.start_s * rate_hz)), EventKind.STEP_START, i, s))
            events.append(Event(int(round(s.end_s * rate_hz)), EventKind.STEP_END, i, s))
        # at one tick, ends before starts, so that back-to-back steps hand over cleanly
        events.sort(key=lambda e: (e.tick, e.kind is EventKind.STEP_START))
        self.events = tuple(events)
        self._hover = np.asarray(hover_outputs, dtype=float)
        self._segments: list[tuple[int, Reference]] = []
        values = self._hover.copy()
        active = np.zeros(len(OUTPUTS), dtype=bool)
        self._segments.append((0, Reference(values.copy(), active.copy())))
        for e in self.events:
            j = e.step.axis_index
            if e.kind is EventKind.STEP_START:
                values[j] = self._hover[j] + e.step.amplitude
                active[j] = True
            else:
                values[j] = self._hover[j]
                active[j] = False
            ref = Reference(values.copy(), active.copy())
            if self._segments[-1][0] == e.tick:
                self._segments[-1] = (e.tick, ref)
            else:
                self._segments.append((e.tick, ref))
        self._starts = np.array([t for t, _ in self._segments])

    def reference(self, tick: int) -> Reference:
        i = int(np.searchsorted(self._starts, tick, side="right")) - 1
        return self._segments[i][1]


BUILTIN_SEQUENCES: dict[str, Sequence] = {
    s.name: s
    for s in (
        Sequence(
            "yaw-step",
            4.0,
            (Step("r_dot", 1.0, 1.0, 1.0),),
            "Paper section 7, Fig. 6: step in yaw acceleration, zero a_z demanded.",
        ),
        Sequence(
            "roll-step",
            3.0,
            (Step("p_dot", 4.0, 1.0, 0.25),),
            "Paper section 7, Fig. 7: step in roll acceleration (fast motors only).",
        ),
        Sequence(
            "yaw-step-large",
            4.0,
            (Step("r_dot", 2.5, 1.0, 0.5),),
            "A yaw step large enough to saturate the fast motors (paper section 6).",
        ),
        Sequence("hover", 10.0, (), "Hover with no step."),
    )
}


def _get(where: str, data: dict[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
    if key not in data:
        raise SequenceError(f"{where}: missing key '{key}'")
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, kind):
        raise SequenceError(f"{where}: {key} has the wrong type ({type(value).__name__})")
    return value


def parse_sequence(text: str, source: str = "<sequence>") -> Sequence:
    """Build a :class:`Sequence` from TOML text; ``source`` names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SequenceError(f"{source}: invalid TOML: {exc}") from None
    allowed = {"name", "duration_s", "description", "steps"}
    extra = sorted(set(data) - allowed)
    if extra:
        raise SequenceError(f"{source}: unknown key(s) {', '.join(extra)} at the top level")
    steps = []
    raw_steps = data.get("steps", [])
    if not isinstance(raw_steps, list):
        raise SequenceError(f"{source}: steps must be an array of tables ([[steps]])")
    for i, raw in enumerate(raw_steps):
        where = f"{source}: steps[{i}]"
        if not isinstance(raw, dict):
            raise SequenceError(f"{where}: must be a table")
        extra = sorted(set(raw) - {"axis", "amplitude", "start_s", "duration_s"})
        if extra:
            raise SequenceError(f"{where}: unknown key(s) {', '.join(extra)}")
        steps.append(
            Step(
                axis=_get(where, raw, "axis", str),
                amplitude=float(_get(where, raw, "amplitude", (int, float))),
                start_s=float(_get(where, raw, "start_s", (int, float))),
                duration_s=float(_get(where, raw, "duration_s", (int, float))),
            )
        )
    return Sequence(
        name=str(_get(source, data, "name", str)),
        duration_s=float(_get(source, data, "duration_s", (int, float))),
        steps=tuple(steps),
        description=str(data.get("description", "")),
        source=source,
    )


def load_sequence(path: str | Path) -> Sequence:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SequenceError(f"{path}: cannot read sequence file: {exc}") from None
    return parse_sequence(text, source=str(path))


def resolve_sequence(name_or_path: str) -> Sequence:
    """A built-in sequence by name, or a sequence file by path."""
    if name_or_path in BUILTIN_SEQUENCES:
        return BUILTIN_SEQUENCES[name_or_path]
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return load_sequence(path)
    raise SequenceError(
        f"unknown sequence {name_or_path!r}: not a built-in "
        f"({', '.join(BUILTIN_SEQUENCES)}) and no such file"
    )
