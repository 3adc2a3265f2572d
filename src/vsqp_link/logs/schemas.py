"""JSON Schemas of the log's low-rate channels (message encoding ``json``); the
high-rate ones are ROS 2 messages in CDR (:mod:`vsqp_link.logs.cdr`, ``CDR_TOPICS``).

Foxglove's own schemas are used where one fits (``foxglove.Log`` for events,
``foxglove.PoseInFrame`` for the vehicle pose, ``foxglove.LocationFix`` for the GPS
fixes, which the Map panel shows); the rest are vsqp-link's, with the unit of every
field in its description. Vectors are arrays in the order the description
gives; output vectors are ``[a_z, p_dot, q_dot, r_dot]``.
"""

from __future__ import annotations

from typing import Any

from vsqp_link.signals import MarkerKind

__all__ = [
    "ACTUATORS",
    "CDR_TOPICS",
    "CONTROLLER",
    "EVENTS",
    "FLIGHT_TOPICS",
    "FORMAT_1_PARTS",
    "GPS",
    "IMU",
    "LOG_FORMAT",
    "MARKERS",
    "MAVLINK",
    "MOTOR_COMMANDS",
    "MOTOR_STATES",
    "NAVIGATION",
    "POSE",
    "RATES",
    "RATES_SETPOINT",
    "REFERENCE",
    "SCHEMAS",
    "SPECIFIC_FORCE",
    "TICK",
    "TOPICS",
    "TRUTH",
]

# The log's channels, by name: the one place a topic's string is written.
# - low-rate, JSON (TOPICS)
GPS = "/vsqp/gps"
REFERENCE = "/vsqp/reference"
MARKERS = "/vsqp/markers"
EVENTS = "/vsqp/events"
POSE = "/vsqp/pose"
MAVLINK = "/vsqp/mavlink"
# - high-rate, CDR (CDR_TOPICS)
TICK = "/vsqp/tick"
NAVIGATION = "/vsqp/navigation"
# - a flight controller's own log, CDR (FLIGHT_TOPICS)
RATES = "/vsqp/rates"
SPECIFIC_FORCE = "/vsqp/specific_force"
MOTOR_COMMANDS = "/vsqp/motor_commands"
MOTOR_STATES = "/vsqp/motor_states"
RATES_SETPOINT = "/vsqp/rates_setpoint"
# - a format-1 log's tick, in four channels (FORMAT_1_PARTS)
TRUTH = "/vsqp/truth"
IMU = "/vsqp/imu"
ACTUATORS = "/vsqp/actuators"
CONTROLLER = "/vsqp/controller"

LOG_FORMAT = 2
"""The layout of the log's channels, in the ``run`` metadata record as ``log_format``.
1: ``/vsqp/truth``, ``/vsqp/imu``, ``/vsqp/actuators``, ``/vsqp/controller`` (float64);
2: one ``/vsqp/tick`` message per control tick (float32)."""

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
                "enum": [k.value for k in MarkerKind],
                "description": "step_*: steps of the outputs and the body rates (the step "
                "analysis reads these); segment_*: doublets, ramps, chirps and attitude "
                "steps (the shape in note); takeoff, land: PX4's (offboard); abort: a "
                "limit was breached (the cause in note)",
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
    GPS: "foxglove.LocationFix",
    REFERENCE: "vsqp_link.Reference",
    MARKERS: "vsqp_link.Marker",
    EVENTS: "foxglove.Log",
    POSE: "foxglove.PoseInFrame",
    MAVLINK: "vsqp_link.MavlinkFrames",
}
"""Channel topic to schema name: the JSON channels."""

CDR_TOPICS: dict[str, str] = {
    TICK: "vsqp_link/msg/Tick",
    NAVIGATION: "vsqp_link/msg/Navigation",
}
"""The high-rate channels, ROS 2 messages in CDR (:mod:`vsqp_link.logs.cdr`)."""

FLIGHT_TOPICS: dict[str, str] = {
    RATES: "vsqp_link/msg/BodyRates",
    SPECIFIC_FORCE: "vsqp_link/msg/SpecificForce",
    MOTOR_COMMANDS: "vsqp_link/msg/MotorCommands",
    MOTOR_STATES: "vsqp_link/msg/MotorStates",
    RATES_SETPOINT: "vsqp_link/msg/RatesSetpoint",
}
"""The channels of a flight controller's own log (a PX4 ULog, ``logs import``), CDR like
``CDR_TOPICS``: what the flight controller measured and commanded, each at its own
logged times. Such a log has no ``/vsqp/tick``: no truth, no law's internals."""

FORMAT_1_PARTS: dict[str, str] = {
    TRUTH: "truth",
    IMU: "imu",
    ACTUATORS: "actuators",
    CONTROLLER: "controller",
}
"""The channels of a format-1 log that a format-2 log holds as parts of :data:`TICK`
(:data:`LOG_FORMAT`), and the name of each part."""
