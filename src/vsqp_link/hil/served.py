"""The loopback flight controller shown to a ground station (``vsqp-link hil --gcs``
without ``--port``).

The laws run in the bridge's process as in any loopback run; a ground station on the
``--gcs`` link sees the vehicle as it would see ``vsqp-link fc``: its heartbeat, the
telemetry of :class:`~vsqp_link.hil.telemetry.Telemetry` from what the flight
controller is given (the packet's attitude, position and GPS, the gyro's rates), its
parameters (read only: the run's plan and options set the laws), and the mission and
command protocols. It cannot arm, disarm or change the law: the plan does, and a
command to do so is answered ``MAV_RESULT_DENIED``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from vsqp_link.airframe import Airframe
from vsqp_link.control import ControllerConfig, LawName, law_of
from vsqp_link.hil.bridge import FlightController
from vsqp_link.hil.fc_server import PARAMETERS, FcParameters
from vsqp_link.hil.link import Link
from vsqp_link.hil.protocol import (
    ARMED,
    FC_COMPONENT,
    FC_SYSTEM,
    GpsFix,
    law_mode,
    law_modes,
    mavlink,
)
from vsqp_link.hil.telemetry import Mode, Telemetry, VehicleView, throttle
from vsqp_link.signals import ActuatorCommand, Reference, SensorPacket

__all__ = ["ServedFlightController"]


class ServedFlightController:
    """``fc`` (in this process), served on ``link`` as a flight controller."""

    def __init__(
        self,
        fc: FlightController,
        airframe: Airframe,
        link: Link,
        config: ControllerConfig | None = None,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self.fc = fc
        self.answers_in_wire_units = fc.answers_in_wire_units
        self.airframe = airframe
        self.link = link
        self._now = now
        # the vehicle's own identity on the ground-station link (link.mav is ours)
        self.mav = mavlink.MAVLink(None, FC_SYSTEM, FC_COMPONENT)
        self.mav.robust_parsing = True
        self.params = FcParameters(config or ControllerConfig())
        self.telemetry = Telemetry(
            self.mav,
            self._send,
            [Mode(label, mode) for label, mode in law_modes()],
            source=self._view,
        )
        self._last: tuple[SensorPacket, ActuatorCommand] | None = None
        self.kind: LawName | None = None
        self.armed = False
        self._last_beat = -1e9

    def _send(self, msg: Any) -> None:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        self.link.write(buf)

    # -- the FlightController protocol ----------------------------------------------------
    def select(self, kind: LawName) -> None:
        self.fc.select(kind)
        self.kind = law_of(kind).name
        self.params.set("VSQP_LAW", float(law_mode(self.kind)))
        self.armed = True

    def set_armed(self, armed: bool) -> None:
        self.fc.set_armed(armed)
        self.armed = armed

    def maneuver(self, kind: str, height_m: float = 0.0) -> None:
        self.fc.maneuver(kind, height_m)

    def exchange(
        self,
        packet: SensorPacket,
        reference: Reference,
        meanwhile: Callable[[], None] | None = None,
    ) -> ActuatorCommand:
        command = self.fc.exchange(packet, reference, meanwhile)
        self._serve(packet, command)
        return command

    # -- the ground station ---------------------------------------------------------------
    def _custom_mode(self) -> int:
        return law_mode(self.kind) if self.kind is not None else 0

    def _heartbeat(self) -> None:
        now = self._now()
        if now - self._last_beat < 1.0:
            return
        self._last_beat = now
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (ARMED if self.armed else 0)
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self._send(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_GENERIC,
                base,
                self._custom_mode(),
                state,
            )
        )

    def _serve(self, packet: SensorPacket, command: ActuatorCommand) -> None:
        self._heartbeat()
        self._last = (packet, command)
        self.telemetry.tick(packet.time_us, self._custom_mode())
        for msg in self.link.poll(0.0):
            self._handle(msg)

    def _view(self) -> VehicleView | None:
        """What the flight controller knows, at the last packet it answered."""
        if self._last is None:
            return None
        packet, command = self._last
        nav = packet.navigation
        return VehicleView(
            packet.time_us,
            packet.attitude[0],
            packet.gyro[0],
            packet.position_ned_m[0],
            packet.velocity_ned_m_s[0],
            self.armed,
            self._custom_mode(),
            GpsFix.from_navigation(nav) if nav is not None else None,
            landed=not self.armed,
            thrust=throttle(self.airframe, command.u_pprz),
        )

    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, FC_SYSTEM) and tc in (0, FC_COMPONENT)

    def _handle(self, msg: Any) -> None:
        name = msg.get_type()
        for_us = self._for_us(msg)
        if self.telemetry.handle(msg, for_us) or not for_us:
            return
        if name in ("COMMAND_LONG", "COMMAND_INT"):
            refused = (
                mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                mavlink.MAV_CMD_DO_SET_MODE,
            )
            result = (
                mavlink.MAV_RESULT_DENIED
                if msg.command in refused
                else mavlink.MAV_RESULT_UNSUPPORTED
            )
            self._send(
                self.mav.command_ack_encode(
                    msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )
        elif name == "PARAM_REQUEST_LIST":
            for p in PARAMETERS:
                self._send(self.params.message(self.mav, p.name))
        elif name in ("PARAM_REQUEST_READ", "PARAM_SET"):
            pname = self.params.asked_for(msg)
            if pname in self.params.values:
                # a PARAM_SET is answered with the value kept: the run's options hold
                self._send(self.params.message(self.mav, pname))
