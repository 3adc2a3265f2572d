"""Is a log whole, how much of it is readable, and rebuilding what can be saved.

An MCAP file is a sequence of records (an opcode byte, a length, the content): the
header, then the data section (chunks of compressed messages, each followed by its
message indexes, and the metadata), a ``DataEnd`` with the CRC of the whole data section,
then the summary (schemas, channels, statistics, chunk indexes) and the footer with the
summary's CRC. A file cut short (a killed process, a full disk) loses its summary and
footer and the chunk that was being written; a flipped bit damages one record.

:func:`scan` walks the records one by one. A chunk is kept when it decompresses, its CRC
holds and its records parse; a damaged one is skipped (its length still says where the
next record starts). When a length itself is damaged, the walk looks for the next chunk
whose CRC holds and goes on from there. :func:`check` holds everything a reader relies
on against the data: the data section CRC, every message index entry against the
chunk it points into, every chunk's time range against its messages, the summary
(CRC, chunk indexes, statistics) against the chunks. :func:`recover` writes every
message of every good chunk into a new, valid file, and says what it dropped.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.writer import Writer

from vsqp_link.errors import RecorderError
from vsqp_link.logs.cdr import ROUNDED
from vsqp_link.logs.recorder import warning_event

__all__ = [
    "CheckReport",
    "Damage",
    "LogInfo",
    "Recovery",
    "Scan",
    "check",
    "info",
    "quick_check",
    "recover",
    "scan",
]

MAGIC = b"\x89MCAP0\r\n"

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX = 1, 2, 3, 4, 5, 6, 7
_CHUNK_INDEX, _STATISTICS, _METADATA, _DATA_END = 8, 11, 12, 15
_KNOWN = frozenset(range(1, 16))
_U64 = struct.Struct("<Q")


@dataclass(frozen=True)
class Damage:
    """A part of the file that could not be read: a chunk that failed (its byte range and
    the time range its header claims, when that much parsed), or bytes skipped to find
    the next good record."""

    offset: int
    length: int
    what: str
    start_ns: int | None = None
    end_ns: int | None = None

    def describe(self) -> str:
        times = ""
        if self.start_ns is not None and self.end_ns is not None:
            times = f", {self.start_ns * 1e-9:.3f} to {self.end_ns * 1e-9:.3f} s"
        return f"{self.what} at byte {self.offset} ({self.length} bytes{times})"


@dataclass
class _GoodChunk:
    offset: int
    length: int  # of the whole record
    start_ns: int
    end_ns: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    messages: dict[int, tuple[int, int]]  # offset in the records: (channel id, log time)
    indexes: dict[int, tuple[int, MessageIndex]] = field(default_factory=dict)
    """The message index records after the chunk: channel id to (offset, record)."""
    indexes_length: int = 0


@dataclass
class Scan:
    """What a record-by-record read of a file found."""

    size: int
    readable_bytes: int = 0
    """Bytes from the start up to the first damage or the cut (all of them when whole)."""
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)  # only with keep_messages
    message_count: int = 0
    chunks: int = 0
    """Chunks read whole (CRC, decompression and records)."""
    footer: bool = False
    error: str | None = None
    """The first damage met, or None."""
    damage: list[Damage] = field(default_factory=list)
    cut: bool = False
    """The file ends inside a record (cut short)."""
    good_chunks: list[_GoodChunk] = field(default_factory=list)
    data_end: tuple[int, int] | None = None
    """Where the ``DataEnd`` record is and the data section CRC it holds."""
    footer_record: tuple[int, Footer] | None = None


def _read(path: str | Path) -> bytes:
    if Path(path).exists() and not Path(path).is_file():  # a device or a pipe: no end
        raise RecorderError(f"cannot read log {path}: not a regular file")
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise RecorderError(f"cannot read log {path}: {exc.strerror}") from None


def _stream(data: bytes | memoryview) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(data))


def _parse(reader: Callable[[ReadDataStream], object], content: memoryview) -> object:
    """A record's content parsed whole: every byte used, none missing."""
    stream = _stream(content)
    record = reader(stream)
    if stream.count != len(content):
        raise ValueError(f"record of {len(content)} bytes, {stream.count} parsed")
    return record


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unknown chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"chunk of {len(data)} bytes, {chunk.uncompressed_size} declared")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _chunk_records(data: bytes) -> list[tuple[int, object]]:
    """The records inside a decompressed chunk, with their offsets (or an error)."""
    view = memoryview(data)
    records: list[tuple[int, object]] = []
    pos = 0
    while pos < len(data):
        if pos + 9 > len(data):
            raise ValueError("a chunk record cut short")
        opcode = data[pos]
        (length,) = _U64.unpack_from(data, pos + 1)
        end = pos + 9 + length
        if end > len(data):
            raise ValueError("a chunk record longer than its chunk")
        content = view[pos + 9 : end]
        if opcode == _MESSAGE:
            if length < 22:
                raise ValueError("a message record shorter than its fields")
            records.append((pos, Message.read(_stream(content), length)))
        elif opcode == _SCHEMA:
            records.append((pos, _parse(Schema.read, content)))
        elif opcode == _CHANNEL:
            records.append((pos, _parse(Channel.read, content)))
        elif opcode not in _KNOWN:
            raise ValueError(f"unknown record opcode {opcode} in a chunk")
        pos = end
    return records


def _read_chunk(content: memoryview) -> tuple[Chunk, list[tuple[int, object]]]:
    chunk = _parse(Chunk.read, content)
    assert isinstance(chunk, Chunk)
    return chunk, _chunk_records(_decompress(chunk))


def _next_good(data: bytes, after: int) -> int | None:
    """The offset of the next chunk whose CRC holds (or of the ``DataEnd``), after a
    record whose length was damaged; None when there is none."""
    view = memoryview(data)
    at = after
    while True:
        candidates = [x for x in (data.find(b"\x06", at), data.find(b"\x0f", at)) if x >= 0]
        if not candidates:
            return None
        x = min(candidates)
        at = x + 1
        if x + 9 > len(data):
            continue
        (length,) = _U64.unpack_from(data, x + 1)
        end = x + 9 + length
        if data[x] == _DATA_END:
            if length == 4 and end <= len(data):
                return x
            continue
        if end > len(data) or length < 40:
            continue
        try:
            chunk, _ = _read_chunk(view[x + 9 : end])
        except Exception:  # noqa: BLE001 - not a chunk here: look further
            continue
        if chunk.uncompressed_crc:  # only a CRC that holds is evidence of a chunk
            return x


def scan(path: str | Path, keep_messages: bool = True) -> Scan:
    """Read the file record by record (module docstring); never raises on damage."""
    data = _read(path)
    result = Scan(size=len(data))
    view = memoryview(data)
    pos = len(MAGIC)
    in_summary = False
    last_chunk: _GoodChunk | None = None

    def damaged(d: Damage) -> None:
        if result.error is None:
            result.error = d.describe()
            result.readable_bytes = d.offset
        result.damage.append(d)

    if not data.startswith(MAGIC):
        # a damaged magic before a header record that parses is damage, not another format
        try:
            (length,) = _U64.unpack_from(data, pos + 1)
            _parse(Header.read, view[pos + 9 : pos + 9 + length])
            if data[pos] != _HEADER:
                raise ValueError
        except Exception:  # noqa: BLE001
            result.error = "not an MCAP file (no MCAP magic at the start)"
            return result
        damaged(Damage(0, len(MAGIC), "damaged MCAP magic"))

    while pos < len(data):
        if pos + 9 > len(data):
            result.cut = True
            break
        opcode = data[pos]
        (length,) = _U64.unpack_from(data, pos + 1)
        end = pos + 9 + length
        if opcode not in _KNOWN or end > len(data):
            found = _next_good(data, pos + 1)
            if found is None:
                # nothing good after it: the file was cut here (or its tail is lost)
                result.cut = opcode in _KNOWN and result.footer_record is None
                if not result.cut:
                    damaged(Damage(pos, len(data) - pos, "unreadable bytes to the end"))
                break
            damaged(Damage(pos, found - pos, "unreadable bytes"))
            pos = found
            last_chunk = None
            continue
        content = view[pos + 9 : end]
        try:
            if opcode == _CHUNK:
                chunk, records = _read_chunk(content)
                good = _GoodChunk(
                    pos,
                    end - pos,
                    chunk.message_start_time,
                    chunk.message_end_time,
                    chunk.compression,
                    len(chunk.data),
                    chunk.uncompressed_size,
                    {},
                )
                for offset, rec in records:
                    _take(result, rec, keep_messages, in_summary)
                    if isinstance(rec, Message):
                        good.messages[offset] = (rec.channel_id, rec.log_time)
                result.chunks += 1
                result.good_chunks.append(good)
                last_chunk = good
            elif opcode == _MESSAGE_INDEX:
                index = _parse(MessageIndex.read, content)
                assert isinstance(index, MessageIndex)
                if last_chunk is not None:
                    last_chunk.indexes[index.channel_id] = (pos, index)
                    last_chunk.indexes_length += end - pos
            elif opcode == _DATA_END:
                (crc,) = struct.unpack_from("<I", content) if length >= 4 else (0,)
                result.data_end = (pos, crc)
                in_summary = True
                last_chunk = None
            elif opcode == _FOOTER:
                footer = _parse(Footer.read, content)
                assert isinstance(footer, Footer)
                result.footer_record = (pos, footer)
                result.footer = data.endswith(MAGIC) and end + len(MAGIC) == len(data)
                if not result.footer:
                    damaged(Damage(end, len(data) - end, "no closing magic after the footer"))
                pos = len(data)
                break
            else:  # message indexes follow their chunk directly: this ends them
                last_chunk = None
                _take_outside(result, opcode, content, in_summary)
        except Exception as exc:  # noqa: BLE001 - a damaged record fails in many ways
            what = {_CHUNK: "damaged chunk"}.get(opcode, f"damaged record (opcode {opcode})")
            start_ns = end_ns = None
            if opcode == _CHUNK and length >= 16:
                start_ns, end_ns = struct.unpack_from("<QQ", content)
                if end_ns < start_ns:
                    start_ns = end_ns = None
            damaged(Damage(pos, end - pos, f"{what}: {_reason(exc)}", start_ns, end_ns))
            if opcode == _CHUNK:
                last_chunk = None
        pos = end
    if result.error is None:  # whole up to where the walk ended (the cut, or the end)
        result.readable_bytes = min(pos, len(data))
    return result


def _reason(exc: Exception) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _take_outside(result: Scan, opcode: int, content: memoryview, in_summary: bool) -> None:
    """A record outside the chunks: the header, metadata, schemas and channels (the
    summary repeats these: they serve where the chunk that held them is lost)."""
    readers: dict[int, Callable[[ReadDataStream], object]] = {
        _HEADER: Header.read,
        _SCHEMA: Schema.read,
        _CHANNEL: Channel.read,
        _METADATA: Metadata.read,
        _CHUNK_INDEX: ChunkIndex.read,
        _STATISTICS: Statistics.read,
    }
    reader = readers.get(opcode)
    if reader is None:
        return  # attachments, indexes of metadata and attachments, summary offsets
    _take(result, _parse(reader, content), True, in_summary)


def _take(result: Scan, record: object, keep_messages: bool, in_summary: bool) -> None:
    if isinstance(record, Header):
        result.header = record
    elif isinstance(record, Schema):
        result.schemas.setdefault(record.id, record)
    elif isinstance(record, Channel):
        result.channels.setdefault(record.id, record)
    elif isinstance(record, Metadata) and not in_summary:
        result.metadata.append(record)
    elif isinstance(record, Message):
        result.message_count += 1
        if keep_messages:
            result.messages.append(record)


def quick_check(path: str | Path) -> str | None:
    """What is wrong with ``path`` that its two CRCs tell (None: both hold, or the file
    has none to tell): the data section's in ``DataEnd`` (every byte before the summary:
    header, chunks as stored, message indexes, metadata) and the summary's in the
    footer. One pass of zlib's CRC over the file, in blocks: every reader runs it before
    it reads, so that a file damaged outside what it reads is still refused.
    """
    block = 1 << 20
    try:
        with open(path, "rb") as f:
            size = f.seek(0, io.SEEK_END)
            tail = 9 + 20 + len(MAGIC)  # the footer record and the closing magic
            if size < len(MAGIC) + tail:
                return "cut short"
            f.seek(size - tail)
            end = f.read(tail)
            if end[-len(MAGIC) :] != MAGIC or end[0] != _FOOTER:
                return "cut short (no footer)"
            summary_start, _, summary_crc = struct.unpack_from("<QQI", end, 9)
            data_end = summary_start - 13 if summary_start else size - tail - 13
            if data_end < len(MAGIC):
                return "the footer points outside the file"
            f.seek(data_end)
            record = f.read(13)
            if record[0] != _DATA_END or _U64.unpack_from(record, 1)[0] != 4:
                return "no DataEnd record where the summary begins"
            (data_crc,) = struct.unpack_from("<I", record, 9)
            f.seek(0)
            crc, left = 0, data_end
            while left > 0:
                chunk = f.read(min(block, left))
                if not chunk:
                    return "cut short"
                crc, left = zlib.crc32(chunk, crc), left - len(chunk)
            if data_crc and crc != data_crc:
                return "data section CRC mismatch"
            if summary_start and summary_crc:
                f.seek(summary_start)
                covered = f.read(size - len(MAGIC) - 4 - summary_start)  # to the CRC field
                if zlib.crc32(covered) != summary_crc:
                    return "summary CRC mismatch"
    except OSError as exc:
        raise RecorderError(f"cannot read log {path}: {exc.strerror}") from None
    return None


@dataclass(frozen=True)
class CheckReport:
    """The verdict of :func:`check`."""

    path: str
    valid: bool
    truncated: bool
    size: int
    readable_bytes: int
    complete_chunks: int
    recoverable_messages: int
    summary_messages: int | None
    problems: tuple[str, ...]
    damaged_chunks: int = 0

    def as_json(self) -> dict[str, object]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def check(path: str | Path) -> CheckReport:
    """Everything a reader relies on (module docstring); valid only when it all holds."""
    data = _read(path)
    found = scan(path, keep_messages=False)
    problems: list[str] = []
    summary_messages = None
    if found.header is None:
        problems.append(found.error or "no MCAP header")
    truncated = found.header is not None and found.cut
    if truncated:
        problems.append(
            f"truncated: {found.readable_bytes} of {found.size} bytes readable, "
            f"{found.chunks} complete chunks, {found.message_count} messages recoverable"
        )
    damaged_chunks = sum(1 for d in found.damage if d.what.startswith("damaged chunk"))
    problems.extend(f"damaged: {d.describe()}" for d in found.damage)
    if found.header is not None and not truncated:
        problems.extend(_data_problems(data, found))
        summary_messages, more = _summary_problems(data, found)
        problems.extend(more)
    return CheckReport(
        path=str(path),
        valid=not problems,
        truncated=truncated,
        size=found.size,
        readable_bytes=found.readable_bytes,
        complete_chunks=found.chunks,
        recoverable_messages=found.message_count,
        summary_messages=summary_messages,
        problems=tuple(problems),
        damaged_chunks=damaged_chunks,
    )


def _data_problems(data: bytes, found: Scan) -> list[str]:
    """The data section's CRC, and each chunk's time range and message indexes."""
    problems = []
    if found.data_end is None:
        problems.append("no DataEnd record (the data section does not end)")
    else:
        at, crc = found.data_end
        if crc and zlib.crc32(data[:at]) != crc:
            problems.append("data section CRC mismatch: a record outside the chunks is damaged")
    for c in found.good_chunks:
        where = f"chunk at byte {c.offset}"
        times = [t for _, t in c.messages.values()]
        if times and (min(times) < c.start_ns or max(times) > c.end_ns):
            problems.append(f"{where}: messages outside the time range its header gives")
        by_channel: dict[int, dict[int, int]] = {}
        for offset, (channel, t) in c.messages.items():
            by_channel.setdefault(channel, {})[offset] = t
        if set(c.indexes) != set(by_channel):
            problems.append(
                f"{where}: message indexes for channels {sorted(c.indexes)}, "
                f"messages of channels {sorted(by_channel)}"
            )
        for channel, (_, index) in c.indexes.items():
            entries = dict((offset, t) for t, offset in index.records)
            if len(entries) != len(index.records) or entries != by_channel.get(channel, {}):
                problems.append(
                    f"{where}: the message index of channel {channel} does not match its "
                    "messages (offset or time)"
                )
    return problems


def _summary_problems(data: bytes, found: Scan) -> tuple[int | None, list[str]]:
    """The summary section against the data: its CRC, the chunk indexes, the statistics."""
    if found.footer_record is None:
        return None, ["no footer"]
    at, footer = found.footer_record
    if footer.summary_start == 0:
        return None, ["no summary section"]
    if not (0 < footer.summary_start <= at):
        return None, ["the footer points outside the file"]
    if footer.summary_crc and zlib.crc32(data[footer.summary_start : at + 9 + 16]) != (
        footer.summary_crc
    ):
        return None, ["summary CRC mismatch"]
    chunk_indexes: list[ChunkIndex] = []
    statistics: Statistics | None = None
    view = memoryview(data)
    pos = footer.summary_start
    try:
        while pos < at:
            opcode = data[pos]
            (length,) = _U64.unpack_from(data, pos + 1)
            content = view[pos + 9 : pos + 9 + length]
            if opcode == _CHUNK_INDEX:
                chunk_indexes.append(_parse(ChunkIndex.read, content))  # type: ignore[arg-type]
            elif opcode == _STATISTICS:
                statistics = _parse(Statistics.read, content)  # type: ignore[assignment]
            pos += 9 + length
    except Exception as exc:  # noqa: BLE001
        return None, [f"summary unreadable: {_reason(exc)}"]
    problems = []
    chunks = {c.offset: c for c in found.good_chunks}
    if len(chunk_indexes) != len(found.good_chunks):
        problems.append(
            f"the summary indexes {len(chunk_indexes)} chunks, the file has {len(chunks)}"
        )
    for ci in chunk_indexes:
        c = chunks.get(ci.chunk_start_offset)
        if c is None:
            problems.append(f"a chunk index points at byte {ci.chunk_start_offset}: no chunk")
            continue
        offsets = {ch: off for ch, (off, _) in c.indexes.items()}
        if (
            (ci.chunk_length, ci.message_start_time, ci.message_end_time)
            != (c.length, c.start_ns, c.end_ns)
            or (ci.compression, ci.compressed_size, ci.uncompressed_size)
            != (c.compression, c.compressed_size, c.uncompressed_size)
            or ci.message_index_offsets != offsets
            or ci.message_index_length != c.indexes_length
        ):
            problems.append(f"the chunk index of the chunk at byte {c.offset} disagrees with it")
    if statistics is None:
        problems.append("no statistics in the summary")
        return None, problems
    counts: dict[int, int] = {}
    times = []
    for c in found.good_chunks:
        for channel, _ in c.messages.values():
            counts[channel] = counts.get(channel, 0) + 1
        if c.messages:
            times += [c.start_ns, c.end_ns]
    if (
        statistics.message_count != found.message_count
        or statistics.chunk_count != len(found.good_chunks)
        or {k: v for k, v in statistics.channel_message_counts.items() if v} != counts
        or (
            times
            and (statistics.message_start_time, statistics.message_end_time)
            != (min(times), max(times))
        )
    ):
        problems.append(
            f"the statistics disagree with the chunks (messages: summary "
            f"{statistics.message_count}, chunks {found.message_count})"
        )
    return statistics.message_count, problems


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover` saved and what it dropped."""

    saved: int
    chunks: int
    dropped: tuple[Damage, ...]
    cut: bool

    def describe(self) -> list[str]:
        lines = [d.describe() for d in self.dropped]
        if self.cut:
            lines.append("the file was cut short: the chunk being written is lost")
        return lines


def recover(src: str | Path, dst: str | Path) -> Recovery:
    """Write every message of every good chunk of ``src`` into a new valid MCAP ``dst``."""
    found = scan(src)
    if found.header is None and not found.good_chunks:
        raise RecorderError(f"{src}: nothing to recover ({found.error or 'no MCAP header'})")
    try:
        out = open(dst, "wb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecorderError(f"cannot write {dst}: {exc.strerror}") from None
    try:
        saved = _write_recovered(found, src, out)
    except OSError as exc:
        raise RecorderError(f"cannot write {dst}: {exc.strerror or exc}") from None
    return Recovery(saved, found.chunks, tuple(found.damage), found.cut)


def _write_recovered(found: Scan, src: str | Path, out: Any) -> int:
    header = found.header or Header(profile="", library="")
    saved = 0
    with out:
        writer = Writer(out)
        writer.start(profile=header.profile, library=header.library)
        schema_ids = {
            sid: writer.register_schema(s.name, s.encoding, s.data)
            for sid, s in found.schemas.items()
        }
        channel_ids = {
            cid: writer.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata)
            )
            for cid, c in found.channels.items()
        }
        for m in found.metadata:
            writer.add_metadata(m.name, dict(m.metadata))
        if found.error is not None or not found.footer:
            writer.add_metadata(
                "recovery",
                {
                    "source": str(src),
                    "reason": found.error or "truncated",
                    "messages": json.dumps(len(found.messages)),
                    "dropped": json.dumps([d.describe() for d in found.damage]),
                },
            )
        for msg in sorted(found.messages, key=lambda m: m.log_time):
            if msg.channel_id in channel_ids:
                writer.add_message(
                    channel_ids[msg.channel_id],
                    msg.log_time,
                    msg.data,
                    msg.publish_time,
                    msg.sequence,
                )
                saved += 1
        writer.finish()
    return saved


@dataclass(frozen=True)
class LogInfo:
    """What ``vsqp-link logs info`` shows."""

    path: str
    valid: bool
    channels: tuple[dict[str, object], ...]
    messages: int
    start_ns: int | None
    end_ns: int | None
    markers: tuple[dict[str, object], ...]
    metadata: dict[str, dict[str, str]]
    warnings: tuple[dict[str, object], ...] = ()
    """The events of level warning and above: ``time_s``, ``level``, ``message``."""

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    def as_json(self) -> dict[str, object]:
        return {
            "log": self.path,
            "valid": self.valid,
            "messages": self.messages,
            "duration_s": self.duration_s,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "channels": list(self.channels),
            "markers": list(self.markers),
            "metadata": self.metadata,
            "warnings": list(self.warnings),
        }


def info(path: str | Path) -> LogInfo:
    """Channels, counts, duration, markers and metadata; works on damaged logs too."""
    found = scan(path)
    if found.header is None:
        raise RecorderError(f"{path}: {found.error or 'not an MCAP file'}")
    counts: dict[int, int] = {}
    markers, warnings = [], []
    for m in found.messages:
        counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
        channel = found.channels.get(m.channel_id)
        if channel is None:
            continue
        if channel.topic == "/vsqp/markers":
            body = json.loads(m.data)
            body.pop("timestamp", None)
            markers.append({"time_s": m.log_time * 1e-9, **body})
        elif channel.topic == "/vsqp/events":
            warning = warning_event(m.log_time, json.loads(m.data))
            if warning is not None:
                warnings.append(warning)
    schemas = found.schemas
    channels = tuple(
        {
            "topic": c.topic,
            "schema": schemas[c.schema_id].name if c.schema_id in schemas else "",
            "encoding": c.message_encoding,
            "messages": counts.get(cid, 0),
            # the values rounded to resolutions the schema states (cdr.definition)
            "rounded": c.schema_id in schemas
            and ROUNDED.search(schemas[c.schema_id].data.decode(errors="replace")) is not None,
        }
        for cid, c in sorted(found.channels.items())
    )
    times = [m.log_time for m in found.messages]
    return LogInfo(
        path=str(path),
        valid=found.footer and found.error is None,
        channels=channels,
        messages=len(found.messages),
        start_ns=min(times) if times else None,
        end_ns=max(times) if times else None,
        markers=tuple(markers),
        metadata={m.name: dict(m.metadata) for m in found.metadata},
        warnings=tuple(warnings),
    )
