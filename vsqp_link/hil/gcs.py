"""Ground-station duties that need no plant: parameters, arming.

Used by ``vsqp-link param get|set|list`` and ``vsqp-link arm|disarm``; the MAVLink
parameter and command protocols as any ground station speaks them, with retries.
"""

from __future__ import annotations

import difflib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vsqp_link.errors import ConfigError, LinkError
from vsqp_link.hil.link import Link
from vsqp_link.hil.protocol import FC_COMPONENT, FC_SYSTEM, mavlink, text

__all__ = ["GroundStation"]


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
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        values: dict[str, float] = {}
        total: int | None = None
        request = self.link.mav.param_request_list_encode(self.fc_system, self.fc_component)

        def take(m: Any) -> bool:
            nonlocal total
            if m.get_type() != "PARAM_VALUE":
                return False
            values[text(m.param_id)] = float(m.param_value)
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
        return float(self._parameter(name, "reading", request).param_value)

    def param_set(self, name: str, value: float) -> float:
        """Set a parameter; return the value the flight controller reports back."""
        request = self.link.mav.param_set_encode(
            self.fc_system,
            self.fc_component,
            _param_id(name),
            float(value),
            mavlink.MAV_PARAM_TYPE_REAL32,
        )
        got = float(self._parameter(name, "setting", request).param_value)
        if np.float32(got) != np.float32(value):
            raise ConfigError(
                f"the flight controller kept {name} = {got:g} (refused {float(value):g})"
            )
        return got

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
