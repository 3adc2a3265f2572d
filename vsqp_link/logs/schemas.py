"""JSON Schemas of the log's channels (message encoding ``json``).

Foxglove's own schemas are used where one fits (``foxglove.Log`` for events,
``foxglove.PoseInFrame`` for the vehicle pose, ``foxglove.LocationFix`` for the GPS
fixes, which the Map panel shows); the rest are vsqp-link's, with the unit of every
field in its description. Vectors are arrays in the order the description
gives; output vectors are ``[a_z, p_dot, q_dot, r_dot]``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SCHEMAS", "TOPICS"]

_TIME = {
    "type": "object",
    "title": "time",
    "description": "Simulation time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}


def _vec(description: str, n: int | None = None) -> dict[str, Any]:
    v: dict[str, Any] = {"type": "array", "items": {"type": "number"}, "description": description}
    if n is not None:
        v["minItems"] = v["maxItems"] = n
    return v


_OUT = "[a_z m/s^2, p_dot rad/s^2, q_dot rad/s^2, r_dot rad/s^2]"


def _enum(title: str, names: list[str], description: str | None = None) -> dict[str, Any]:
    """An integer enum as Foxglove's JSON schemas write it: ``oneOf`` titled constants."""
    e: dict[str, Any] = {"title": title}
    if description is not None:
        e["description"] = description
    e["oneOf"] = [{"title": name, "const": i} for i, name in enumerate(names)]
    return e


def _schema(title: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": {"timestamp": _TIME, **properties},
    }


SCHEMAS: dict[str, dict[str, Any]] = {
    "vsqp_link.Truth": _schema(
        "vsqp_link.Truth",
        "Ground truth of the simulated vehicle at the control tick (NED world, FRD body)",
        {
            "position_ned_m": _vec("Position north, east, down [m]", 3),
            "velocity_ned_m_s": _vec("Velocity north, east, down [m/s]", 3),
            "attitude": {
                "type": "object",
                "description": "Quaternion body to NED (Hamilton)",
                "properties": {k: {"type": "number"} for k in "wxyz"},
            },
            "rates_rad_s": _vec("Body rates p, q, r [rad/s]", 3),
            "specific_force_m_s2": _vec("Body specific force x, y, z [m/s^2]", 3),
            "angular_accel_rad_s2": _vec("Body angular acceleration [rad/s^2]", 3),
            "outputs": {
                "type": "object",
                "description": "Controlled outputs: a_z [m/s^2, positive down], "
                "p_dot, q_dot, r_dot [rad/s^2]",
                "properties": {k: {"type": "number"} for k in ("a_z", "p_dot", "q_dot", "r_dot")},
            },
            "motors_pprz": _vec("Motor states, airframe order [pprz]"),
            "on_ground": {"type": "boolean"},
        },
    ),
    "vsqp_link.Imu": _schema(
        "vsqp_link.Imu",
        "IMU sample sent to the flight controller",
        {
            "accel_m_s2": _vec("Accelerometer, body specific force x, y, z [m/s^2]", 3),
            "gyro_rad_s": _vec("Gyroscope, body rates p, q, r [rad/s]", 3),
        },
    ),
    "vsqp_link.Navigation": _schema(
        "vsqp_link.Navigation",
        "Magnetometer, barometer and GPS sent to the flight controller (HIL runs)",
        {
            "mag_gauss": _vec("Magnetometer, body x, y, z [gauss]", 3),
            "pressure_hpa": {"type": "number", "description": "Static pressure [hPa]"},
            "pressure_altitude_m": {
                "type": "number",
                "description": "Barometric altitude above mean sea level (ISA) [m]",
            },
            "temperature_c": {"type": "number", "description": "Temperature [degC]"},
            "gps": {
                "type": "object",
                "description": "GPS fix (sent at the GPS rate; sampled every tick)",
                "properties": {
                    "latitude_deg": {"type": "number"},
                    "longitude_deg": {"type": "number"},
                    "altitude_m": {
                        "type": "number",
                        "description": "Above mean sea level [m]",
                    },
                    "velocity_ned_m_s": _vec("Velocity north, east, down [m/s]", 3),
                },
            },
        },
    ),
    "vsqp_link.Actuators": _schema(
        "vsqp_link.Actuators",
        "Actuator commands received from the flight controller, and the motor state measured",
        {
            "command_pprz": _vec("Commands, airframe motor order [pprz]"),
            "measured_pprz": _vec("Measured motor state (with sensor noise) [pprz]"),
            "armed": {"type": "boolean"},
        },
    ),
    "vsqp_link.Controller": _schema(
        "vsqp_link.Controller",
        "Internals of an in-process control law",
        {
            "controller": {"type": "string", "description": "andi, indi or ll-indi"},
            "y_measured": _vec(f"Outputs from the sensors, unfiltered {_OUT}", 4),
            "y_used": _vec(f"Outputs the law used (filtered or estimated) {_OUT}", 4),
            "y_desired": _vec(f"Inner-loop demand y_d (ANDI) or nu (INDI) {_OUT}", 4),
            "pseudo_control": _vec(
                "ANDI: v = eps_y (y_d - y) [output unit/s]; INDI, LL-INDI: nu - y [output unit]",
                4,
            ),
            "du_pprz": _vec("Actuator increments [pprz]"),
            "u_model_pprz": _vec("Actuator state the controller believes [pprz]"),
        },
    ),
    "vsqp_link.Reference": _schema(
        "vsqp_link.Reference",
        "Step reference sent to the flight controller; written when it changes (sample and hold)",
        {
            "values": _vec(f"Demanded outputs on the stepped axes {_OUT}", 4),
            "active": {
                "type": "array",
                "items": {"type": "boolean"},
                "description": "Which outputs follow values (the others: outer loops)",
            },
        },
    ),
    "vsqp_link.Marker": _schema(
        "vsqp_link.Marker",
        "Run and step boundaries, for aligning repetitions",
        {
            "kind": {
                "type": "string",
                "enum": [
                    "run_start",
                    "run_end",
                    "step_start",
                    "step_end",
                    "segment_start",
                    "segment_end",
                    "arm",
                    "disarm",
                    "abort",
                ],
                "description": "step_*: steps (the step analysis reads these); segment_*: "
                "doublets, ramps and chirps (the shape in note); abort: a limit was "
                "breached (the cause in note)",
            },
            "controller": {"type": "string"},
            "sequence": {"type": "string"},
            "run_index": {"type": "integer"},
            "axis": {"type": ["string", "null"]},
            "amplitude": {
                "type": ["number", "null"],
                "description": "Relative to hover, SI unit of the axis",
            },
            "step_index": {"type": ["integer", "null"]},
            "note": {"type": "string"},
            "ticks": {
                "type": "integer",
                "description": "step_end: the control ticks of the step",
            },
            "ticks_at_limit": {
                "type": "integer",
                "description": "step_end: the ticks in which some actuator command sat at "
                "a limit (the step's figures then show the allocation clipped)",
            },
        },
    ),
    "vsqp_link.MavlinkFrames": _schema(
        "vsqp_link.MavlinkFrames",
        "Raw MAVLink frames of one control tick in one direction, as sent or received (HIL runs)",
        {
            "direction": {
                "type": "string",
                "enum": ["to_fc", "from_fc"],
                "description": "to_fc: bridge to flight controller; from_fc: the reverse",
            },
            "count": {"type": "integer", "minimum": 0, "description": "Frames in data"},
            "data": {
                "type": "string",
                "contentEncoding": "base64",
                "description": "The frames' bytes, concatenated in wire order",
            },
        },
    ),
    "foxglove.Log": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "foxglove.Log",
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "level": _enum(
                "foxglove.LogLevel",
                ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"],
                "Log level",
            ),
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
        },
    },
    "foxglove.LocationFix": _schema(
        "foxglove.LocationFix",
        "A navigation satellite fix for any Global Navigation Satellite System",
        {
            "frame_id": {"type": "string"},
            "latitude": {"type": "number", "description": "Latitude in degrees"},
            "longitude": {"type": "number", "description": "Longitude in degrees"},
            "altitude": {"type": "number", "description": "Altitude in meters"},
            "position_covariance": _vec("Position covariance (m^2), East, North, Up, row-major", 9),
            "position_covariance_type": _enum(
                "foxglove.PositionCovarianceType",
                ["UNKNOWN", "APPROXIMATED", "DIAGONAL_KNOWN", "KNOWN"],
            ),
        },
    ),
    "foxglove.PoseInFrame": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": {
                "type": "object",
                "properties": {
                    "position": {
                        "type": "object",
                        "properties": {k: {"type": "number"} for k in "xyz"},
                    },
                    "orientation": {
                        "type": "object",
                        "properties": {k: {"type": "number"} for k in "xyzw"},
                    },
                },
            },
        },
    },
}

TOPICS: dict[str, str] = {
    "/vsqp/truth": "vsqp_link.Truth",
    "/vsqp/imu": "vsqp_link.Imu",
    "/vsqp/navigation": "vsqp_link.Navigation",
    "/vsqp/gps": "foxglove.LocationFix",
    "/vsqp/actuators": "vsqp_link.Actuators",
    "/vsqp/controller": "vsqp_link.Controller",
    "/vsqp/reference": "vsqp_link.Reference",
    "/vsqp/markers": "vsqp_link.Marker",
    "/vsqp/events": "foxglove.Log",
    "/vsqp/pose": "foxglove.PoseInFrame",
    "/vsqp/mavlink": "vsqp_link.MavlinkFrames",
}
"""Channel topic to schema name."""
