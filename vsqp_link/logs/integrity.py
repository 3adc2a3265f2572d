"""Is a log whole, how much of it is readable, and rebuilding what can be saved.

An MCAP file is written as a sequence of records: header, schemas, channels and
metadata, then chunks of messages, then the summary and the footer. A file cut short
(a killed process, a full disk) loses its summary and footer and the chunk that was
being written; every record before the cut is still whole. :func:`scan` reads records
in order until the end or the first broken one; :func:`recover` writes what it found
into a new, valid file.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    Chunk,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from vsqp_link.errors import RecorderError
from vsqp_link.logs.recorder import warning_event

__all__ = ["CheckReport", "LogInfo", "Scan", "check", "info", "recover", "scan"]

MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Scan:
    """What a record-by-record read of a file found."""

    size: int
    readable_bytes: int = 0
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)  # only with keep_messages
    message_count: int = 0
    chunks: int = 0
    footer: bool = False
    error: str | None = None


def _read(path: str | Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise RecorderError(f"cannot read log {path}: {exc.strerror}") from None


def scan(path: str | Path, keep_messages: bool = True) -> Scan:
    """Read records in file order, validating chunk CRCs, until the end or a break."""
    data = _read(path)
    result = Scan(size=len(data))
    if not data.startswith(MAGIC):
        result.error = "not an MCAP file (no MCAP magic at the start)"
        return result
    stream = io.BytesIO(data)
    # whole chunks: the stream reader yields their messages only once a chunk is read
    try:
        reader = StreamReader(stream, validate_crcs=True, emit_chunks=True)
        for record in reader.records:
            if isinstance(record, Chunk):
                for rec in _chunk_records(record):
                    _take(result, rec, keep_messages)
                result.chunks += 1
            elif isinstance(record, Footer):
                result.footer = True
                result.readable_bytes = result.size  # the closing magic follows the footer
                break
            else:
                _take(result, record, keep_messages)
            result.readable_bytes = stream.tell()
    except Exception as exc:  # a broken record fails in many ways inside the parser
        result.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return result


def _chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The records inside a chunk (all of them, or an error)."""
    data = _decompress(chunk)
    stream = io.BytesIO(data)
    records: list[McapRecord] = []
    end_of_last = 0
    try:
        for rec in StreamReader(stream, skip_magic=True).records:
            records.append(rec)
            end_of_last = stream.tell()
    except EndOfFile:
        # a chunk's records end without a footer: fine if the last one ended at the end
        if end_of_last != len(data):
            raise
    return records


def _decompress(chunk: Chunk) -> bytes:
    import zlib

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
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _take(result: Scan, record: object, keep_messages: bool) -> None:
    if isinstance(record, Header):
        result.header = record
    elif isinstance(record, Schema):
        result.schemas[record.id] = record
    elif isinstance(record, Channel):
        result.channels[record.id] = record
    elif isinstance(record, Metadata):
        result.metadata.append(record)
    elif isinstance(record, Message):
        result.message_count += 1
        if keep_messages:
            result.messages.append(record)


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

    def as_json(self) -> dict[str, object]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def check(path: str | Path) -> CheckReport:
    """Validate a log: CRCs of every chunk, the summary and its statistics, the footer."""
    found = scan(path, keep_messages=False)
    problems = []
    summary_messages = None
    if found.error is not None and found.header is None:
        problems.append(found.error)
    truncated = found.header is not None and not found.footer
    if truncated:
        problems.append(
            f"truncated: {found.readable_bytes} of {found.size} bytes readable, "
            f"{found.chunks} complete chunks, {found.message_count} messages recoverable"
        )
    elif found.error is not None:
        problems.append(f"damaged: {found.error}")
    if not truncated and found.error is None:
        try:
            with open(path, "rb") as f:
                reader = make_reader(f, validate_crcs=True)
                summary = reader.get_summary()
                if summary is None or summary.statistics is None:
                    problems.append("no summary or statistics")
                else:
                    summary_messages = summary.statistics.message_count
                    indexed = sum(1 for _ in reader.iter_messages())
                    if summary_messages != found.message_count or indexed != found.message_count:
                        problems.append(
                            f"message counts disagree: summary {summary_messages}, index "
                            f"{indexed}, records {found.message_count}"
                        )
        except (McapError, OSError, ValueError) as exc:
            problems.append(f"summary or index unreadable: {exc}")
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
    )


def recover(src: str | Path, dst: str | Path) -> int:
    """Write every complete message of ``src`` into a new valid MCAP ``dst``; count them."""
    found = scan(src)
    if found.header is None:
        raise RecorderError(f"{src}: nothing to recover ({found.error or 'no MCAP header'})")
    try:
        out = open(dst, "wb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecorderError(f"cannot write {dst}: {exc.strerror}") from None
    with out:
        writer = Writer(out)
        writer.start(profile=found.header.profile, library=found.header.library)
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
                },
            )
        saved = 0
        for msg in found.messages:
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
    channels = tuple(
        {
            "topic": c.topic,
            "schema": found.schemas[c.schema_id].name if c.schema_id in found.schemas else "",
            "encoding": c.message_encoding,
            "messages": counts.get(cid, 0),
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
