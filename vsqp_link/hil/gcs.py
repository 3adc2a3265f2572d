"""Ground-station duties that need no plant: parameters, arming.

Used by ``vsqp-link param get|set|list`` and ``vsqp-link arm|disarm``; the MAVLink
parameter and command protocols as any ground station speaks them, with retries.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from vsqp_link.errors import ConfigError, LinkError
from vsqp_link.hil.link import Link
from vsqp_link.hil.protocol import FC_COMPONENT, FC_SYSTEM, mavlink

__all__ = ["GroundStation"]


def _name(value: Any) -> str:
    if isinstance(value, bytes):
        value = value.decode(errors="replace")
    return str(value).rstrip("\x00")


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
        self, request: Any, accept: Callable[[Any], bool], what: str, resend_s: float = 0.5
    ) -> list[Any]:
        """Send ``request`` until a reply ``accept`` takes; return the replies taken."""
        start = self._now()
        got: list[Any] = []
        while self._now() - start < self.timeout_s:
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
            f"{self.timeout_s:g} s"
        )

    def param_list(self) -> dict[str, float]:
        """Every parameter, by ``PARAM_REQUEST_LIST``."""
        values: dict[str, float] = {}
        total: int | None = None
        request = self.link.mav.param_request_list_encode(self.fc_system, self.fc_component)

        def take(m: Any) -> bool:
            nonlocal total
            if m.get_type() != "PARAM_VALUE":
                return False
            values[_name(m.param_id)] = float(m.param_value)
            total = m.param_count
            return True

        self._exchange(request, take, "PARAM_REQUEST_LIST")
        # the rest of the list follows the first value
        deadline = self._now() + self.timeout_s
        while total is not None and len(values) < total and self._now() < deadline:
            for m in self.link.poll(0.05):
                take(m)
        if total is not None and len(values) < total:
            raise LinkError(f"got {len(values)} of {total} parameters from {self.link.url}")
        return dict(sorted(values.items()))

    def param_get(self, name: str) -> float:
        """One parameter, by ``PARAM_REQUEST_READ``."""
        request = self.link.mav.param_request_read_encode(
            self.fc_system, self.fc_component, name.encode(), -1
        )
        replies = self._exchange(
            request,
            lambda m: m.get_type() == "PARAM_VALUE" and _name(m.param_id) == name,
            f"reading {name}",
        )
        return float(replies[0].param_value)

    def param_set(self, name: str, value: float) -> float:
        """Set a parameter; return the value the flight controller reports back."""
        request = self.link.mav.param_set_encode(
            self.fc_system,
            self.fc_component,
            name.encode(),
            float(value),
            mavlink.MAV_PARAM_TYPE_REAL32,
        )
        replies = self._exchange(
            request,
            lambda m: m.get_type() == "PARAM_VALUE" and _name(m.param_id) == name,
            f"setting {name}",
        )
        got = float(replies[0].param_value)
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
