"""``vsqp-link watch``: a ground station for any MAVLink vehicle, that only listens.

:class:`Watcher` reads a link (PX4 SITL's telemetry port, ``vsqp-link fc``, a serial
telemetry radio), records every frame (:class:`~vsqp_link.logs.telemetry.
TelemetryRecorder`), and keeps what a status display shows of each vehicle: its
heartbeat (autopilot, type, mode, armed), the last message of each type, the last
``STATUSTEXT`` lines, and the frames it lost (gaps in its sequence numbers). It sends a
ground station's heartbeat once a second (so that a vehicle or router that streams to
the ground stations it knows streams here) and, once per vehicle, asks for its modes'
names (``AVAILABLE_MODES``); nothing else: no command that flies.

Memory is bounded whatever comes in: ``MAX_VEHICLES`` senders are tracked (the rest
are counted), each keeps one message per type and ``STATUS_LINES`` lines of text.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavutil

from vsqp_link.hil.link import Link
from vsqp_link.logs.telemetry import DIALECT, TelemetryRecorder

__all__ = ["MAX_VEHICLES", "Vehicle", "Watcher", "mode_name"]

D = DIALECT
MAX_VEHICLES = 16
STATUS_LINES = 6
STALE_S = 3.0
"""A vehicle not heard of for this long (3 of its heartbeats) is shown as lost."""


@dataclass
class Vehicle:
    """What is known of one sender (system, component)."""

    system: int
    component: int
    heartbeat: Any = None
    last_heard: float = 0.0
    """When its last frame came (monotonic) [s]."""
    last_heartbeat: float | None = None
    frames: int = 0
    lost: int = 0
    """Frames its sequence numbers say never came."""
    last: dict[str, Any] = field(default_factory=dict)
    """The last message of each type."""
    said: deque[tuple[int, str]] = field(default_factory=lambda: deque(maxlen=STATUS_LINES))
    """The last ``STATUSTEXT`` lines (severity, text)."""
    modes: dict[int, str] = field(default_factory=dict)
    """Mode names by custom mode, from its ``AVAILABLE_MODES``."""
    asked_modes: bool = False
    _seq: int | None = None

    @property
    def is_vehicle(self) -> bool:
        """An autopilot's heartbeat: not a ground station's, nor a peripheral's."""
        hb = self.heartbeat
        return (
            hb is not None and hb.type != D.MAV_TYPE_GCS and hb.autopilot != D.MAV_AUTOPILOT_INVALID
        )

    def take(self, msg: Any, now: float) -> None:
        seq = msg.get_seq()
        if self._seq is not None:
            self.lost += (seq - self._seq - 1) % 256
        self._seq = seq
        self.frames += 1
        self.last_heard = now
        name = msg.get_type()
        self.last[name] = msg
        if name == "HEARTBEAT":
            self.heartbeat, self.last_heartbeat = msg, now
        elif name == "STATUSTEXT":
            self.said.append((int(msg.severity), str(msg.text)))
        elif name == "AVAILABLE_MODES":
            self.modes[int(msg.custom_mode)] = str(msg.mode_name)


def mode_name(vehicle: Vehicle) -> str:
    """The vehicle's mode as it names it (``AVAILABLE_MODES``), as its autopilot's
    convention names it (PX4, ArduPilot: pymavlink's tables), or by number."""
    hb = vehicle.heartbeat
    if hb is None:
        return "?"
    current = vehicle.last.get("CURRENT_MODE")
    custom = int(current.custom_mode) if current is not None else int(hb.custom_mode)
    if custom in vehicle.modes:
        return vehicle.modes[custom]
    if hb.autopilot in (D.MAV_AUTOPILOT_PX4, D.MAV_AUTOPILOT_ARDUPILOTMEGA):
        return str(mavutil.mode_string_v10(hb))
    if not hb.base_mode & D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"base mode 0x{hb.base_mode:02x}"
    return f"custom mode {custom}"


class Watcher:
    """Reads ``link``; records to ``recorder`` when given; keeps :attr:`vehicles`.

    ``system``, when given, is the vehicle shown (else the first autopilot heard).
    """

    def __init__(
        self,
        link: Link,
        recorder: TelemetryRecorder | None = None,
        system: int | None = None,
        now: Callable[[], float] = time.monotonic,
        wall_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.link = link
        self.recorder = recorder
        self.system = system
        self._now = now
        self._wall_ns = wall_ns
        self.vehicles: dict[tuple[int, int], Vehicle] = {}
        self.untracked = 0
        """Frames of senders beyond ``MAX_VEHICLES``."""
        self.frames = 0
        self.started = now()
        self._last_beat = -1e9
        self._rate: deque[tuple[float, int]] = deque(maxlen=64)

    # -- reading ----------------------------------------------------------------------------
    def poll(self, timeout_s: float) -> int:
        """Read what comes within ``timeout_s``; return how many frames."""
        now = self._now()
        if now - self._last_beat >= 1.0:
            self._last_beat = now
            self.link.send(
                self.link.mav.heartbeat_encode(
                    D.MAV_TYPE_GCS, D.MAV_AUTOPILOT_INVALID, 0, 0, D.MAV_STATE_ACTIVE
                )
            )
        msgs = self.link.poll(timeout_s)
        stamp = self._wall_ns()
        now = self._now()
        for m in msgs:
            if self.recorder is not None:
                self.recorder.record(stamp, m)
            key = (m.get_srcSystem(), m.get_srcComponent())
            vehicle = self.vehicles.get(key)
            if vehicle is None:
                if len(self.vehicles) >= MAX_VEHICLES:
                    self.untracked += 1
                    continue
                vehicle = self.vehicles[key] = Vehicle(*key)
            if isinstance(m, D.MAVLink_unknown):
                vehicle.frames += 1
                continue
            vehicle.take(m, now)
            if vehicle.is_vehicle and not vehicle.asked_modes:
                vehicle.asked_modes = True
                self._ask_modes(vehicle)
        self.frames += len(msgs)
        self._rate.append((now, self.frames))
        return len(msgs)

    def _ask_modes(self, vehicle: Vehicle) -> None:
        self.link.send(
            self.link.mav.command_long_encode(
                vehicle.system,
                vehicle.component,
                D.MAV_CMD_REQUEST_MESSAGE,
                0,
                D.MAVLINK_MSG_ID_AVAILABLE_MODES,
                0,  # all of them
                0,
                0,
                0,
                0,
                0,
            )
        )

    # -- what is shown -------------------------------------------------------------------------
    def shown(self) -> Vehicle | None:
        """The vehicle shown: ``system``'s autopilot, or the first autopilot heard."""
        candidates = [v for v in self.vehicles.values() if v.is_vehicle]
        if self.system is not None:
            candidates = [v for v in candidates if v.system == self.system]
        return candidates[0] if candidates else None

    def others(self) -> list[Vehicle]:
        """Every other sender tracked (vehicles, ground stations, peripherals)."""
        shown = self.shown()
        return [v for v in self.vehicles.values() if v is not shown]

    def rate_hz(self) -> float:
        """Frames a second over the last few reads."""
        if len(self._rate) < 2:
            return 0.0
        (t0, n0), (t1, n1) = self._rate[0], self._rate[-1]
        return (n1 - n0) / (t1 - t0) if t1 > t0 else 0.0

    def stale(self, vehicle: Vehicle) -> float | None:
        """Seconds since it was heard, when more than ``STALE_S``; else None."""
        age = self._now() - vehicle.last_heard
        return age if age > STALE_S else None
