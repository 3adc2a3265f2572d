"""Reading vsqp-link logs back: messages by topic, and numpy columns for analysis."""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.records import Channel, Schema

from vsqp_link.errors import RecorderError, VsqpLinkError
from vsqp_link.logs.cdr import CdrLayout
from vsqp_link.logs.integrity import MAGIC, check, quick_check, scan
from vsqp_link.logs.recorder import warning_event

__all__ = [
    "Decoders",
    "channels_of",
    "readable",
    "refuse_unless_whole",
    "PARTS",
    "TICK",
    "iter_messages",
    "read_markers",
    "open_log",
    "read_metadata",
    "read_topic",
    "read_warnings",
]


class Decoders(DecoderFactory):
    """The mcap reader's decoders of vsqp-link's messages, as dicts: ``json``, and
    ``cdr`` by the ``ros2msg`` schema the file holds (:class:`CdrLayout`), so logs of
    every version decode alike."""

    def decoder_for(
        self, message_encoding: str, schema: Schema | None
    ) -> Callable[[bytes], Any] | None:
        if message_encoding == "json":
            return _failing_as_damage(json.loads)
        if message_encoding == "cdr" and schema is not None and schema.encoding == "ros2msg":
            try:
                return _failing_as_damage(CdrLayout(schema.data.decode()).decode)
            except (ValueError, UnicodeDecodeError) as exc:
                raise McapError(f"schema {schema.name}: {exc}") from None
        return None


def readable(channel: Channel, schema: Schema | None) -> bool:
    """Whether :class:`Decoders` decodes the channel's messages (a foreign channel, of
    an encoding or a schema it does not know, is skipped by every command)."""
    try:
        return Decoders().decoder_for(channel.message_encoding, schema) is not None
    except McapError:
        return False


def channels_of(path: str | Path, reader: McapReader) -> dict[str, tuple[Channel, Schema | None]]:
    """The log's channels by topic, each with its schema: from the summary, or where
    the file has none (the format allows it), from a walk of its records."""
    summary = reader.get_summary()
    if summary is not None and summary.channels:
        return {c.topic: (c, summary.schemas.get(c.schema_id)) for c in summary.channels.values()}
    found = scan(path)
    return {c.topic: (c, found.schemas.get(c.schema_id)) for c in found.channels.values()}


def _failing_as_damage(decode: Callable[[bytes], Any]) -> Callable[[bytes], Any]:
    """``decode``, with a message that does not decode raised as the mcap reader's own
    error (a damaged file), not as a ``ValueError`` of the decoder."""

    def decoded(data: bytes) -> Any:
        try:
            return decode(data)
        except (ValueError, struct.error) as exc:  # JSON, UTF-8 and CDR errors alike
            raise McapError(f"a message does not decode ({exc})") from None

    return decoded


_MARKERS = "/vsqp/markers"


def _damaged(path: str | Path, exc: Exception) -> RecorderError:
    what = str(exc) or type(exc).__name__
    return RecorderError(
        f"{path}: a damaged MCAP file ({what}); "
        f"`vsqp-link logs recover {path} -o FIXED.mcap` saves its intact messages"
    )


@contextmanager
def open_log(path: str | Path) -> Iterator[McapReader]:
    """An mcap reader on ``path`` that checks each chunk's CRC as it reads it.

    Whatever goes wrong reading a damaged or cut-short file ends in one
    :class:`RecorderError` that names ``logs recover``: the mcap library fails in many
    ways on damage (its own errors, ``struct.error``, zstd's, a ``KeyError`` for a
    channel a flipped bit made up). An error of another kind on a file that
    :func:`~vsqp_link.logs.integrity.check` finds whole is raised as it is: a bug, not
    damage.
    """
    try:
        with open(path, "rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                if scan(path).header is None:
                    raise RecorderError(f"{path}: not an MCAP file (no MCAP magic at the start)")
                raise _damaged(path, ValueError("no MCAP magic at the start"))
            f.seek(0)
            problem = quick_check(path)
            if problem is not None:  # damage outside what the command reads, too
                raise _refused(path, ValueError(problem))
            yield make_reader(f, validate_crcs=True, decoder_factories=[Decoders()])
    except VsqpLinkError:  # ours (a RecorderError is an OSError too): as it is
        raise
    except OSError as exc:
        raise RecorderError(f"cannot read log {path}: {exc.strerror}") from None
    except (McapError, struct.error) as exc:
        raise _refused(path, exc) from None
    except Exception as exc:
        if check(path).valid:
            raise
        raise _refused(path, exc) from None


def _refused(path: str | Path, exc: Exception) -> RecorderError:
    """The one line for a file that cannot be read as it is: cut short, or damaged."""
    try:
        refuse_unless_whole(path)
    except RecorderError as refusal:
        return refusal
    return _damaged(path, exc)


TICK = "/vsqp/tick"
PARTS = {
    "/vsqp/truth": "truth",
    "/vsqp/imu": "imu",
    "/vsqp/actuators": "actuators",
    "/vsqp/controller": "controller",
}
"""The channels of a format-1 log that a format-2 log holds as parts of ``/vsqp/tick``
(:data:`vsqp_link.logs.schemas.LOG_FORMAT`): asked for by these names, a log of either
format gives the same messages."""


def _part(name: str, tick: dict[str, Any]) -> dict[str, Any] | None:
    """Part ``name`` of a decoded tick, shaped as the format-1 message of its channel
    (None for the internals of a law that ran elsewhere, or a tick that is not ours)."""
    if not isinstance(tick.get(name), dict) or not {"on_ground", "armed", "law"} <= set(tick):
        return None
    body = {"timestamp": tick["timestamp"], **tick[name]}
    if name == "truth":
        force, accel = body["specific_force_m_s2"], body["angular_accel_rad_s2"]
        body["outputs"] = {"a_z": force[2], "p_dot": accel[0], "q_dot": accel[1], "r_dot": accel[2]}
        body["on_ground"] = tick["on_ground"]
    elif name == "actuators":
        body["armed"] = tick["armed"]
    elif name == "controller":
        if not tick["law"]:
            return None
        body["controller"] = tick["law"]
    return body


def refuse_unless_whole(path: str | Path) -> None:
    """Raise the one-line :class:`RecorderError` of :func:`open_log` unless
    :func:`~vsqp_link.logs.integrity.check` finds ``path`` whole: for a command that
    writes what it reads, so that nothing it writes comes from a damaged file."""
    report = check(path)
    if report.valid:
        return
    if report.truncated:
        raise RecorderError(
            f"{path}: cut short ({report.readable_bytes} of {report.size} bytes whole); "
            f"`vsqp-link logs recover {path} -o FIXED.mcap` saves its complete messages"
        )
    raise _damaged(path, ValueError(report.problems[0].removeprefix("damaged: ")))


def iter_messages(
    path: str | Path, topics: list[str] | None = None
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """``(topic, log_time_ns, decoded message)`` in log-time order (:class:`Decoders`).

    ``topics`` may name the channels of format 1 (:data:`PARTS`): a log of format 2 gives
    them from its ticks.
    """
    parts = [(t, PARTS[t]) for t in topics or () if t in PARTS]
    wanted = None if topics is None else [*topics, TICK] if parts else topics
    raw_tick = topics is None or TICK in topics
    with open_log(path) as reader:
        decoders: dict[int, Callable[[bytes], Any] | None] = {}
        for schema, channel, message in reader.iter_messages(topics=wanted):
            if channel.id not in decoders:  # a foreign channel (no decoder): skipped
                decoders[channel.id] = (
                    Decoders().decoder_for(channel.message_encoding, schema)
                    if readable(channel, schema)
                    else None
                )
            decode = decoders[channel.id]
            if decode is None:
                continue
            body = decode(message.data)
            if channel.topic != TICK:
                yield channel.topic, message.log_time, body
                continue
            if raw_tick:
                yield TICK, message.log_time, body
            for topic, name in parts:
                part = _part(name, body)
                if part is not None:
                    yield topic, message.log_time, part


def read_topic(path: str | Path, topic: str) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """All messages of one topic: log times [ns] and decoded messages."""
    times, msgs = [], []
    for _, t, m in iter_messages(path, [topic]):
        times.append(t)
        msgs.append(m)
    return np.array(times, dtype=np.int64), msgs


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The log's metadata records, by name."""
    with open_log(path) as reader:
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}


def read_markers(reader: McapReader) -> list[tuple[int, dict[str, Any]]]:
    """Every ``/vsqp/markers`` message of an open log as ``(log_time_ns, body)``.

    From the ``markers`` metadata record the recorder writes as it finishes the file;
    a log without it (one recovered after a crash, or older) has the channel read
    instead, which decodes every chunk that holds a marker.
    """
    for record in reader.iter_metadata():
        if record.name == "markers":
            found = json.loads(record.metadata["markers"])
            if len(found) == int(record.metadata["count"]):
                return [(int(t), body) for t, body in found]
    return [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=[_MARKERS])]


def read_warnings(path: str | Path) -> list[dict[str, object]]:
    """The events of level warning and above, as ``logs info`` lists them.

    From the ``warnings`` metadata record the recorder writes as it finishes the file
    (the first 100); a log without it (one recovered after a crash, or older) has its
    events read instead, which takes as long as reading most of the file.
    """
    record = read_metadata(path).get("warnings")
    if record is not None:
        return list(json.loads(record["events"]))
    found = (warning_event(t, body) for _, t, body in iter_messages(path, ["/vsqp/events"]))
    return [w for w in found if w is not None]
