"""MCAP logs: the recorder, and reading logs back."""

from vsqp_link.logs.reader import iter_messages, read_metadata, read_topic
from vsqp_link.logs.recorder import LogLevel, McapRecorder

__all__ = ["LogLevel", "McapRecorder", "iter_messages", "read_metadata", "read_topic"]
