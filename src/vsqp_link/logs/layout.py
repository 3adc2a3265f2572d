"""A Foxglove layout of the paper's views, for the live view and the recorded log alike.

The panels read the log's own topics and fields (``vsqp_link.logs.schemas``), by
Foxglove's message paths (``/topic{filter}.field[index]``): the same layout opens a
recorded MCAP file and the live stream of ``vsqp-link hil --live``. Written by
``vsqp-link layout -o FILE.json``; in Foxglove, Layouts > Import from file.

Views (the paper's figures, section 4): the vertical acceleration ``a_z`` and the yaw
and roll angular accelerations per law (one series each for ANDI, INDI, LL-INDI: the
coupling of a yaw step into ``a_z``), the demand against the output, motor commands
and states, attitude and body rates, a 3D view of the pose, the reference, the markers
(steps, aborts) as state transitions, and the events log.
"""

from __future__ import annotations

from typing import Any

from vsqp_link.control import LAWS
from vsqp_link.logs.schemas import EVENTS, MARKERS, POSE, REFERENCE, TICK

__all__ = ["layout", "message_paths"]


def _per_law(field: str, label: str) -> list[dict[str, Any]]:
    # every law the registry holds when the layout is made
    return [_path(f'{TICK}{{law=="{law}"}}.{field}', f"{label} {law}") for law in LAWS]


def _path(value: str, label: str) -> dict[str, Any]:
    return {"value": value, "enabled": True, "timestampMethod": "receiveTime", "label": label}


def _plot(title: str, paths: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "title": title,
        "paths": paths,
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "isSynced": True,
        "xAxisVal": "timestamp",
    }


def _split(first: Any, second: Any, direction: str, percent: float = 50.0) -> dict[str, Any]:
    return {"first": first, "second": second, "direction": direction, "splitPercentage": percent}


def layout(n_actuators: int = 4) -> dict[str, Any]:
    """The layout, as Foxglove imports it (``configById`` and the ``layout`` tree)."""
    motors = range(n_actuators)
    panels: dict[str, dict[str, Any]] = {
        "Plot!a_z": _plot(
            "a_z per law [m/s^2] (the coupling of a yaw step)",
            _per_law("truth.specific_force_m_s2[2]", "a_z"),
        ),
        "Plot!r_dot": _plot(
            "r_dot per law [rad/s^2] (the yaw step)",
            _per_law("truth.angular_accel_rad_s2[2]", "r_dot"),
        ),
        "Plot!p_dot": _plot(
            "p_dot per law [rad/s^2] (the roll step)",
            _per_law("truth.angular_accel_rad_s2[0]", "p_dot"),
        ),
        "Plot!demand": _plot(
            "demand and output, in-process laws (y_desired, y_used: a_z, r_dot)",
            [
                _path(f"{TICK}.controller.y_desired[0]", "a_z demanded"),
                _path(f"{TICK}.controller.y_used[0]", "a_z used"),
                _path(f"{TICK}.controller.y_desired[3]", "r_dot demanded"),
                _path(f"{TICK}.controller.y_used[3]", "r_dot used"),
            ],
        ),
        "Plot!commands": _plot(
            "motor commands [pprz]",
            [_path(f"{TICK}.actuators.command_pprz[{i}]", f"command {i + 1}") for i in motors],
        ),
        "Plot!motors": _plot(
            "motor states [pprz] (roll motors fast, pitch motors slow)",
            [_path(f"{TICK}.truth.motors_pprz[{i}]", f"motor {i + 1}") for i in motors],
        ),
        "Plot!attitude": _plot(
            "attitude (quaternion, body to NED)",
            [_path(f"{TICK}.truth.attitude.{c}", c) for c in "wxyz"],
        ),
        "Plot!rates": _plot(
            "body rates [rad/s]",
            [_path(f"{TICK}.truth.rates_rad_s[{i}]", n) for i, n in enumerate("pqr")],
        ),
        "Plot!reference": _plot(
            "reference (stepped outputs)",
            [
                _path(f"{REFERENCE}.values[{i}]", n)
                for i, n in enumerate(("a_z", "p_dot", "q_dot", "r_dot"))
            ],
        ),
        "3D!pose": {
            "followTf": "ned",
            "followMode": "follow-pose",
            "topics": {POSE: {"visible": True, "type": "axis", "axisScale": 0.5}},
            "scene": {"transforms": {"showLabel": False}},
        },
        "StateTransitions!markers": {
            "paths": [{"value": f"{MARKERS}.kind", "timestampMethod": "receiveTime"}],
            "isSynced": True,
        },
        "Log!events": {"topicToRender": EVENTS},
    }
    tree = _split(
        _split(
            _split("Plot!a_z", "Plot!r_dot", "column"),
            _split("Plot!p_dot", "Plot!demand", "column"),
            "row",
        ),
        _split(
            _split(
                _split("Plot!commands", "Plot!motors", "column"),
                _split(
                    _split("Plot!attitude", "Plot!rates", "column"),
                    "Plot!reference",
                    "column",
                    66.0,
                ),
                "row",
            ),
            _split(
                _split("3D!pose", "StateTransitions!markers", "column", 60.0),
                "Log!events",
                "column",
                70.0,
            ),
            "row",
            66.0,
        ),
        "row",
        45.0,
    )
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": tree,
    }


def message_paths(doc: dict[str, Any]) -> list[str]:
    """Every topic or message path a layout's panels read (for checking them)."""
    paths: list[str] = []
    for config in doc["configById"].values():
        paths += [p["value"] for p in config.get("paths", [])]
        paths += list(config.get("topics", {}))
        if "topicToRender" in config:
            paths.append(config["topicToRender"])
    return paths
