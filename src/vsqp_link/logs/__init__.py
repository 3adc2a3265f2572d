"""MCAP logs: the recorder, and reading logs back."""

from typing import Any

from vsqp_link.logs.events import LogLevel
from vsqp_link.logs.reader import iter_messages, read_metadata, read_topic

__all__ = ["LogLevel", "McapRecorder", "iter_messages", "read_metadata", "read_topic"]


def __getattr__(name: str) -> Any:
    # the recorder loads Foxglove's SDK: a reader need not (vsqp_link.logs.events)
    if name == "McapRecorder":
        from vsqp_link.logs.recorder import McapRecorder

        return McapRecorder
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
