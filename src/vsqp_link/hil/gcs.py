"""Ground-station duties that need no plant: parameters, arming.

Used by ``vsqp-link param get|set|list`` and ``vsqp-link arm|disarm``; the MAVLink
parameter and command protocols as any ground station speaks them, with retries.
"""

from __future__ import annotations

import difflib
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vsqp_link.errors import ConfigError, LinkError
from vsqp_link.hil.link import Link
from vsqp_link.hil.protocol import FC_COMPONENT, FC_SYSTEM, mavlink, text

__all__ = ["GroundStation", "LoadReport", "param_value"]

_INTEGER_TYPES = {1: "B", 2: "b", 3: "H", 4: "h", 5: "I", 6: "i"}
"""MAV_PARAM_TYPE UINT8 .. INT32 as ``struct`` formats."""


def param_value(value: float, kind: int) -> float:
    """A ``PARAM_VALUE``'s number: an integer type's bytes are those of the integer
    in the float's four (MAVLink's byte-wise encoding, PX4's
    ``MavlinkParametersManager::send_param``); a float is itself."""
    fmt = _INTEGER_TYPES.get(int(kind))
    if fmt is None:
        return float(value)
    raw = struct.pack("<f", value)
    return float(struct.unpack("<" + fmt, raw[: struct.calcsize(fmt)])[0])


def wire_value(value: float, kind: int) -> float:
    """``value`` as ``PARAM_SET`` carries it (:func:`param_value`'s inverse)."""
    fmt = _INTEGER_TYPES.get(int(kind))
    if fmt is None:
        return float(value)
    raw = struct.pack("<" + fmt, int(round(value))).ljust(4, b"\0")
    return float(struct.unpack("<f", raw)[0])


def _same(a: float, b: float, kind: int) -> bool:
    if int(kind) in _INTEGER_TYPES:
        return int(round(a)) == int(round(b))
    return bool(np.float32(a) == np.float32(b))


_TYPE_NAMES = {1: "UINT8", 2: "INT8", 3: "UINT16", 4: "INT16", 5: "UINT32", 6: "INT32", 9: "REAL32"}


@dataclass
class LoadReport:
    """What :meth:`GroundStation.load` found, by parameter name."""

    taken: list[str] = field(default_factory=list)
    """Set, and read back equal."""
    refused: dict[str, str] = field(default_factory=dict)
    """Known to the flight controller, not taken: why, in words."""
    unknown: list[str] = field(default_factory=list)
    """Not parameters of the flight controller (with a close name, where one is)."""
    hints: dict[str, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.refused and not self.unknown

    def as_json(self) -> dict[str, object]:
        return {
            "taken": self.taken,
            "refused": self.refused,
            "unknown": self.unknown,
            "did_you_mean": self.hints,
        }


def _param_id(name: str) -> bytes:
    """``name`` as MAVLink's ``param_id`` carries it: at most 16 ASCII characters."""
    try:
        data = name.encode("ascii")
    except UnicodeEncodeError:
        raise ConfigError(f"parameter name {name!r}: MAVLink's param_id is ASCII") from None
    if not 0 < len(data) <= 16:
        raise ConfigError(
            f"parameter name {name!r} has {len(data)} characters; MAVLink's param_id holds 1 to 16"
        )
    return data


class GroundStation:
    """Parameters and arming of the flight controller at ``fc_system``."""

    def __init__(
        self,
        link: Link,
        fc_system: int = FC_SYSTEM,
        fc_component: int = FC_COMPONENT,
        timeout_s: float = 5.0,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self.link = link
        self.fc_system, self.fc_component = fc_system, fc_component
        self.timeout_s = timeout_s
        self._now = now

    def _heartbeat(self) -> None:
        self.link.send(
            self.link.mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
        )

    def _exchange(
        self,
        request: Any,
        accept: Callable[[Any], bool],
        what: str,
        resend_s: float = 0.5,
        timeout_s: float | None = None,
    ) -> list[Any]:
        """Send ``request`` until a reply ``accept`` takes; return the replies taken."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        start = self._now()
        got: list[Any] = []
        while self._now() - start < timeout_s:
            self._heartbeat()
            self.link.send(request)
            sent = self._now()
            while self._now() - sent < resend_s:
                for m in self.link.poll(0.05):
                    if accept(m):
                        got.append(m)
                if got:
                    return got
        raise LinkError(
            f"no answer to {what} from the flight controller on {self.link.url} within "
            f"{timeout_s:g} s"
        )

    def _parameter(self, name: str, what: str, request: Any) -> Any:
        """The ``PARAM_VALUE`` of ``name`` that answers ``request``.

        The parameter protocol has no answer for a name the flight controller does not
        know: when none comes, its list tells an unknown name from a silent link.
        """
        try:
            return self._exchange(
                request,
                lambda m: m.get_type() == "PARAM_VALUE" and text(m.param_id) == name,
                f"{what} {name}",
            )[0]
        except LinkError as silent:
            try:
                known = self.param_list(timeout_s=min(1.0, self.timeout_s))
            except LinkError:
                raise silent from None
            if name in known:
                raise
        close = difflib.get_close_matches(name, known, n=1)
        hint = (
            f"; did you mean {close[0]}?"
            if close
            else f" (`vsqp-link param list` shows its {len(known)})"
        )
        raise ConfigError(f"the flight controller has no parameter {name}{hint}")

    def param_list(self, timeout_s: float | None = None) -> dict[str, float]:
        """Every parameter, by ``PARAM_REQUEST_LIST`` (``timeout_s``: for the first
        value, and again for the rest; the ground station's by default)."""
        return {name: value for name, (value, _) in self.param_table(timeout_s).items()}

    def param_table(self, timeout_s: float | None = None) -> dict[str, tuple[float, int]]:
        """Every parameter and its ``MAV_PARAM_TYPE``, by ``PARAM_REQUEST_LIST``."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        values: dict[str, tuple[float, int]] = {}
        total: int | None = None
        request = self.link.mav.param_request_list_encode(self.fc_system, self.fc_component)

        def take(m: Any) -> bool:
            nonlocal total
            if m.get_type() != "PARAM_VALUE":
                return False
            kind = int(m.param_type)
            values[text(m.param_id)] = (param_value(m.param_value, kind), kind)
            total = m.param_count
            return True

        self._exchange(request, take, "PARAM_REQUEST_LIST", timeout_s=timeout_s)
        # the rest of the list follows the first value
        deadline = self._now() + timeout_s
        while total is not None and len(values) < total and self._now() < deadline:
            for m in self.link.poll(0.05):
                take(m)
        if total is not None and len(values) < total:
            raise LinkError(f"got {len(values)} of {total} parameters from {self.link.url}")
        return dict(sorted(values.items()))

    def param_get(self, name: str) -> float:
        """One parameter, by ``PARAM_REQUEST_READ``."""
        request = self.link.mav.param_request_read_encode(
            self.fc_system, self.fc_component, _param_id(name), -1
        )
        m = self._parameter(name, "reading", request)
        return param_value(m.param_value, m.param_type)

    def param_set(self, name: str, value: float, kind: int | None = None) -> float:
        """Set a parameter; return the value the flight controller reports back.

        ``kind`` is its ``MAV_PARAM_TYPE`` (the flight controller's, read first, when
        not given: PX4 ignores a ``PARAM_SET`` of another type)."""
        if kind is None:
            m = self._parameter(
                name,
                "reading",
                self.link.mav.param_request_read_encode(
                    self.fc_system, self.fc_component, _param_id(name), -1
                ),
            )
            kind = int(m.param_type)
        request = self.link.mav.param_set_encode(
            self.fc_system, self.fc_component, _param_id(name), wire_value(value, kind), kind
        )
        m = self._parameter(name, "setting", request)
        got = param_value(m.param_value, m.param_type)
        if not _same(got, value, kind):
            raise ConfigError(
                f"the flight controller kept {name} = {got:g} (refused {float(value):g})"
            )
        return got

    def load(
        self,
        params: Sequence[tuple[str, float, int]],
        progress: Callable[[int, int], None] | None = None,
    ) -> LoadReport:
        """Upload ``(name, value, MAV_PARAM_TYPE)`` triples and read each back.

        The flight controller's list says which names it knows and their types
        (PX4 answers no ``PARAM_SET`` of an unknown name, or of a known one with another
        type). Each known one is set (its echo awaited, with retries), then read back
        with ``PARAM_REQUEST_READ``; one whose type differs, or that reads back another
        value, is refused. ``progress`` is called with (done, total) after each.
        """
        table = self.param_table()
        report = LoadReport()
        known = list(table)
        for name, _, _ in params:
            if name not in table:
                report.unknown.append(name)
                close = difflib.get_close_matches(name, known, n=1)
                if close:
                    report.hints[name] = close[0]
        todo = [(n, v, k) for n, v, k in params if n in table]
        for done, (name, value, kind) in enumerate(todo, 1):
            theirs = table[name][1]
            if int(kind) != theirs:
                report.refused[name] = (
                    f"type {_TYPE_NAMES.get(int(kind), kind)} in the file, "
                    f"{_TYPE_NAMES.get(theirs, theirs)} on the flight controller"
                )
            else:
                try:
                    self.param_set(name, value, theirs)
                except ConfigError as e:
                    report.refused[name] = str(e).removeprefix("the flight controller ")
                except LinkError:
                    report.refused[name] = "no answer to setting it"
            if progress is not None:
                progress(done, 2 * len(todo))
        for done, (name, value, _kind) in enumerate(todo, len(todo) + 1):
            if name not in report.refused:
                try:
                    back = self.param_get(name)
                except (ConfigError, LinkError):
                    report.refused[name] = "no answer to reading it back"
                else:
                    if _same(back, value, table[name][1]):
                        report.taken.append(name)
                    else:
                        report.refused[name] = f"reads back {back:g}, not {value:g}"
            if progress is not None:
                progress(done, 2 * len(todo))
        return report

    def arm(self, armed: bool = True) -> None:
        """Arm or disarm (``MAV_CMD_COMPONENT_ARM_DISARM``), acknowledged."""
        request = self.link.mav.command_long_encode(
            self.fc_system,
            self.fc_component,
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            0,
            1.0 if armed else 0.0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        what = "arming" if armed else "disarming"
        acks = self._exchange(
            request,
            lambda m: (
                m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
            ),
            what,
        )
        if acks[0].result != mavlink.MAV_RESULT_ACCEPTED:
            entry = mavlink.enums["MAV_RESULT"].get(acks[0].result)
            raise LinkError(
                f"the flight controller refused {what}: {entry.name if entry else acks[0].result}"
            )
