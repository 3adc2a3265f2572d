"""Reading vsqp-link logs back: messages by topic, and numpy columns for analysis."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from vsqp_link.errors import RecorderError

__all__ = ["iter_messages", "read_metadata", "read_topic"]


def iter_messages(
    path: str | Path, topics: list[str] | None = None
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """``(topic, log_time_ns, decoded JSON)`` in log-time order."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages(topics=topics):
                yield channel.topic, message.log_time, json.loads(message.data)
    except OSError as exc:
        raise RecorderError(f"cannot read log {path}: {exc.strerror}") from None
    except McapError as exc:
        raise RecorderError(f"{path}: not a readable MCAP file: {exc}") from None


def read_topic(path: str | Path, topic: str) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """All messages of one topic: log times [ns] and decoded messages."""
    times, msgs = [], []
    for _, t, m in iter_messages(path, [topic]):
        times.append(t)
        msgs.append(m)
    return np.array(times, dtype=np.int64), msgs


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The log's metadata records, by name."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            return {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except OSError as exc:
        raise RecorderError(f"cannot read log {path}: {exc.strerror}") from None
