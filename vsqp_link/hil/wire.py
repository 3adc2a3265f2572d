"""What crosses the flight-controller interface, at the precision MAVLink carries it.

MAVLink's HIL messages carry single-precision floats: the sensor packet (accelerometer,
gyroscope, attitude, position, velocity), the step reference, and the normalised
actuator controls. :class:`SingleWire` rounds exactly the same values the same way
for an in-process flight controller, so that a loopback run and a lockstep run against
``vsqp-link fc`` see bit-identical inputs: the second differs from the first only by
the transport (docs/protocol.md). Without a wire (``Bridge(wire=None)``) the loop
keeps double precision, as the analysis tests need.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.signals import Reference, SensorPacket

__all__ = ["SingleWire", "single"]


def single(x: np.ndarray) -> np.ndarray:
    """``x`` rounded to the nearest float32, back in float64 (an exact conversion)."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


class SingleWire:
    """The rounding of MAVLink's single-precision fields, for one airframe."""

    def __init__(self, airframe: Airframe) -> None:
        self.airframe = airframe

    def packet(self, packet: SensorPacket) -> SensorPacket:
        """The sensor packet as ``HIL_SENSOR``, ``ATTITUDE_QUATERNION`` and
        ``LOCAL_POSITION_NED`` carry it (the measured motor state is not sent)."""
        return replace(
            packet,
            accel=single(packet.accel),
            gyro=single(packet.gyro),
            attitude=single(packet.attitude),
            position_ned_m=single(packet.position_ned_m),
            velocity_ned_m_s=single(packet.velocity_ned_m_s),
        )

    def reference(self, reference: Reference) -> Reference:
        """The step reference as its ``DEBUG_FLOAT_ARRAY`` carries it."""
        return Reference(
            single(reference.values),
            np.asarray(reference.active, dtype=bool),
            single(reference.outer),
            np.asarray(reference.outer_active, dtype=bool),
        )

    def controls(self, u_pprz: np.ndarray) -> np.ndarray:
        """The normalised controls of ``HIL_ACTUATOR_CONTROLS`` for commands [pprz]."""
        return single(self.airframe.controls_from_pprz(u_pprz))

    def command(self, u_pprz: np.ndarray) -> np.ndarray:
        """Motor commands [pprz] after the round trip through normalised float32 controls."""
        return self.airframe.pprz_from_controls(self.controls(u_pprz))
