"""The loopback flight controller: the Python control laws, in-process."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.control import (
    Controller,
    ControllerConfig,
    LawConfig,
    LawName,
    law_of,
)
from vsqp_link.errors import ConfigError
from vsqp_link.signals import ActuatorCommand, Reference, SensorPacket

__all__ = ["LoopbackFlightController"]


class InProcess:
    """What the flight controllers that run in the bridge's process share: commands
    in doubles (the bridge's wire rounds them as MAVLink would), and no takeoff or
    landing of their own."""

    answers_in_wire_units = False

    def maneuver(self, kind: str, height_m: float = 0.0) -> None:
        """Takeoff and land are flown by PX4 (its offboard setpoints), not here."""
        raise ConfigError(f"a {kind} segment flies on PX4 only (hil --port to PX4)")


class LoopbackFlightController(InProcess):
    """Runs :class:`~vsqp_link.control.Controller` in the bridge's process.

    Parameters
    ----------
    airframe : Airframe
    configs : mapping of law names to ControllerConfig, optional
        Settings per law; a law not listed gets the defaults.

    The controller is built on the first packet after :meth:`select`, for as many
    vehicles as the packet carries.
    """

    def __init__(
        self,
        airframe: Airframe,
        configs: Mapping[LawName, ControllerConfig] | None = None,
    ) -> None:
        self.airframe = airframe
        self.configs = dict(configs or {})
        self.kind: LawName | None = None
        self.controller: Controller | None = None
        self.armed = True

    def config_for(self, kind: LawName) -> ControllerConfig:
        kind = law_of(kind).name
        return self.configs.get(kind, ControllerConfig(law=LawConfig(kind=kind)))

    def select(self, kind: LawName) -> None:
        self.kind = law_of(kind).name
        self.controller = None
        self.armed = True

    def set_armed(self, armed: bool) -> None:
        """Disarmed, the motors get their minimum; armed again, the law restarts."""
        if armed and not self.armed:
            self.controller = None
        self.armed = armed

    def exchange(
        self,
        packet: SensorPacket,
        reference: Reference,
        meanwhile: Callable[[], None] | None = None,
    ) -> ActuatorCommand:
        if meanwhile is not None:
            meanwhile()
        batch = packet.accel.shape[0]
        controller = self.controller_for(batch)
        if controller is None:
            u = np.broadcast_to(self.airframe.u_min, (batch, self.airframe.n_actuators))
            return ActuatorCommand(packet.time_us, u.copy(), False, None)
        return controller.update(packet, reference)

    def controller_for(self, batch: int) -> Controller | None:
        """The controller that answers the next packet of ``batch`` vehicles (built on
        the first after :meth:`select` or arming), or None while disarmed: what
        :meth:`exchange` runs, and the bridge's compiled tick runs in its place."""
        if not self.armed:
            return None
        if self.controller is None:
            if self.kind is None:
                raise RuntimeError("select() a control law before the first exchange")
            self.controller = Controller(self.airframe, self.config_for(self.kind), batch)
        return self.controller
