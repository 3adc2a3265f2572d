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

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.kernels import argument, compiled
from vsqp_link.signals import Reference, SensorPacket

if TYPE_CHECKING:
    from vsqp_link import _wire
else:
    _wire = compiled("vsqp_link._wire")

__all__ = ["SingleWire", "single"]


def single(x: np.ndarray) -> np.ndarray:
    """``x`` rounded to the nearest float32, back in float64 (an exact conversion)."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


class SingleWire:
    """The rounding of MAVLink's single-precision fields, for one airframe."""

    def __init__(self, airframe: Airframe) -> None:
        self.airframe = airframe
        # Airframe.controls_from_pprz and pprz_from_controls on the used channels, with
        # the same arithmetic (so the same bits) as the MAVLink path
        c_min, scale = airframe._control_map
        self._c_min, self._scale, self._u_min = map(argument, (c_min, scale, airframe.u_min))
        self._rounded, self._round_command = _wire.rounded, _wire.round_command

    @property
    def constants(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c_min, scale, u_min)`` (n,) each: the commands' map to normalised controls,
        as the compiled rounding takes it."""
        return self._c_min, self._scale, self._u_min

    def packet(self, packet: SensorPacket, into: SensorPacket | None = None) -> SensorPacket:
        """The sensor packet as ``HIL_SENSOR``, ``ATTITUDE_QUATERNION`` and
        ``LOCAL_POSITION_NED`` carry it (the measured motor state is not sent; the
        ground truth of ``HIL_STATE_QUATERNION`` and the navigation sensors are kept as
        they are: no law reads them).

        ``into``: a packet of :meth:`packet_for` to write it into (the loop's way, no
        array made); else a new packet.
        """
        sent = _carried(packet)
        arrays = None if into is None else _carried(into)
        try:
            accel, gyro, attitude, position, velocity = self._rounded(sent, arrays)
        except ValueError:  # not contiguous float64 (the IMU's own arrays always are)
            sent = tuple(np.ascontiguousarray(a, dtype=float) for a in sent)
            accel, gyro, attitude, position, velocity = self._rounded(sent, arrays)
        if into is None:
            return _carrying(packet, (accel, gyro, attitude, position, velocity))
        into.time_us = packet.time_us
        into.motors_pprz = packet.motors_pprz
        into.rates_rad_s = packet.rates_rad_s
        into.specific_force_m_s2 = packet.specific_force_m_s2
        into.navigation = packet.navigation
        return into

    @staticmethod
    def packet_for(packet: SensorPacket) -> SensorPacket:
        """A packet that :meth:`packet` can write ``packet``'s rounding into, its arrays
        of the same shapes (made once a run), and ``packet``'s own for what the wire
        does not round (as :meth:`packet` gives them)."""
        return _carrying(packet, tuple(np.empty(a.shape) for a in _carried(packet)))

    def reference(self, reference: Reference) -> Reference:
        """The step reference as its ``DEBUG_FLOAT_ARRAY`` carries it."""
        return Reference(
            single(reference.values),
            np.asarray(reference.active, dtype=bool),
            single(reference.outer),
            np.asarray(reference.outer_active, dtype=bool),
        )

    def controls(self, u_pprz: np.ndarray) -> np.ndarray:
        """The normalised controls of ``HIL_ACTUATOR_CONTROLS`` for commands [pprz],
        shape (B, 16) (channels no motor uses are 0)."""
        return single(self.airframe.controls_from_pprz(u_pprz))

    def command(self, u_pprz: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Motor commands [pprz] after the round trip through normalised float32 controls
        (``c_min + (u - u_min) / scale`` in single precision, and back); into ``out``
        (contiguous float64 of ``u_pprz``'s shape) when given."""
        if out is None:
            out = np.empty(np.shape(u_pprz))
        try:  # (the kernel checks the arrays)
            self._round_command(u_pprz, self._c_min, self._scale, self._u_min, out)
        except (ValueError, TypeError):  # commands of other layouts (or not an array)
            u = np.ascontiguousarray(u_pprz, dtype=float)
            self._round_command(u, self._c_min, self._scale, self._u_min, out)
        return out


def _carrying(packet: SensorPacket, arrays: tuple[np.ndarray, ...]) -> SensorPacket:
    """``packet`` with ``arrays`` in place of those :func:`_carried` gives, the rest its
    own."""
    accel, gyro, attitude, position, velocity = arrays
    return dataclasses.replace(
        packet,
        accel=accel,
        gyro=gyro,
        attitude=attitude,
        position_ned_m=position,
        velocity_ned_m_s=velocity,
    )


def _carried(packet: SensorPacket) -> tuple[np.ndarray, ...]:
    """The packet's arrays the wire rounds (the IMU sample, attitude, position and
    velocity), in the order :meth:`SingleWire.packet` takes them."""
    return (
        packet.accel,
        packet.gyro,
        packet.attitude,
        packet.position_ned_m,
        packet.velocity_ned_m_s,
    )
