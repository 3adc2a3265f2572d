"""The HIL contract on MAVLink: which messages, which fields, which units.

docs/protocol.md is the description for firmware authors; this module is its code.
Both sides of the link use it: the bridge (:mod:`vsqp_link.hil.mavlink_fc`) and the
flight controller it serves (:mod:`vsqp_link.hil.fc_server`), so the two cannot drift.

Bridge to flight controller, every tick, in this order (the last one triggers the
flight controller's step):

- ``DEBUG_FLOAT_ARRAY`` named ``VSQP_REF``: the step reference, when it changes and
  again at 10 Hz; in lockstep a new reference goes first, alone, and its tick waits
  for the acknowledgement (a lost frame must not lose a step, or shift it);
- ``ATTITUDE_QUATERNION`` and ``LOCAL_POSITION_NED``: the vehicle's true attitude,
  position and velocity in single precision, the state estimate our outer loops use
  (``HIL_STATE_QUATERNION`` carries position and velocity in cm and cm/s only);
- ``HIL_STATE_QUATERNION`` (ground truth) and ``HIL_GPS`` at their own lower rates;
- ``HIL_SENSOR`` (id 0): accelerometer, gyroscope, magnetometer, barometer.

Flight controller to bridge: ``HIL_ACTUATOR_CONTROLS`` answering each ``HIL_SENSOR``
with its ``time_usec``; the armed bit is ``MAV_MODE_FLAG_SAFETY_ARMED`` in ``mode``.
``flags`` is not read (on hardware it is a motor mask, not a lockstep bit).
``NAMED_VALUE_INT`` named ``VSQP_RACK`` answers each ``VSQP_REF`` with its ``array_id``.

Commands: the control law is the custom mode of ``MAV_CMD_DO_SET_MODE`` (1 ANDI,
2 INDI, 3 LL-INDI; selecting a law starts it from hover); arming is
``MAV_CMD_COMPONENT_ARM_DISARM``. Both are acknowledged with ``COMMAND_ACK``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import development as mavlink  # noqa: E402

from vsqp_link.control import LAWS, LawName, law_of  # noqa: E402
from vsqp_link.hil.frames import Frames  # noqa: E402
from vsqp_link.plant.sensors import geodetic  # noqa: E402
from vsqp_link.signals import NavigationSample, Reference  # noqa: E402

__all__ = [
    "ARMED",
    "Dialect",
    "PX4_SENSOR_HZ",
    "PX4_TRUTH_HZ",
    "dialect_of",
    "BRIDGE_COMPONENT",
    "BRIDGE_SYSTEM",
    "FC_COMPONENT",
    "FC_SYSTEM",
    "GPS_EPH_M",
    "GPS_EPV_M",
    "GpsFix",
    "REFERENCE_ACK_NAME",
    "REFERENCE_NAME",
    "LinkBudget",
    "LinkRates",
    "SensorMessages",
    "decode_reference",
    "frame_problem",
    "law_mode",
    "law_modes",
    "decode_reference_ack",
    "reference_ack",
    "link_budget",
    "mavlink",
    "mode_law",
    "text",
]

BRIDGE_SYSTEM, BRIDGE_COMPONENT = 255, mavlink.MAV_COMP_ID_MISSIONPLANNER
"""The bridge speaks as a ground station (system 255)."""
FC_SYSTEM, FC_COMPONENT = 1, mavlink.MAV_COMP_ID_AUTOPILOT1
"""Default system and component of the flight controller."""

REFERENCE_NAME = "VSQP_REF"
"""``DEBUG_FLOAT_ARRAY.name`` of the step reference."""
REFERENCE_ACK_NAME = "VSQP_RACK"
"""``NAMED_VALUE_INT.name`` of the flight controller's acknowledgement of a reference."""


def law_mode(kind: LawName) -> int:
    """The custom mode of a law (``MAV_CMD_DO_SET_MODE`` param 2, ``HEARTBEAT``), as the
    registry (``control.LAWS``) gives it; an unknown law is a one-line ConfigError."""
    return law_of(kind).mode


def law_modes() -> list[tuple[str, int]]:
    """Each law's mode name (as ``AVAILABLE_MODES`` gives it to a ground station) and
    its custom mode, in the registry's order."""
    return [(law.label, law.mode) for law in LAWS.values()]


ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

GPS_EPH_M, GPS_EPV_M = 0.3, 0.4
"""The horizontal and vertical accuracy ``HIL_GPS`` claims (its ``eph``, ``epv``) [m]."""


class Dialect(StrEnum):
    """What the flight controller on the link speaks."""

    AUTO = "auto"
    """Tell from its ``HEARTBEAT``."""
    PX4 = "px4"
    """PX4's simulator contract: PX4 runs its own estimator and controllers, and the
    bridge is its simulator (``SimulatorMavlink``; docs/protocol.md, "PX4")."""
    VSQP = "vsqp"
    """The VSQP protocol: references, their acknowledgements, law selection (a firmware
    that runs our laws, such as ``vsqp-link fc``)."""


PX4_SENSOR_HZ = 250.0
"""The sensor rate PX4 SITL is made for (its simulators step at 4 ms), and the bridge's
tick rate with PX4 unless ``--rate`` says otherwise [Hz]."""
PX4_TRUTH_HZ = 200.0
"""The ``HIL_STATE_QUATERNION`` rate PX4 asks for on connecting (5000 us) [Hz]."""


def dialect_of(heartbeat: mavlink.MAVLink_heartbeat_message) -> Dialect:
    """The dialect of a flight controller by its ``HEARTBEAT``: PX4 by its autopilot
    (``MAV_AUTOPILOT_PX4``), the VSQP protocol for any other."""
    return Dialect.PX4 if heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4 else Dialect.VSQP


def mode_law(custom_mode: int) -> LawName | None:
    """The control law of a custom mode, or None."""
    return next((law.name for law in LAWS.values() if law.mode == custom_mode), None)


@dataclass(frozen=True)
class LinkRates:
    """How often each message goes to the flight controller [Hz].

    ``sensor_hz`` is the tick rate: one ``HIL_SENSOR`` (with the state messages) and
    one ``HIL_ACTUATOR_CONTROLS`` back per tick.
    """

    sensor_hz: float = 500.0
    truth_hz: float = 10.0
    gps_hz: float = 10.0
    reference_hz: float = 10.0
    """The step reference is sent when it changes and repeated at this rate."""
    heartbeat_hz: float = 1.0

    def every(self, rate_hz: float) -> int:
        """Ticks between two messages sent at ``rate_hz``."""
        return max(1, round(self.sensor_hz / rate_hz))


@dataclass(frozen=True)
class GpsFix:
    """A GPS fix as ``HIL_GPS`` and ``GPS_RAW_INT`` carry it (MAVLink's units)."""

    lat_e7: int
    lon_e7: int
    alt_mm: int
    eph_cm: int
    epv_cm: int
    speed_cm_s: int
    """Ground speed; 65535 unknown."""
    cog_cdeg: int
    """Course over ground [cdeg]; 65535 unknown (standing still)."""
    fix_type: int
    satellites: int

    @classmethod
    def from_navigation(cls, nav: NavigationSample, row: int = 0) -> GpsFix:
        """The fix of vehicle ``row`` of a navigation sample: a 3D fix of 12
        satellites, with the accuracy the GPS model has (``GPS_EPH_M``)."""
        vn, ve, _ = nav.gps_velocity_ned_m_s[row].tolist()
        ground_speed = math.hypot(vn, ve)
        cog = math.degrees(math.atan2(ve, vn)) % 360.0
        return cls(
            round(float(nav.latitude_deg[row]) * 1e7),
            round(float(nav.longitude_deg[row]) * 1e7),
            round(float(nav.gps_altitude_m[row]) * 1000),
            round(GPS_EPH_M * 100),
            round(GPS_EPV_M * 100),
            min(round(ground_speed * 100), 65534),
            round(cog * 100) % 36000 if ground_speed > 0.05 else 65535,
            3,
            12,
        )

    @classmethod
    def from_hil_gps(cls, msg: mavlink.MAVLink_hil_gps_message) -> GpsFix:
        return cls(
            msg.lat,
            msg.lon,
            msg.alt,
            msg.eph,
            msg.epv,
            msg.vel,
            msg.cog,
            msg.fix_type,
            msg.satellites_visible,
        )


class SensorMessages:
    """Builds the bridge's messages of one tick from the sensor packet (one vehicle).

    Parameters
    ----------
    mav : MAVLink
    rates : LinkRates
    state_messages : bool
        Send ``ATTITUDE_QUATERNION`` and ``LOCAL_POSITION_NED`` every tick, the state
        estimate of a flight controller that runs our laws (the VSQP protocol); PX4 runs
        its own estimator and reads neither on its simulator link.
    utc_start_us : int
        UTC time [us since 1970] at simulation time 0: ``HIL_GPS.time_usec`` is a UTC
        time (PX4 stores it as the fix's ``time_utc_usec``).
    frames : Frames or None
        The link's frames (``Link.frames``): the messages of every tick are then made
        as :class:`~vsqp_link.hil.frames.Packed` (no pymavlink message object, the same
        frame); None: pymavlink's messages.
    """

    def __init__(
        self,
        mav: mavlink.MAVLink,
        rates: LinkRates,
        state_messages: bool = True,
        utc_start_us: int = 0,
        frames: Frames | None = None,
    ) -> None:
        self.mav = mav

        def hot(name: str) -> Callable[..., Any] | None:
            return None if frames is None else frames.encoder(name)

        self._attitude = hot("ATTITUDE_QUATERNION") or mav.attitude_quaternion_encode
        self._position = hot("LOCAL_POSITION_NED") or mav.local_position_ned_encode
        self._sensor = hot("HIL_SENSOR") or mav.hil_sensor_encode
        self.rates = rates
        self.state_messages = state_messages
        self.utc_start_us = utc_start_us
        self.reference_every = rates.every(rates.reference_hz)
        self._reference_id = 0
        # HIL_STATE_QUATERNION and HIL_GPS: [interval, next due] [us], on the tick due
        # (a 200 Hz interval on 250 Hz ticks goes with four ticks in five)
        self._truth = [1e6 / rates.truth_hz, -math.inf]
        self._gps = [1e6 / rates.gps_hz, -math.inf]

    @property
    def truth_interval_us(self) -> float:
        return self._truth[0]

    @property
    def gps_interval_us(self) -> float:
        return self._gps[0]

    def set_interval(self, message_id: int, interval_us: float) -> bool:
        """Honour ``MAV_CMD_SET_MESSAGE_INTERVAL`` for ``HIL_STATE_QUATERNION`` or
        ``HIL_GPS`` (``interval_us`` > 0; at most one message a tick); False for
        another message or interval (0 "default" and -1 "off" are not taken)."""
        if interval_us <= 0 or not math.isfinite(interval_us):
            return False
        if message_id == mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
            self._truth[0] = float(interval_us)
        elif message_id == mavlink.MAVLINK_MSG_ID_HIL_GPS:
            self._gps[0] = float(interval_us)
        else:
            return False
        return True

    @staticmethod
    def _due(schedule: list[float], time_us: int) -> bool:
        """Whether a message at ``schedule`` = [interval, next due] goes at ``time_us``;
        its next time is one interval on (or from now, after a gap longer than one)."""
        interval, due = schedule
        if time_us + 0.5 < due:  # (half a microsecond: the tick grid's rounding)
            return False
        schedule[1] = due + interval if time_us - due < interval else time_us + interval
        return True

    def reference(self, time_us: int, reference: Reference) -> mavlink.MAVLink_message:
        """``DEBUG_FLOAT_ARRAY`` ``VSQP_REF``: the reference from ``time_us`` on.

        ``data[0:4]`` the demanded ``[a_z, p_dot, q_dot, r_dot]`` (SI), ``data[4]`` the
        mask of what follows the reference (bits 0-3 ``a_z`` ... ``r_dot``, bits 4-9
        the outer-loop axes ``roll, pitch, yaw, p, q, r``), ``data[5:11]`` the
        outer-loop references (attitude [rad], yaw relative to the held heading; rates
        [rad/s]); ``array_id`` numbers the references built here, 1 to 65535 and
        round again: a repeat is the same message, with the same number.
        """
        flags = [*np.asarray(reference.active), *np.asarray(reference.outer_active)]
        mask = sum(1 << i for i, a in enumerate(flags) if a)
        data = [float(v) for v in reference.values] + [float(mask)]
        data += [float(v) for v in reference.outer] + [0.0] * 47
        self._reference_id = self._reference_id % 65535 + 1
        return self.mav.debug_float_array_encode(
            time_us, REFERENCE_NAME.encode(), self._reference_id, data
        )

    def tick(
        self, time_us: int, packet_row: tuple[Sequence[float], ...], navigation: NavigationSample
    ) -> list[mavlink.MAVLink_message]:
        """The messages of the tick at ``time_us``, ``HIL_SENSOR`` last (the lower-rate
        ones on the ticks their intervals fall due).

        ``packet_row`` is ``(accel, gyro, attitude, position, velocity, rates,
        specific_force)`` of one vehicle, as float lists: the IMU's measurements, then
        the ground truth (true body rates and specific force). ``navigation`` holds the
        magnetometer, barometer and GPS of that vehicle (batch of one).
        """
        accel, gyro, q, pos, vel, rates, force = packet_row
        mav = self.mav
        ms = (time_us // 1000) & 0xFFFFFFFF
        out = []
        if self.state_messages:
            out.append(self._attitude(ms, q[0], q[1], q[2], q[3], rates[0], rates[1], rates[2]))
            out.append(self._position(ms, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2]))
        if self._due(self._truth, time_us):
            lat, lon, altitude = (float(x[0]) for x in geodetic(np.asarray([pos])))
            airspeed = min(round(math.sqrt(vel[0] ** 2 + vel[1] ** 2 + vel[2] ** 2) * 100), 65535)
            out.append(
                mav.hil_state_quaternion_encode(
                    time_us,
                    q,
                    rates[0],
                    rates[1],
                    rates[2],
                    round(lat * 1e7),
                    round(lon * 1e7),
                    round(altitude * 1000),
                    _int16(vel[0] * 100),
                    _int16(vel[1] * 100),
                    _int16(vel[2] * 100),
                    airspeed,  # indicated and true airspeed: no wind
                    airspeed,
                    _int16(force[0] / 9.80665 * 1000),
                    _int16(force[1] / 9.80665 * 1000),
                    _int16(force[2] / 9.80665 * 1000),
                )
            )
        nav = navigation
        if self._due(self._gps, time_us):
            fix = GpsFix.from_navigation(nav)
            vn, ve, vd = nav.gps_velocity_ned_m_s[0].tolist()
            out.append(
                mav.hil_gps_encode(
                    self.utc_start_us + time_us,
                    fix.fix_type,
                    fix.lat_e7,
                    fix.lon_e7,
                    fix.alt_mm,
                    fix.eph_cm,
                    fix.epv_cm,
                    fix.speed_cm_s,
                    _int16(vn * 100),
                    _int16(ve * 100),
                    _int16(vd * 100),
                    fix.cog_cdeg,
                    fix.satellites,
                )
            )
        mag = nav.mag_gauss[0].tolist()
        out.append(
            self._sensor(
                time_us,
                accel[0],
                accel[1],
                accel[2],
                gyro[0],
                gyro[1],
                gyro[2],
                mag[0],
                mag[1],
                mag[2],
                float(nav.pressure_hpa[0]),
                0.0,
                float(nav.pressure_altitude_m[0]),
                float(nav.temperature_c[0]),
                0x1FFF,
                0,
            )
        )
        return out


def _int16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


def text(value: str | bytes) -> str:
    """A MAVLink ``char[N]`` field as text: decoded, the zero padding cut."""
    if isinstance(value, bytes):
        value = value.decode(errors="replace")
    return str(value).rstrip("\x00")


# -- what a frame may hold ------------------------------------------------------------
ACCEL_LIMIT_M_S2 = 2000.0
"""|specific force| an IMU sample may claim (about 200 g) [m/s^2]."""
GYRO_LIMIT_RAD_S = 100.0
"""|body rate| (about 5,700 deg/s) [rad/s]."""
POSITION_LIMIT_M = 1e7
VELOCITY_LIMIT_M_S = 1e4
REFERENCE_LIMIT = 1e6
"""|value| of a reference's demand, SI units."""


def _within(limit: float, *values: float) -> bool:
    # (a chained comparison is False for NaN and for +-inf)
    return all(-limit < v < limit for v in values)


# each check written out, comparisons chained: the three of every tick cost the flight
# controller under a microsecond each (a generator would cost three)
_A, _G = ACCEL_LIMIT_M_S2, GYRO_LIMIT_RAD_S
_P, _V = POSITION_LIMIT_M, VELOCITY_LIMIT_M_S


def _sensor_problem(m: Any) -> str | None:
    if not (-_A < m.xacc < _A and -_A < m.yacc < _A and -_A < m.zacc < _A):
        return f"accelerations ({m.xacc}, {m.yacc}, {m.zacc}) m/s^2"
    if not (-_G < m.xgyro < _G and -_G < m.ygyro < _G and -_G < m.zgyro < _G):
        return f"rates ({m.xgyro}, {m.ygyro}, {m.zgyro}) rad/s"
    if not (-1e4 < m.xmag < 1e4 and -1e4 < m.ymag < 1e4 and -1e4 < m.zmag < 1e4):
        return "magnetometer not finite or beyond 1e4 gauss"
    if not (
        0 <= m.abs_pressure < 1e4 and -1e5 < m.pressure_alt < 1e5 and -1e4 < m.temperature < 1e4
    ):
        return f"pressure {m.abs_pressure} hPa, altitude {m.pressure_alt} m, {m.temperature} C"
    return None


def _attitude_problem(m: Any) -> str | None:
    q1, q2, q3, q4 = m.q1, m.q2, m.q3, m.q4
    if not 0.9 < q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4 < 1.1:  # (False for NaN, inf)
        return f"quaternion ({q1}, {q2}, {q3}, {q4}) (not a unit quaternion)"
    if not (-_G < m.rollspeed < _G and -_G < m.pitchspeed < _G and -_G < m.yawspeed < _G):
        return "rates out of range"
    return None


def _position_problem(m: Any) -> str | None:
    if not (-_P < m.x < _P and -_P < m.y < _P and -_P < m.z < _P):
        return f"position ({m.x}, {m.y}, {m.z}) m"
    if not (-_V < m.vx < _V and -_V < m.vy < _V and -_V < m.vz < _V):
        return f"velocity ({m.vx}, {m.vy}, {m.vz}) m/s"
    return None


def _gps_problem(m: Any) -> str | None:
    if not (-90e7 <= m.lat <= 90e7 and -180e7 <= m.lon <= 180e7):
        return f"latitude {m.lat}, longitude {m.lon} (1e-7 deg)"
    return None


def _reference_problem(m: Any) -> str | None:
    if text(m.name) != REFERENCE_NAME:
        return None
    data = list(m.data)
    if not _within(REFERENCE_LIMIT, *data[:4], *data[5:11]):
        return "a demand not finite or beyond 1e6"
    if not (0 <= data[4] < 1024 and data[4] == int(data[4])):
        return f"mask {data[4]} (an integer 0..1023)"
    return None


_NUMERIC_COMMANDS = (
    mavlink.MAV_CMD_DO_SET_MODE,
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
)


def _command_problem(m: Any) -> str | None:
    if m.command in _NUMERIC_COMMANDS and not (-1e9 < m.param1 < 1e9 and -1e9 < m.param2 < 1e9):
        return f"parameters {m.param1}, {m.param2}"
    return None


def _param_problem(m: Any) -> str | None:
    return None if math.isfinite(m.param_value) else f"value {m.param_value}"


_PROBLEMS: dict[int, Any] = {
    mavlink.MAVLINK_MSG_ID_HIL_SENSOR: _sensor_problem,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_problem,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _position_problem,
    mavlink.MAVLINK_MSG_ID_HIL_GPS: _gps_problem,
    mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY: _reference_problem,
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG: _command_problem,
    mavlink.MAVLINK_MSG_ID_COMMAND_INT: _command_problem,
    mavlink.MAVLINK_MSG_ID_PARAM_SET: _param_problem,
}


def frame_problem(msg: mavlink.MAVLink_message) -> str | None:
    """Why ``msg`` must be dropped before its values are used (a non-finite or
    out-of-range field), or None. Covers every message either end of the HIL link
    takes values from; others pass."""
    check = _PROBLEMS.get(msg.get_msgId())
    return None if check is None else check(msg)


def decode_reference(msg: mavlink.MAVLink_debug_float_array_message) -> Reference | None:
    """The step reference of a ``VSQP_REF`` ``DEBUG_FLOAT_ARRAY``, or None for another."""
    if text(msg.name) != REFERENCE_NAME:
        return None
    data = list(msg.data)
    mask = int(data[4])
    return Reference(
        np.array(data[:4], dtype=float),
        np.array([bool(mask >> i & 1) for i in range(4)]),
        np.array(data[5:11], dtype=float),
        np.array([bool(mask >> i & 1) for i in range(4, 10)]),
    )


def reference_ack(
    mav: mavlink.MAVLink, reference: mavlink.MAVLink_debug_float_array_message
) -> mavlink.MAVLink_named_value_int_message:
    """``NAMED_VALUE_INT`` ``VSQP_RACK``: the flight controller holds ``reference``.

    ``value`` is the reference's ``array_id``; ``time_boot_ms`` is from when it applies.
    """
    return mav.named_value_int_encode(
        (int(reference.time_usec) // 1000) & 0xFFFFFFFF,
        REFERENCE_ACK_NAME.encode(),
        int(reference.array_id),
    )


def decode_reference_ack(msg: mavlink.MAVLink_named_value_int_message) -> int | None:
    """The ``array_id`` a ``VSQP_RACK`` acknowledges, or None for another value."""
    return int(msg.value) if text(msg.name) == REFERENCE_ACK_NAME else None


# -- link budget --------------------------------------------------------------------
@dataclass(frozen=True)
class LinkBudget:
    """Bytes per second each direction needs, against what the link carries."""

    to_fc_bytes_s: float
    from_fc_bytes_s: float
    capacity_bytes_s: float | None
    """``baud / 10`` on a serial link; None for a network link (no budget to keep)."""

    @property
    def load(self) -> float:
        """The busier direction's share of the capacity (0 on a network link)."""
        if not self.capacity_bytes_s:
            return 0.0
        return max(self.to_fc_bytes_s, self.from_fc_bytes_s) / self.capacity_bytes_s

    def describe(self) -> str:
        need = (
            f"to the flight controller {self.to_fc_bytes_s / 1000:.1f} kB/s, "
            f"back {self.from_fc_bytes_s / 1000:.1f} kB/s"
        )
        if not self.capacity_bytes_s:
            return f"link budget: {need} (network link)"
        return (
            f"link budget: {need}, of {self.capacity_bytes_s / 1000:.1f} kB/s each way "
            f"({100 * self.load:.0f} %)"
        )


def _frame_len(msg: mavlink.MAVLink_message, signed: bool) -> int:
    mav = mavlink.MAVLink(None, BRIDGE_SYSTEM, BRIDGE_COMPONENT)
    if signed:
        mav.signing.secret_key = bytes(32)
        mav.signing.sign_outgoing = True
    return len(msg.pack(mav))


def link_budget(
    rates: LinkRates,
    n_channels: int,
    baud: int | None,
    signed: bool = False,
    dialect: Dialect = Dialect.VSQP,
) -> LinkBudget:
    """The bytes per second of the HIL traffic at ``rates``, from real frames.

    A hover packet and controls with every used channel non-zero give the frame
    lengths (MAVLink 2 drops trailing zero bytes of a payload). With PX4 there are no
    state messages, references or acknowledgements.
    """
    vsqp = dialect is not Dialect.PX4
    mav = mavlink.MAVLink(None, BRIDGE_SYSTEM, BRIDGE_COMPONENT)
    builder = SensorMessages(
        mav, LinkRates(sensor_hz=1.0, truth_hz=1.0, gps_hz=1.0), state_messages=vsqp
    )
    row = (
        [0.1, -0.1, -9.8],
        [0.01, 0.01, 0.01],
        [1.0, 0.01, 0.01, 0.01],
        [1.0, 1.0, -1.0],
        [0.1, 0.1, 0.1],
        [0.01, 0.01, 0.01],
        [0.1, -0.1, -9.8],
    )
    one = np.ones(1)
    navigation = NavigationSample(
        mag_gauss=np.array([[0.18, 0.01, 0.45]]),
        pressure_hpa=1013.0 * one,
        pressure_altitude_m=1.0 * one,
        temperature_c=15.0 * one,
        latitude_deg=51.99 * one,
        longitude_deg=4.37 * one,
        gps_altitude_m=1.0 * one,
        gps_velocity_ned_m_s=np.array([[0.1, 0.1, 0.1]]),
    )
    msgs = builder.tick(1_000_000, row, navigation)
    size = {type(m).__name__: _frame_len(m, signed) for m in msgs}
    per_tick = sum(
        n for name, n in size.items() if "hil_state" not in name and "hil_gps" not in name
    )
    heartbeat = _frame_len(
        mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0), signed
    )
    truth = size["MAVLink_hil_state_quaternion_message"]
    gps = size["MAVLink_hil_gps_message"]
    ref = Reference(np.array([-9.8, 1.0, 1.0, 1.0]), np.ones(4, dtype=bool))
    reference = _frame_len(builder.reference(1, ref), signed)
    to_fc = (
        per_tick * rates.sensor_hz
        + vsqp * reference * rates.sensor_hz / rates.every(rates.reference_hz)
        + truth * min(rates.truth_hz, rates.sensor_hz)
        + gps * min(rates.gps_hz, rates.sensor_hz)
        + heartbeat * rates.heartbeat_hz
    )
    controls = [0.5] * n_channels + [0.0] * (16 - n_channels)
    actuator = _frame_len(mav.hil_actuator_controls_encode(1, controls, ARMED, 0), signed)
    ack = _frame_len(reference_ack(mav, builder.reference(1, ref)), signed)
    from_fc = (
        actuator * rates.sensor_hz
        + vsqp * ack * rates.sensor_hz / rates.every(rates.reference_hz)
        + heartbeat * rates.heartbeat_hz
    )
    return LinkBudget(to_fc, from_fc, None if baud is None else baud / 10.0)
