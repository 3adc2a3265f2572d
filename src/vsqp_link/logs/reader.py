"""Reading vsqp-link logs back: messages by topic, and numpy columns for analysis."""

from __future__ import annotations

import codecs
import json
import struct
from collections.abc import Callable, Collection, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.records import Channel, Metadata, Schema

from vsqp_link.errors import RecorderError, VsqpLinkError
from vsqp_link.logs.cdr import CdrLayout
from vsqp_link.logs.events import warning_event
from vsqp_link.logs.indexed import Batch, IndexedSummary, batches, read_summary
from vsqp_link.logs.integrity import MAGIC, check, parse_record, quick_check, scan
from vsqp_link.logs.schemas import EVENTS, FORMAT_1_PARTS, MARKERS, TICK

__all__ = [
    "Decoders",
    "channels_of",
    "readable",
    "refuse_unless_whole",
    "iter_messages",
    "read_markers",
    "open_indexed",
    "open_log",
    "OpenLog",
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
        """The decoder of a channel's messages, or None for one it does not decode; a
        ``ros2msg`` schema it cannot read is an ``McapError``.

        Parameters
        ----------
        message_encoding : str
            The channel's message encoding: ``json`` or ``cdr`` decode, any other not.
        schema : Schema or None
            The channel's schema: a ``cdr`` channel decodes by its ``ros2msg`` text.
        """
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
    an encoding or a schema it does not know, is skipped by every command).

    Parameters
    ----------
    channel : Channel
        The channel, for its message encoding.
    schema : Schema or None
        Its schema (``None``: it has none).
    """
    try:
        return Decoders().decoder_for(channel.message_encoding, schema) is not None
    except McapError:
        return False


def channels_of(path: str | Path, reader: McapReader) -> dict[str, tuple[Channel, Schema | None]]:
    """The log's channels by topic, each with its schema: from the summary, or where
    the file has none (the format allows it), from a walk of its records.

    Parameters
    ----------
    path : str or Path
        The log file, walked where its summary lists no channels.
    reader : McapReader
        An mcap reader on ``path`` (:func:`open_log`).
    """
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


_METADATA_OPCODE = 12


def _damaged(path: str | Path, exc: Exception) -> RecorderError:
    what = str(exc) or type(exc).__name__
    return RecorderError(
        f"{path}: a damaged MCAP file ({what}); "
        f"`vsqp-link logs recover {path} -o FIXED.mcap` saves its intact messages"
    )


@contextmanager
def _opened(path: str | Path) -> Iterator[BinaryIO]:
    """The file, checked as :func:`open_log` says, with its errors made one line."""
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
            yield f
    except VsqpLinkError:  # ours (a RecorderError is an OSError too): as it is
        raise
    except OSError as exc:
        raise RecorderError(f"cannot read log {path}: {exc.strerror}") from None
    except (McapError, struct.error) as exc:
        raise _refused(path, exc) from None
    except MemoryError:  # (a limit the user set: not damage, and no check would fit)
        raise RecorderError(f"cannot read log {path}: out of memory") from None
    except Exception as exc:
        if check(path).valid:
            raise
        raise _refused(path, exc) from None


@contextmanager
def open_log(path: str | Path) -> Iterator[McapReader]:
    """An mcap reader on ``path`` that checks each chunk's CRC as it reads it.

    Whatever goes wrong reading a damaged or cut-short file ends in one
    :class:`RecorderError` that names ``logs recover``: the mcap library fails in many
    ways on damage (its own errors, ``struct.error``, zstd's, a ``KeyError`` for a
    channel a flipped bit made up). An error of another kind on a file that
    :func:`~vsqp_link.logs.integrity.check` finds whole is raised as it is: a bug, not
    damage.

    Parameters
    ----------
    path : str or Path
        The log file.
    """
    with _opened(path) as f:
        yield make_reader(f, validate_crcs=True, decoder_factories=[Decoders()])


@dataclass(frozen=True)
class OpenLog:
    """A log open for the indexed read (:mod:`vsqp_link.logs.indexed`): the file, its
    summary as arrays (None for a layout without chunk indexes) and an mcap reader for
    such layouts and for the few records read once.

    Attributes
    ----------
    path : Path
        The log file.
    file : BinaryIO
        The file, open for reading in binary: what the indexed read reads.
    summary : IndexedSummary or None
        Its summary as arrays (:func:`~vsqp_link.logs.indexed.read_summary`); ``None``
        for a file without a summary or without chunk indexes.
    reader : McapReader
        An mcap reader on ``file`` that checks each chunk's CRC, with :class:`Decoders`.
    """

    path: Path
    file: BinaryIO
    summary: IndexedSummary | None
    reader: McapReader

    def channels(self) -> dict[str, tuple[Channel, Schema | None]]:
        """The channels by topic (:func:`channels_of`)."""
        if self.summary is not None and self.summary.channels:
            return self.summary.by_topic()
        return channels_of(self.path, self.reader)

    def channels_by_id(self) -> list[tuple[Channel, Schema | None]]:
        """Every channel with its schema, in the order of their ids (a topic may have
        more than one in another tool's log)."""
        if self.summary is not None and self.summary.channels:
            found = self.summary
        else:
            found = scan(self.path)  # type: ignore[assignment]
        return [(c, found.schemas.get(c.schema_id)) for _, c in sorted(found.channels.items())]

    def batches(
        self,
        channel: Channel,
        start_ns: int = 0,
        end_ns: int = (1 << 63) - 1,
        with_data: bool = True,
    ) -> Iterator[Batch]:
        """The channel's messages in ``[start_ns, end_ns]`` in log-time order, a run of
        chunks at a time (:func:`vsqp_link.logs.indexed.batches`); a layout without
        chunk indexes through the mcap library, 4096 messages at a time.

        Parameters
        ----------
        channel : Channel
            The channel read (:meth:`channels`, :meth:`channels_by_id`).
        start_ns, end_ns : int
            Log-time bounds [ns], both included; by default, every message.
        with_data : bool
            Whether the messages' data is read; without it only their times are sure to
            be filled (a count).
        """
        topic = channel.topic
        if self.summary is not None:
            yield from batches(self.file, self.summary, channel.id, start_ns, end_ns, with_data)
            return
        times: list[int] = []
        sizes: list[int] = []
        data = bytearray()
        found = self.reader.iter_messages(topics=[topic], starting_at=start_ns, ending_at=end_ns)
        for _, got, m in found:
            if got.id != channel.id:
                continue
            times.append(m.log_time)
            sizes.append(len(m.data))
            data += m.data
            if len(times) == 4096:
                yield _batch(channel.id, times, sizes, data)
                times, sizes, data = [], [], bytearray()
        if times:
            yield _batch(channel.id, times, sizes, data)

    def metadata(self, names: Collection[str] | None = None) -> dict[str, dict[str, str]]:
        """The metadata records by name: all, or those of ``names`` the log has, each
        read by its place in the summary where it has one (the ``markers`` record of
        a long log is tens of MB, which a command that wants the airframe need not
        hold).

        Parameters
        ----------
        names : collection of str or None
            The records wanted; ``None``: all.
        """
        places = None if self.summary is None else self.summary.metadata
        if names is None or not places:
            found = self.reader.iter_metadata()
            return {m.name: dict(m.metadata) for m in found if names is None or m.name in names}
        out = {}
        for name in names:
            if name in places:
                offset, length = places[name]
                self.file.seek(offset)
                record = self.file.read(length)
                if len(record) != length or record[0] != _METADATA_OPCODE:
                    raise ValueError("the metadata index points at no metadata record")
                out[name] = dict(parse_record(Metadata.read, memoryview(record)[9:]).metadata)
        return out

    def markers(self) -> Iterator[tuple[int, dict[str, Any]]]:
        """Every ``/vsqp/markers`` message as ``(log_time_ns, body)``, in log-time order,
        one at a time (:func:`read_markers`): the ``markers`` metadata record decoded
        as it is read, not whole (a log of 30,000 steps holds 60,000 markers)."""
        place = None if self.summary is None else self.summary.metadata.get("markers")
        if place is not None:
            yield from _metadata_markers(self.file, *place)
        elif self.summary is None:
            yield from read_markers(self.reader)
        elif MARKERS in (channels := self.channels()):
            # no record (a recovered log, or more markers than it holds): the channel
            for batch in self.batches(channels[MARKERS][0]):
                for k, t in enumerate(batch.times.tolist()):
                    yield t, json.loads(batch.data(k))


def _batch(channel_id: int, times: list[int], sizes: list[int], data: bytearray) -> Batch:
    size = np.array(sizes, dtype=np.int64)
    at = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
    buf = np.frombuffer(bytes(data), dtype=np.uint8)
    return Batch(channel_id, np.array(times, dtype=np.int64), at, size, buf)


@contextmanager
def open_indexed(path: str | Path) -> Iterator[OpenLog]:
    """:func:`open_log`, for the indexed read (:class:`OpenLog`).

    Parameters
    ----------
    path : str or Path
        The log file.
    """
    with _opened(path) as f:
        summary = read_summary(f)
        f.seek(0)
        reader = make_reader(f, validate_crcs=True, decoder_factories=[Decoders()])
        yield OpenLog(Path(path), f, summary, reader)


def _metadata_markers(
    f: BinaryIO, offset: int, length: int
) -> Iterator[tuple[int, dict[str, Any]]]:
    """The markers of the ``markers`` metadata record at ``offset``: its map's value
    ``markers`` (a JSON array of ``[log_time_ns, body]``) decoded a block at a time,
    checked against its ``count`` at the end."""
    f.seek(offset)
    head = f.read(9)
    if len(head) != 9 or head[0] != _METADATA_OPCODE:
        raise ValueError("the metadata index points at no metadata record")
    left = length - 9

    def take(n: int) -> bytes:
        nonlocal left
        got = f.read(n)
        if len(got) != n or n > left:
            raise ValueError("a metadata record cut short")
        left -= n
        return got

    (name_len,) = struct.unpack("<I", take(4))
    take(name_len)
    (map_left,) = struct.unpack("<I", take(4))
    count, found = None, 0
    while map_left > 0:
        (key_len,) = struct.unpack("<I", take(4))
        key = take(key_len).decode()
        (value_len,) = struct.unpack("<I", take(4))
        map_left -= 8 + key_len + value_len
        if key == "count":
            count = int(take(value_len))
        elif key == "markers":
            for t, body in _json_elements(take, value_len):
                found += 1
                yield int(t), body
        else:
            take(value_len)
    if count is not None and count != found:
        raise ValueError(f"the markers record holds {found} markers, {count} declared")


def _json_elements(take: Callable[[int], bytes], size: int, block: int = 1 << 20) -> Iterator[Any]:
    """The elements of the JSON array of ``size`` bytes that ``take`` reads, ``block``
    bytes at a time: what is held is a block and an element."""
    decoder = json.JSONDecoder()
    utf8 = codecs.getincrementaldecoder("utf-8")()
    text, pos, left = "", 0, size
    opened = False

    def more() -> bool:
        nonlocal text, pos, left
        if left == 0:
            return False
        n = min(left, block)
        left -= n
        text = text[pos:] + utf8.decode(take(n), final=left == 0)
        pos = 0
        return True

    while True:
        while pos < len(text) and text[pos] in " \t\r\n,":
            pos += 1
        if pos == len(text):
            if not more():
                raise ValueError("the markers record ends inside its array")
            continue
        if not opened:
            if text[pos] != "[":
                raise ValueError("the markers record is no JSON array")
            opened, pos = True, pos + 1
            continue
        if text[pos] == "]":
            return
        try:
            value, end = decoder.raw_decode(text, pos)
        except json.JSONDecodeError:
            if more():
                continue
            raise
        after = end
        while after < len(text) and text[after] in " \t\r\n":
            after += 1
        if (after == len(text) or text[after] not in ",]") and more():
            continue  # (a number may go on in the next block: 0 of 0.5)
        pos = end
        yield value


def _refused(path: str | Path, exc: Exception) -> RecorderError:
    """The one line for a file that cannot be read as it is: cut short, or damaged."""
    try:
        refuse_unless_whole(path)
    except RecorderError as refusal:
        return refusal
    return _damaged(path, exc)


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
    writes what it reads, so that nothing it writes comes from a damaged file.

    Parameters
    ----------
    path : str or Path
        The log file.
    """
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

    ``topics`` may name the channels of format 1
    (:data:`~vsqp_link.logs.schemas.FORMAT_1_PARTS`): asked for by these names, a log
    of format 2 gives them from its ticks.

    Parameters
    ----------
    path : str or Path
        The log file.
    topics : list of str or None
        The topics read; ``None``: every topic, its ticks as they are.
    """
    parts = [(t, FORMAT_1_PARTS[t]) for t in topics or () if t in FORMAT_1_PARTS]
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
    """All messages of one topic: log times [ns] and decoded messages.

    Parameters
    ----------
    path : str or Path
        The log file.
    topic : str
        The topic; a channel of format 1 too (:func:`iter_messages`).
    """
    times, msgs = [], []
    for _, t, m in iter_messages(path, [topic]):
        times.append(t)
        msgs.append(m)
    return np.array(times, dtype=np.int64), msgs


def read_metadata(
    path: str | Path, names: Collection[str] | None = None
) -> dict[str, dict[str, str]]:
    """The log's metadata records by name: all, or those of ``names`` it has
    (:meth:`OpenLog.metadata`).

    Parameters
    ----------
    path : str or Path
        The log file.
    names : collection of str or None
        The records wanted; ``None``: all.
    """
    with open_indexed(path) as log:
        return log.metadata(names)


def read_markers(reader: McapReader) -> list[tuple[int, dict[str, Any]]]:
    """Every ``/vsqp/markers`` message of an open log as ``(log_time_ns, body)``.

    From the ``markers`` metadata record the recorder writes as it finishes the file;
    a log without it (one recovered after a crash, or older) has the channel read
    instead, which decodes every chunk that holds a marker.

    Parameters
    ----------
    reader : McapReader
        An mcap reader on the log (:func:`open_log`).
    """
    for record in reader.iter_metadata():
        if record.name == "markers":
            found = json.loads(record.metadata["markers"])
            if len(found) == int(record.metadata["count"]):
                return [(int(t), body) for t, body in found]
    return [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=[MARKERS])]


def read_warnings(path: str | Path) -> list[dict[str, object]]:
    """The events of level warning and above, as ``logs info`` lists them.

    From the ``warnings`` metadata record the recorder writes as it finishes the file
    (the first 100); a log without it (one recovered after a crash, or older) has its
    events read instead, which takes as long as reading most of the file.

    Parameters
    ----------
    path : str or Path
        The log file.
    """
    record = read_metadata(path, ["warnings"]).get("warnings")
    if record is not None:
        return list(json.loads(record["events"]))
    found = (warning_event(t, body) for _, t, body in iter_messages(path, [EVENTS]))
    return [w for w in found if w is not None]
