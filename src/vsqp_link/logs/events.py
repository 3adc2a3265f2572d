"""The levels of a log's events, and the events ``logs info`` lists: what the readers
need of the recorder's events without the writer (the readers start without loading
Foxglove's SDK, 39 MB of address space and a sixth of a second)."""

from __future__ import annotations

from typing import Any

__all__ = ["LogLevel", "warning_event"]


class LogLevel:
    """``foxglove.LogLevel`` values."""

    DEBUG, INFO, WARNING, ERROR, FATAL = 1, 2, 3, 4, 5


_LEVEL_NAMES = {LogLevel.WARNING: "warning", LogLevel.ERROR: "error", LogLevel.FATAL: "fatal"}


def warning_event(log_time_ns: int, body: dict[str, Any]) -> dict[str, Any] | None:
    """An event (a ``foxglove.Log`` body) of level warning and above, as ``logs info``
    lists it: ``time_s``, ``level``, ``message``; None for one below."""
    level = body.get("level")
    if not isinstance(level, int) or level < LogLevel.WARNING:
        return None
    return {
        "time_s": log_time_ns * 1e-9,
        "level": _LEVEL_NAMES.get(level, str(level)),
        "message": str(body.get("message", "")),
    }
