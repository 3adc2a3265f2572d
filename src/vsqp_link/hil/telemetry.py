"""The vehicle as a ground station sees it: standard telemetry and the small protocols.

:class:`Telemetry` is what a small autopilot's MAVLink stack does for a ground station
(QGroundControl, MAVProxy, MAVSDK, ``vsqp-link watch``): it streams ``SYS_STATUS``,
``ATTITUDE``, ``ATTITUDE_QUATERNION``, ``GLOBAL_POSITION_INT``, ``LOCAL_POSITION_NED``,
``GPS_RAW_INT``, ``HOME_POSITION``, ``EXTENDED_SYS_STATE``, ``BATTERY_STATUS``,
``VFR_HUD`` and the standard-mode messages (``CURRENT_MODE``,
``AVAILABLE_MODES_MONITOR``) at PX4 v1.16's default rates for a normal link
(``Mavlink::configure_streams_to_default``), changes them on
``MAV_CMD_SET_MESSAGE_INTERVAL``, sends one on ``MAV_CMD_REQUEST_MESSAGE``, answers
``MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES``, and the mission protocol with "no mission"
(``MISSION_COUNT`` 0; an upload is refused, ``MAV_MISSION_UNSUPPORTED``).
``MAV_CMD_REQUEST_PROTOCOL_VERSION`` is left to the flight controller, which answers it
``MAV_RESULT_UNSUPPORTED``: ``PROTOCOL_VERSION`` is in no dialect pymavlink ships, and a
ground station then tells MAVLink 2 by the frames themselves.

It reports what the flight controller knows (:class:`VehicleView`: its own attitude and
position estimate, the rates its gyro measured, its GPS fix), never the plant's truth.
The streams run on the vehicle's clock (the ``time_us`` of each view, as PX4's in
lockstep), so a run faster than real time sends them faster too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.hil.protocol import GpsFix, SensorMessages, mavlink
from vsqp_link.plant.sensors import geodetic

__all__ = ["DEFAULT_RATES_HZ", "Mode", "Telemetry", "VehicleView", "euler", "throttle"]

M = mavlink

DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_CURRENT_MODE: 0.5,
    M.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR: 0.3,
}
"""The streams and their rates [Hz]: PX4 v1.16's for a normal link."""

_ON_REQUEST = (
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    M.MAVLINK_MSG_ID_AVAILABLE_MODES,
)
"""Sent only when asked for (``MAV_CMD_REQUEST_MESSAGE``)."""

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)
"""What ``AUTOPILOT_VERSION`` claims: MAVLink 2, float parameters, the mission and
command protocols with integer positions (an empty mission)."""

# SYS_STATUS: what the flight controller has (the HIL link feeds each) and runs
_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_PREARM_CHECK
)

_UNKNOWN_U16 = 65535
_FTP_NAK, _FTP_UNKNOWN_COMMAND = 129, 7  # MAVLink FTP's opcode and error code


@dataclass(frozen=True)
class Mode:
    """A flight mode as the standard-modes protocol names it (``AVAILABLE_MODES``)."""

    name: str
    custom_mode: int
    standard_mode: int = M.MAV_STANDARD_MODE_NON_STANDARD


Vector = Sequence[float] | np.ndarray
"""Three or four numbers."""


@dataclass
class VehicleView:
    """What the flight controller knows of itself at ``time_us``."""

    time_us: int
    attitude: Vector
    """Its attitude estimate, quaternion ``[w, x, y, z]`` (body FRD to NED)."""
    rates: Vector
    """Body rates its gyro measured [rad/s]."""
    position_ned_m: Vector
    velocity_ned_m_s: Vector
    armed: bool
    custom_mode: int
    gps: GpsFix | None = None
    landed: bool = False
    thrust: float = 0.0
    """Collective command, 0..1 (``VFR_HUD.throttle``)."""


def throttle(airframe: Airframe, u_pprz: np.ndarray) -> float:
    """The mean motor command of vehicle 0 as a fraction of its range, 0..1
    (``VFR_HUD.throttle``)."""
    u = np.asarray(u_pprz)[0]
    return float(np.mean((u - airframe.u_min) / (airframe.u_max - airframe.u_min)))


def euler(q: Vector) -> tuple[float, float, float]:
    """Roll, pitch, yaw [rad] (ZYX) of a quaternion ``[w, x, y, z]``."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


@dataclass
class _Stream:
    interval_us: float
    schedule: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.schedule = [self.interval_us, -math.inf]


class Telemetry:
    """Streams and requests of one vehicle, sent with ``send``.

    Parameters
    ----------
    mav : MAVLink
        Encodes the messages (its system and component are the vehicle's).
    send : callable
        Sends one message.
    modes : sequence of Mode
        The modes the vehicle has, in the order ``AVAILABLE_MODES`` numbers them.
    vehicle_uid : int
        ``AUTOPILOT_VERSION.uid``.
    source : callable, optional
        The vehicle's view now (None before it knows anything): what :meth:`tick` sends
        from when a stream falls due, and a request is answered with. The view is built
        only then, not on every tick.
    """

    def __init__(
        self,
        mav: Any,
        send: Callable[[Any], Any],
        modes: Sequence[Mode],
        vehicle_uid: int = 0,
        software_version: int = 0,
        source: Callable[[], VehicleView | None] | None = None,
    ) -> None:
        self.mav = mav
        self._source = source
        self._next_due = -math.inf
        self._send = send
        self.modes = tuple(modes)
        self.uid = vehicle_uid
        self.software_version = software_version
        self.streams = {mid: _Stream(1e6 / hz) for mid, hz in DEFAULT_RATES_HZ.items()}
        self.view: VehicleView | None = None
        self._home: tuple[float, float, float] | None = None  # lat, lon [deg], alt [m]
        self._home_ned = (0.0, 0.0, 0.0)
        self._modes_seq = 0
        self._last_mode: int | None = None
        self.sent = 0
        self.unsent = 0

    # -- the streams ----------------------------------------------------------------------
    def tick(self, time_us: int, custom_mode: int) -> None:
        """The vehicle's clock reads ``time_us``: send what falls due (its view taken
        from ``source`` only then), and ``CURRENT_MODE`` at once when the mode changed."""
        if time_us + 0.5 < self._next_due and custom_mode == self._last_mode:
            return
        assert self._source is not None, "tick() needs a source of the vehicle's view"
        view = self._source()
        if view is not None:
            self.update(view)

    def update(self, view: VehicleView) -> None:
        """Take the vehicle's view at ``view.time_us``; send what falls due then."""
        self.view = view
        if self._home is None and np.all(np.isfinite(view.position_ned_m)):
            # home where the flight controller first knew its position (PX4 sets it
            # at arming; this vehicle takes off from where it starts)
            self._home_ned = tuple(float(v) for v in view.position_ned_m)  # type: ignore[assignment]
            lat, lon, alt = geodetic(np.asarray([view.position_ned_m], dtype=float))
            self._home = (float(lat[0]), float(lon[0]), float(alt[0]))
        if self._last_mode is not None and view.custom_mode != self._last_mode:
            self._send_message(M.MAVLINK_MSG_ID_CURRENT_MODE)  # at once, as PX4
        self._last_mode = view.custom_mode
        next_due = math.inf
        for mid, stream in self.streams.items():
            if stream.interval_us <= 0:
                continue
            if SensorMessages._due(stream.schedule, view.time_us):
                self._send_message(mid)
            next_due = min(next_due, stream.schedule[1])
        self._next_due = next_due

    def _send_message(self, mid: int) -> None:
        """Send message ``mid`` of the view; one whose values cannot be encoded (a
        non-finite estimate, out of its integer field's range) is not sent, counted in
        :attr:`unsent`."""
        try:
            msg = self._message(mid)
        except (ValueError, OverflowError):
            self.unsent += 1
            return
        self._send(msg)
        self.sent += 1

    def set_interval(self, message_id: int, interval_us: float) -> bool:
        """``MAV_CMD_SET_MESSAGE_INTERVAL``: ``interval_us`` > 0, -1 off, 0 the default;
        False for a message this vehicle does not stream."""
        if message_id not in DEFAULT_RATES_HZ or not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            interval = 1e6 / DEFAULT_RATES_HZ[message_id]
        elif interval_us < 0:
            interval = -1.0
        else:
            interval = float(interval_us)
        self.streams[message_id] = _Stream(interval)
        self._next_due = -math.inf  # (the new stream's first message goes at once)
        return True

    def interval_us(self, message_id: int) -> float:
        """The interval ``MESSAGE_INTERVAL`` reports: -1 not streamed, 0 not known."""
        stream = self.streams.get(message_id)
        if stream is None:
            return 0.0 if message_id in _ON_REQUEST else -1.0
        return stream.interval_us

    # -- requests -------------------------------------------------------------------------
    def handle(self, msg: Any, for_us: bool) -> bool:
        """Answer ``msg`` if it belongs to these protocols (True), else leave it
        (False: the flight controller's own commands, arming and modes)."""
        name: str = msg.get_type()
        if self._source is not None and name in ("COMMAND_LONG", "COMMAND_INT"):
            view = self._source()  # a message asked for is of now
            if view is not None:
                self.view = view
        if name in ("COMMAND_LONG", "COMMAND_INT"):
            if not for_us:
                return False
            return self._command(msg)
        if not for_us:
            return name.startswith("MISSION_")
        if name == "MISSION_REQUEST_LIST":
            self._send(
                self.mav.mission_count_encode(
                    msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type
                )
            )
            return True
        if name in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_INT"):
            result = (
                M.MAV_MISSION_ACCEPTED
                if name == "MISSION_COUNT" and msg.count == 0
                else M.MAV_MISSION_UNSUPPORTED
            )
            self._mission_ack(msg, result)
            return True
        if name == "FILE_TRANSFER_PROTOCOL":
            self._ftp_nak(msg)
            return True
        if name == "MISSION_CLEAR_ALL":
            self._mission_ack(msg, M.MAV_MISSION_ACCEPTED)  # there is none to clear
            return True
        return name.startswith("MISSION_")

    def _ftp_nak(self, msg: Any) -> None:
        """MAVLink FTP: this vehicle has no file system; every request gets a NAK
        (``UnknownCommand``), so a ground station turns to the parameter protocol at
        once instead of waiting out its FTP timeouts."""
        request = bytes(msg.payload)
        seq = int.from_bytes(request[0:2], "little")
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) % 65536).to_bytes(2, "little")
        reply[2] = request[2]  # session
        reply[3] = _FTP_NAK
        reply[4] = 1  # size: the error code
        reply[5] = request[3]  # the request's opcode
        reply[12] = _FTP_UNKNOWN_COMMAND
        self._send(
            self.mav.file_transfer_protocol_encode(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)
            )
        )

    def _mission_ack(self, msg: Any, result: int) -> None:
        kind = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        self._send(
            self.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result, kind)
        )

    def _ack(self, msg: Any, result: int) -> None:
        self._send(
            self.mav.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _command(self, msg: Any) -> bool:
        try:
            return self._answer(msg)
        except (ValueError, OverflowError):  # a parameter no number can be made of
            self._ack(msg, M.MAV_RESULT_DENIED)
            return True

    def _answer(self, msg: Any) -> bool:
        command = msg.command
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = self.set_interval(int(msg.param1), float(msg.param2))
            self._ack(msg, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_UNSUPPORTED)
        elif command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(msg.param1)
            self._ack(msg, M.MAV_RESULT_ACCEPTED)
            self._send(self.mav.message_interval_encode(mid, round(self.interval_us(mid))))
        elif command == M.MAV_CMD_REQUEST_MESSAGE:
            mid = int(msg.param1)
            if mid == M.MAVLINK_MSG_ID_AVAILABLE_MODES:
                index = round(float(msg.param2))
                if not 0 <= index <= len(self.modes):
                    self._ack(msg, M.MAV_RESULT_DENIED)
                    return True
                self._ack(msg, M.MAV_RESULT_ACCEPTED)
                for i in range(1, len(self.modes) + 1) if index == 0 else (index,):
                    self._send(self._available_mode(i))
            elif mid in DEFAULT_RATES_HZ or mid in _ON_REQUEST:
                if self.view is None and mid not in _ON_REQUEST:
                    self._ack(msg, M.MAV_RESULT_TEMPORARILY_REJECTED)  # nothing known yet
                    return True
                self._ack(msg, M.MAV_RESULT_ACCEPTED)
                self._send_message(mid)
            else:
                self._ack(msg, M.MAV_RESULT_UNSUPPORTED)
        elif command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(msg, M.MAV_RESULT_ACCEPTED)
            self._send_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        else:
            return False
        return True

    # -- the messages ---------------------------------------------------------------------
    def _available_mode(self, index: int) -> Any:
        mode = self.modes[index - 1]
        return self.mav.available_modes_encode(
            len(self.modes), index, mode.standard_mode, mode.custom_mode, 0, mode.name.encode()
        )

    def _message(self, mid: int) -> Any:  # noqa: C901  (one branch a message)
        mav = self.mav
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mav.autopilot_version_encode(
                CAPABILITIES,
                self.software_version,
                0,
                0,
                0,
                bytes(8),
                bytes(8),
                bytes(8),
                0,
                0,
                self.uid,
            )
        v = self.view
        assert v is not None
        if self._home is None and mid in (
            M.MAVLINK_MSG_ID_HOME_POSITION,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        ):
            raise ValueError("no home yet: no finite position known")
        ms = (v.time_us // 1000) & 0xFFFFFFFF
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            return mav.sys_status_encode(
                _SENSORS, _SENSORS, _SENSORS, 0, _UNKNOWN_U16, -1, -1, 0, 0, 0, 0, 0, 0
            )
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch, yaw = euler(v.attitude)
            p, q, r = (float(x) for x in v.rates)
            return mav.attitude_encode(ms, roll, pitch, yaw, p, q, r)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            w, x, y, z = (float(c) for c in v.attitude)
            p, q, r = (float(c) for c in v.rates)
            return mav.attitude_quaternion_encode(ms, w, x, y, z, p, q, r, [0.0] * 4)
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            x, y, z = (float(c) for c in v.position_ned_m)
            vx, vy, vz = (float(c) for c in v.velocity_ned_m_s)
            return mav.local_position_ned_encode(ms, x, y, z, vx, vy, vz)
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = geodetic(np.asarray([v.position_ned_m], dtype=float))
            vx, vy, vz = (float(c) for c in v.velocity_ned_m_s)
            relative = -(float(v.position_ned_m[2]) - self._home_ned[2])
            heading = round(math.degrees(euler(v.attitude)[2]) % 360.0 * 100) % 36000
            return mav.global_position_int_encode(
                ms,
                round(float(lat[0]) * 1e7),
                round(float(lon[0]) * 1e7),
                round(float(alt[0]) * 1000),
                round(relative * 1000),
                _int16(vx * 100),
                _int16(vy * 100),
                _int16(vz * 100),
                heading,
            )
        if mid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            g = v.gps
            if g is None:
                return mav.gps_raw_int_encode(
                    v.time_us, M.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, 65535, 65535, 65535, 65535, 255
                )
            return mav.gps_raw_int_encode(
                v.time_us,
                g.fix_type,
                g.lat_e7,
                g.lon_e7,
                g.alt_mm,
                g.eph_cm,
                g.epv_cm,
                g.speed_cm_s,
                g.cog_cdeg,
                g.satellites,
            )
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            assert self._home is not None
            home_lat, home_lon, home_alt = self._home
            x, y, z = self._home_ned
            return mav.home_position_encode(
                round(home_lat * 1e7),
                round(home_lon * 1e7),
                round(home_alt * 1000),
                x,
                y,
                z,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                v.time_us,
            )
        if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            landed = (
                M.MAV_LANDED_STATE_ON_GROUND
                if v.landed or not v.armed
                else M.MAV_LANDED_STATE_IN_AIR
            )
            return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)
        if mid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            # no battery is simulated: every reading says "unknown", as MAVLink spells it
            return mav.battery_status_encode(
                0,
                M.MAV_BATTERY_FUNCTION_ALL,
                M.MAV_BATTERY_TYPE_UNKNOWN,
                32767,
                [_UNKNOWN_U16] * 10,
                -1,
                -1,
                -1,
                -1,
            )
        if mid == M.MAVLINK_MSG_ID_VFR_HUD:
            vn, ve, vd = (float(c) for c in v.velocity_ned_m_s)
            heading = round(math.degrees(euler(v.attitude)[2]) % 360.0) % 360
            speed = math.hypot(vn, ve)
            throttle = max(0, min(100, round(100 * v.thrust)))
            altitude = float(geodetic(np.asarray([v.position_ned_m], dtype=float))[2][0])
            return mav.vfr_hud_encode(speed, speed, heading, throttle, altitude, -vd)
        if mid == M.MAVLINK_MSG_ID_CURRENT_MODE:
            mode = self._mode_of(v.custom_mode)
            standard = mode.standard_mode if mode else M.MAV_STANDARD_MODE_NON_STANDARD
            return mav.current_mode_encode(standard, v.custom_mode, v.custom_mode)
        if mid == M.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR:
            return mav.available_modes_monitor_encode(self._modes_seq)
        raise ValueError(f"message {mid} is not one this vehicle sends")

    def _mode_of(self, custom_mode: int) -> Mode | None:
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)


def _int16(x: float) -> int:
    return max(-32768, min(32767, round(x)))
