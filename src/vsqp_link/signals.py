"""Values that cross the flight-controller interface: sensor packet, reference, command.

Every array has a leading batch dimension ``B`` (one row per simulated vehicle); a
single vehicle is a batch of one. Times are integer microseconds of simulation time,
as on MAVLink.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

__all__ = [
    "OUTER_AXES",
    "ActuatorCommand",
    "ControllerInternals",
    "Marker",
    "MarkerKind",
    "NavigationSample",
    "Reference",
    "SensorPacket",
]


@dataclass(frozen=True)
class NavigationSample:
    """The navigation sensors of a batch of vehicles: what a flight controller's own
    estimator reads (``HIL_SENSOR``'s magnetometer and barometer, ``HIL_GPS``).

    Attributes
    ----------
    mag_gauss : numpy.ndarray, shape (B, 3)
        Magnetometer, FRD body axes [gauss].
    pressure_hpa, pressure_altitude_m, temperature_c : numpy.ndarray, shape (B,)
        Barometer: static pressure [hPa], the altitude it gives (ISA) [m], temperature.
    latitude_deg, longitude_deg, gps_altitude_m : numpy.ndarray, shape (B,)
        GPS fix; altitude above mean sea level [m].
    gps_velocity_ned_m_s : numpy.ndarray, shape (B, 3)
        GPS velocity, NED [m/s].
    """

    mag_gauss: np.ndarray
    pressure_hpa: np.ndarray
    pressure_altitude_m: np.ndarray
    temperature_c: np.ndarray
    latitude_deg: np.ndarray
    longitude_deg: np.ndarray
    gps_altitude_m: np.ndarray
    gps_velocity_ned_m_s: np.ndarray


@dataclass(slots=True)
class SensorPacket:
    """What the plant side sends the flight controller each control tick.

    Attributes
    ----------
    time_us : int
        Simulation time of the sample [us].
    accel : numpy.ndarray, shape (B, 3)
        Accelerometer, specific force in FRD body axes [m/s^2].
    gyro : numpy.ndarray, shape (B, 3)
        Gyroscope, body rates FRD [rad/s].
    attitude : numpy.ndarray, shape (B, 4)
        Ground-truth attitude quaternion ``[w, x, y, z]``, body to NED
        (``HIL_STATE_QUATERNION``); the outer loops use it in place of an estimator.
    position_ned_m : numpy.ndarray, shape (B, 3)
        Ground-truth position, NED [m].
    velocity_ned_m_s : numpy.ndarray, shape (B, 3)
        Ground-truth velocity, NED [m/s].
    motors_pprz : numpy.ndarray, shape (B, n), or None
        Measured motor state (ESC telemetry, an optical probe on a test bench) [pprz].
    rates_rad_s, specific_force_m_s2 : numpy.ndarray, shape (B, 3), or None
        Ground-truth body rates [rad/s] and specific force [m/s^2], FRD: what the IMU
        measures, without its noise and bias (``HIL_STATE_QUATERNION``). None where
        not known (a packet decoded from ``HIL_SENSOR``).
    navigation : NavigationSample or None
        Magnetometer, barometer and GPS, where sampled (for the HIL link).
    """

    time_us: int
    accel: np.ndarray
    gyro: np.ndarray
    attitude: np.ndarray
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    motors_pprz: np.ndarray | None = None
    rates_rad_s: np.ndarray | None = None
    specific_force_m_s2: np.ndarray | None = None
    navigation: NavigationSample | None = None


OUTER_AXES: tuple[str, ...] = ("roll", "pitch", "yaw", "p", "q", "r")
"""Outer-loop reference axes: attitude [rad] (yaw relative to the held heading) and
body rates [rad/s]."""

_NO_OUTER = np.zeros(len(OUTER_AXES))
_NO_OUTER.flags.writeable = False
_NO_OUTER_ACTIVE = np.zeros(len(OUTER_AXES), dtype=bool)
_NO_OUTER_ACTIVE.flags.writeable = False


@dataclass(frozen=True)
class Reference:
    """The step reference the bridge sends with each sensor packet.

    Attributes
    ----------
    values : numpy.ndarray, shape (4,)
        Demanded outputs ``[a_z, p_dot, q_dot, r_dot]`` on the stepped axes (SI).
    active : numpy.ndarray of bool, shape (4,)
        Which outputs follow ``values``; the others are set by the outer loops.
    outer : numpy.ndarray, shape (6,)
        Outer-loop references on :data:`OUTER_AXES` (attitude [rad], rates [rad/s]).
    outer_active : numpy.ndarray of bool, shape (6,)
        Which outer-loop axes follow ``outer`` instead of holding hover.
    """

    values: np.ndarray
    active: np.ndarray
    outer: np.ndarray = field(default_factory=lambda: _NO_OUTER)
    outer_active: np.ndarray = field(default_factory=lambda: _NO_OUTER_ACTIVE)


class ControllerInternals:
    """What a loopback controller computed, for the log (all shape (B, .)), held as the
    one array the control kernel writes, ``packed`` (B, 4 m + 2 n): the six below side
    by side, in this order (the log's controller message has the same order).

    Attributes
    ----------
    y_measured : outputs from the sensors before filtering (accelerometer z and
        differentiated gyro).
    y_used : outputs the law used: filtered (synchronous) or estimated (complementary).
    y_desired : inner-loop demand ``y_d`` (ANDI) or ``nu`` (INDI, LL-INDI).
    pseudo_control : ANDI's ``v = eps_y (y_d - y)`` [output unit/s]; INDI's ``nu - y``.
    du : actuator increment [pprz].
    u_model : the actuator state the controller believes [pprz].
    """

    __slots__ = ("packed", "m")

    def __init__(self, packed: np.ndarray, m: int) -> None:
        self.packed = packed
        self.m = m

    @property
    def y_measured(self) -> np.ndarray:
        return self.packed[:, : self.m]

    @property
    def y_used(self) -> np.ndarray:
        return self.packed[:, self.m : 2 * self.m]

    @property
    def y_desired(self) -> np.ndarray:
        return self.packed[:, 2 * self.m : 3 * self.m]

    @property
    def pseudo_control(self) -> np.ndarray:
        return self.packed[:, 3 * self.m : 4 * self.m]

    @property
    def du(self) -> np.ndarray:
        n = (self.packed.shape[1] - 4 * self.m) // 2
        return self.packed[:, 4 * self.m : 4 * self.m + n]

    @property
    def u_model(self) -> np.ndarray:
        n = (self.packed.shape[1] - 4 * self.m) // 2
        return self.packed[:, 4 * self.m + n :]


@dataclass(slots=True)
class ActuatorCommand:
    """What the flight controller sends back: one command per motor.

    Attributes
    ----------
    time_us : int
        Time of the sensor packet this answers [us].
    u_pprz : numpy.ndarray, shape (B, n)
        Actuator commands [pprz], inside the airframe's limits.
    armed : bool
    internals : ControllerInternals or None
        Present for in-process controllers; a MAVLink flight controller has none.
    """

    time_us: int
    u_pprz: np.ndarray
    armed: bool = True
    internals: ControllerInternals | None = None


class MarkerKind(StrEnum):
    """What a marker marks (the ``kind`` of the log's ``/vsqp/markers``)."""

    RUN_START = "run_start"
    RUN_END = "run_end"
    STEP_START = "step_start"
    """A step of an output or a body rate (the step analysis reads these)."""
    STEP_END = "step_end"
    SEGMENT_START = "segment_start"
    """A doublet, a ramp, a chirp or an attitude step (its shape in the note)."""
    SEGMENT_END = "segment_end"
    ARM = "arm"
    DISARM = "disarm"
    TAKEOFF = "takeoff"
    """PX4's (offboard), as LAND."""
    LAND = "land"
    ABORT = "abort"
    """A limit was breached (the cause in the note)."""


@dataclass(frozen=True)
class Marker:
    """A point of interest in a run: run start/end, step start/end.

    Attributes
    ----------
    time_us : int
    kind : MarkerKind
    controller, sequence : str
    run_index : int
        Which run of the log (controllers fly one after another).
    reference : Reference
        The reference in force from this marker on.
    axis : str or None
        Stepped output (step markers).
    amplitude : float or None
        Step amplitude relative to hover, SI unit of the axis (step markers).
    step_index : int or None
    note : str
        Free text: the repetition and segment name of a step, the shape of a segment,
        the cause of an abort, ``interrupted`` or ``aborted`` on a run's end.
    ticks, ticks_at_limit : int or None
        On a step's end: the control ticks of the step, and those in which some actuator
        command sat at a limit (``logs analyze`` reports the share without decoding the
        commands). None elsewhere, and for a batch of vehicles.
    """

    time_us: int
    kind: MarkerKind
    controller: str
    sequence: str
    run_index: int
    reference: Reference
    axis: str | None = None
    amplitude: float | None = None
    step_index: int | None = None
    note: str = ""
    ticks: int | None = None
    ticks_at_limit: int | None = None
