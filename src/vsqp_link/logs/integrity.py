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
import os
import struct
import sys
import zlib
from array import array
from collections.abc import Callable, Iterator, Mapping, MutableMapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, TypeVar, overload

from mcap.data_stream import ReadDataStream
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import Writer

from vsqp_link.errors import RecorderError
from vsqp_link.logs.cdr import ROUNDED
from vsqp_link.logs.events import warning_event
from vsqp_link.logs.schemas import EVENTS, MARKERS

__all__ = [
    "CheckReport",
    "Damage",
    "LogInfo",
    "Recovery",
    "Scan",
    "check",
    "decompress",
    "info",
    "quick_check",
    "parse_record",
    "recover",
    "scan",
]

MAGIC = b"\x89MCAP0\r\n"

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX = 1, 2, 3, 4, 5, 6, 7
_CHUNK_INDEX, _STATISTICS, _METADATA, _DATA_END = 8, 11, 12, 15
_ATTACHMENT, _ATTACHMENT_INDEX, _METADATA_INDEX, _SUMMARY_OFFSET = 9, 10, 13, 14
_KNOWN = frozenset(range(1, 16))
_U64 = struct.Struct("<Q")
_R = TypeVar("_R")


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


class _Pairs(Mapping[int, int]):
    """A chunk's small map of channel id to a number (its messages, or its message
    index's offset), packed once the chunk is read: a 2 GB log has 130,000 chunks, and
    as dicts their two maps took 57 MB more."""

    __slots__ = ("_data",)
    _ITEM = struct.Struct("<HQ")

    def __init__(self, items: Mapping[int, int]) -> None:
        self._data = b"".join(self._ITEM.pack(k, v) for k, v in items.items())

    def __getitem__(self, key: int) -> int:
        for k, v in self._ITEM.iter_unpack(self._data):
            if k == key:
                return int(v)
        raise KeyError(key)

    def __iter__(self) -> Iterator[int]:
        return (int(k) for k, _ in self._ITEM.iter_unpack(self._data))

    def __len__(self) -> int:
        return len(self._data) // self._ITEM.size


@dataclass(slots=True)  # (a 2 GB log has 130,000 of them)
class _GoodChunk:
    offset: int
    length: int  # of the whole record
    start_ns: int
    end_ns: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    counts: MutableMapping[int, int] | _Pairs
    """Messages per channel id."""
    message_count: int = 0
    indexes: MutableMapping[int, int] | _Pairs = field(default_factory=dict)
    """The message index records after the chunk: channel id to their offset."""
    indexes_length: int = 0
    problems: list[str] = field(default_factory=list)
    """What its message indexes and time range say against its messages."""
    duplicate_of: int | None = None
    """The offset of an earlier chunk with the very same content: this one is a copy."""


@dataclass
class Scan:
    """What a record-by-record read of a file found (never its messages: what is kept
    of a chunk is its place, its counts and its checks, so memory does not grow with
    the messages)."""

    size: int
    readable_bytes: int = 0
    """Bytes from the start up to the first damage or the cut (all of them when whole)."""
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    message_count: int = 0
    """Messages of the intact chunks (each chunk once) and outside chunks."""
    chunks: int = 0
    """Chunks read whole (CRC, decompression and records), each once."""
    footer: bool = False
    error: str | None = None
    """The first damage met, or None."""
    damage: list[Damage] = field(default_factory=list)
    cut: bool = False
    """The file ends inside a record (cut short)."""
    good_chunks: list[_GoodChunk] = field(default_factory=list)
    """Every chunk read whole, in file order, copies too (``duplicate_of``)."""
    loose: array[int] = field(default_factory=lambda: array("Q"))
    """The offsets of message records outside any chunk (an unchunked file)."""
    loose_counts: dict[int, int] = field(default_factory=dict)
    loose_times: tuple[int, int] | None = None
    """The first and last log time of the messages outside chunks."""
    data_end: tuple[int, int] | None = None
    """Where the ``DataEnd`` record is and the data section CRC it holds."""
    data_crc: int | None = None
    """The CRC of the bytes before the ``DataEnd``, as read (None: a part was skipped)."""
    footer_record: tuple[int, Footer] | None = None

    @property
    def kept_chunks(self) -> list[_GoodChunk]:
        """The good chunks, each once."""
        return [c for c in self.good_chunks if c.duplicate_of is None]

    def counts(self) -> dict[int, int]:
        """Messages per channel id, in the kept chunks and outside chunks."""
        out = dict(self.loose_counts)
        for c in self.kept_chunks:
            for channel, n in c.counts.items():
                out[channel] = out.get(channel, 0) + n
        return out


_MAX_RECORD = 1 << 30
"""A record longer than this is no record of a log (a damaged length): the walk looks
for the next good one. Longer records of other kinds (an attachment) are skipped."""
_BLOCK = 1 << 22


class _Source:
    """The file, read where asked: nothing of it is held but the record at hand."""

    def __init__(self, path: str | Path) -> None:
        p = Path(path)
        if p.exists() and not p.is_file():  # a device or a pipe: no end
            raise RecorderError(f"cannot read log {path}: not a regular file")
        try:
            self._f = open(p, "rb")  # noqa: SIM115 - closed by close()
        except OSError as exc:
            raise RecorderError(f"cannot read log {path}: {exc.strerror}") from None
        self.size = os.fstat(self._f.fileno()).st_size

    def at(self, offset: int, n: int) -> bytes:
        self._f.seek(offset)
        return self._f.read(n)

    def crc(self, start: int, end: int, crc: int = 0) -> int:
        """zlib's CRC of bytes ``[start, end)``, read in blocks."""
        self._f.seek(start)
        left = end - start
        while left > 0:
            block = self._f.read(min(_BLOCK, left))
            if not block:
                break
            crc, left = zlib.crc32(block, crc), left - len(block)
        return crc

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> _Source:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _stream(data: bytes | memoryview) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(data))


def parse_record(reader: Callable[[ReadDataStream], _R], content: bytes | memoryview) -> _R:
    """A record's content parsed whole: every byte used, none missing."""
    stream = _stream(content)
    record = reader(stream)
    if stream.count != len(content):
        raise ValueError(f"record of {len(content)} bytes, {stream.count} parsed")
    return record


def decompress(chunk: Chunk) -> bytes:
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


class _Head(NamedTuple):
    """What a scan needs of a message record: not its data."""

    channel_id: int
    log_time: int


_MESSAGE_FIELDS = struct.Struct("<H4xQ")  # channel id, (sequence), log time


def _chunk_records(
    data: bytes, heads: bool = False, keep: frozenset[int] = frozenset()
) -> list[tuple[int, object]]:
    """The records inside a decompressed chunk, with their offsets (or an error); with
    ``heads``, each message as its :class:`_Head` alone, but those of the channels in
    ``keep``."""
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
            head = _Head(*_MESSAGE_FIELDS.unpack_from(data, pos + 9))
            if heads and head.channel_id not in keep:
                records.append((pos, head))
            else:
                records.append((pos, Message.read(_stream(content), length)))
        elif opcode == _SCHEMA:
            records.append((pos, parse_record(Schema.read, content)))
        elif opcode == _CHANNEL:
            records.append((pos, parse_record(Channel.read, content)))
        elif opcode not in _KNOWN:
            raise ValueError(f"unknown record opcode {opcode} in a chunk")
        pos = end
    return records


def _read_chunk(
    content: bytes | memoryview, heads: bool = False, keep: frozenset[int] = frozenset()
) -> tuple[Chunk, list[tuple[int, object]]]:
    chunk = parse_record(Chunk.read, content)
    assert isinstance(chunk, Chunk)
    return chunk, _chunk_records(decompress(chunk), heads, keep)


def _plausible_chunk(head: bytes) -> bool:
    """What the fixed fields of a chunk's content say before it is read: a time range
    in order, and a compressed size within the record."""
    if len(head) < 9 + 40:
        return False
    (length,) = _U64.unpack_from(head, 1)
    start, end, size, _crc = struct.unpack_from("<QQQI", head, 9)
    out: bool = start <= end and size < (1 << 40) and length >= 40
    return out


def _next_good(src: _Source, after: int) -> int | None:
    """The offset of the next chunk whose CRC holds (or of a ``DataEnd``), after bytes
    that are no record; None when there is none. Read in blocks."""
    at = after
    while at < src.size:
        block = src.at(at, _BLOCK + 64)
        if not block:
            return None
        for x in sorted(i for marker in (b"\x06", b"\x0f") for i in _find_all(block, marker)):
            if x >= _BLOCK:
                break
            where = at + x
            head = block[x : x + 9 + 40] if x + 49 <= len(block) else src.at(where, 49)
            if len(head) < 9:
                continue
            (length,) = _U64.unpack_from(head, 1)
            if where + 9 + length > src.size:
                continue
            if head[0] == _DATA_END:
                if length == 4:
                    return where
                continue
            if length > _MAX_RECORD or not _plausible_chunk(head):
                continue
            try:
                chunk, _ = _read_chunk(src.at(where + 9, length))
            except Exception:  # noqa: BLE001 - not a chunk here: look further
                continue
            if chunk.uncompressed_crc:  # only a CRC that holds is evidence of a chunk
                return where
        at += _BLOCK
    return None


def _find_all(data: bytes, marker: bytes) -> Iterator[int]:
    i = data.find(marker)
    while i >= 0:
        yield i
        i = data.find(marker, i + 1)


def scan(path: str | Path) -> Scan:
    """Read the file record by record (module docstring); never raises on damage.

    Memory holds one record at a time and a few numbers per chunk: where a chunk's
    messages are wanted (``recover``, ``info``), the chunk is read again by its offset.
    """
    with _Source(path) as src:
        return _scan(src)


def _scan(src: _Source) -> Scan:
    result = Scan(size=src.size)
    pos = len(MAGIC)
    in_summary = False
    last_chunk: _GoodChunk | None = None
    last_messages: dict[int, tuple[int, int]] = {}  # the last chunk's: offset: channel, time
    seen: dict[tuple[object, ...], int] = {}
    crc, crc_at = 0, 0  # the data section's CRC, over the bytes read in a row from 0
    good_at: int | None = None  # after damage: where the next good chunk begins

    def damaged(d: Damage) -> None:
        if result.error is None:
            result.error = d.describe()
            result.readable_bytes = d.offset
        result.damage.append(d)

    def fed(start: int, data: bytes) -> None:
        nonlocal crc, crc_at
        if start == crc_at and not in_summary:
            crc, crc_at = zlib.crc32(data, crc), start + len(data)

    def indexes_end() -> None:
        """The message indexes after the last chunk are over: hold them to it."""
        nonlocal last_chunk
        if last_chunk is not None:
            _chunk_problems(last_chunk, last_messages)
            last_chunk.counts = _Pairs(last_chunk.counts)
            last_chunk.indexes = _Pairs(last_chunk.indexes)
        last_chunk = None

    first = src.at(0, len(MAGIC) + 9)
    if not first.startswith(MAGIC):
        header_ok = False
        if len(first) == len(MAGIC) + 9 and first[len(MAGIC)] == _HEADER:
            (length,) = _U64.unpack_from(first, len(MAGIC) + 1)
            try:
                parse_record(Header.read, src.at(len(MAGIC) + 9, min(length, 1 << 20)))
                header_ok = True
            except Exception:  # noqa: BLE001
                header_ok = False
        if header_ok:
            damaged(Damage(0, len(MAGIC), "damaged MCAP magic"))
        else:
            found = _next_good(src, 0)
            if found is None:
                result.error = "not an MCAP file (no MCAP magic at the start, and no chunk)"
                return result
            damaged(Damage(0, found, "unreadable bytes (no MCAP magic nor header)"))
            pos = found
    else:
        fed(0, first[: len(MAGIC)])

    while pos < src.size:
        head = src.at(pos, 9)
        if len(head) < 9:
            result.cut = True
            break
        opcode = head[0]
        (length,) = _U64.unpack_from(head, 1)
        end = pos + 9 + length
        if good_at is not None and pos >= good_at:
            good_at = None  # back on records that follow each other
        if good_at is not None and end > good_at:
            # after damage, a record whose length runs over the next good chunk is
            # not one (bytes that parse by chance): the walk goes on at the chunk
            indexes_end()
            damaged(Damage(pos, good_at - pos, "unreadable bytes"))
            pos, good_at = good_at, None
            continue
        if opcode not in _KNOWN or end > src.size or (length > _MAX_RECORD and opcode != 9):
            indexes_end()
            found = _next_good(src, pos + 1)
            if found is None:
                # nothing good after it: the file was cut here (or its tail is lost)
                result.cut = opcode in _KNOWN and result.footer_record is None
                if not result.cut:
                    damaged(Damage(pos, src.size - pos, "unreadable bytes to the end"))
                break
            damaged(Damage(pos, found - pos, "unreadable bytes"))
            pos = found
            continue
        if opcode == 9 and length > _BLOCK:  # an attachment: its bytes, not its content
            indexes_end()
            fed(pos, head)
            if crc_at == pos + 9 and not in_summary:
                crc, crc_at = src.crc(pos + 9, end, crc), end
            pos = end
            continue
        content = src.at(pos + 9, length)
        crc_before = crc if crc_at == pos and not in_summary else None
        fed(pos, head)
        fed(pos + 9, content)
        try:
            if opcode == _CHUNK:
                indexes_end()
                chunk, records = _read_chunk(content, heads=True)
                counts: dict[int, int] = {}
                good = _GoodChunk(
                    pos,
                    end - pos,
                    chunk.message_start_time,
                    chunk.message_end_time,
                    sys.intern(chunk.compression),
                    len(chunk.data),
                    chunk.uncompressed_size,
                    counts,
                )
                last_messages = {}
                for offset, rec in records:
                    if isinstance(rec, _Head):
                        counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                        good.message_count += 1
                        last_messages[offset] = (rec.channel_id, rec.log_time)
                    else:
                        _take(result, rec, in_summary)
                key = (
                    good.start_ns,
                    good.end_ns,
                    good.compression,
                    good.uncompressed_size,
                    chunk.uncompressed_crc or zlib.crc32(chunk.data),
                )
                good.duplicate_of = seen.get(key)
                seen.setdefault(key, pos)
                if good.duplicate_of is None:
                    result.chunks += 1
                    result.message_count += good.message_count
                result.good_chunks.append(good)
                last_chunk = good
            elif opcode == _MESSAGE_INDEX:
                index = parse_record(MessageIndex.read, content)
                assert isinstance(index, MessageIndex)
                if last_chunk is not None:
                    indexes = last_chunk.indexes
                    assert isinstance(indexes, dict)  # (packed when its indexes end)
                    indexes[index.channel_id] = pos
                    last_chunk.indexes_length += end - pos
                    _index_problems(last_chunk, index, last_messages)
            elif opcode == _MESSAGE:  # outside any chunk: an unchunked file
                indexes_end()
                if length < 22:
                    raise ValueError("a message record shorter than its fields")
                message = Message.read(_stream(content), length)
                result.loose.append(pos)
                channel = message.channel_id
                result.loose_counts[channel] = result.loose_counts.get(channel, 0) + 1
                result.message_count += 1
                t = message.log_time
                span = result.loose_times
                result.loose_times = (t, t) if span is None else (min(span[0], t), max(span[1], t))
            elif opcode == _DATA_END:
                indexes_end()
                (stored,) = struct.unpack_from("<I", content) if length >= 4 else (0,)
                result.data_end = (pos, stored)
                result.data_crc = crc_before  # of every byte before the DataEnd
                in_summary = True
            elif opcode == _FOOTER:
                indexes_end()
                footer = parse_record(Footer.read, content)
                assert isinstance(footer, Footer)
                result.footer_record = (pos, footer)
                tail = src.at(end, len(MAGIC) + 1)
                result.footer = tail == MAGIC
                if not result.footer:
                    damaged(Damage(end, src.size - end, "no closing magic after the footer"))
                pos = src.size
                break
            else:  # message indexes follow their chunk directly: this ends them
                indexes_end()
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
            # its length is as damaged as the rest may be: a good chunk that begins
            # before the end it claims is where the walk goes on (bytes inserted into
            # a record shift the next one, and a skip by the length lands off it)
            found = _next_good(src, pos + 1)
            if found is not None and found < end:
                end = found
            good_at = found
        pos = end
    indexes_end()
    if result.error is None:  # whole up to where the walk ended (the cut, or the end)
        result.readable_bytes = min(pos, src.size)
    return result


def _index_problems(
    chunk: _GoodChunk, index: MessageIndex, messages: dict[int, tuple[int, int]]
) -> None:
    """A message index against the messages of its chunk (offset and time of each)."""
    entries = {offset: t for t, offset in index.records}
    mine = {o: t for o, (ch, t) in messages.items() if ch == index.channel_id}
    if len(entries) != len(index.records) or entries != mine:
        chunk.problems.append(
            f"chunk at byte {chunk.offset}: the message index of channel "
            f"{index.channel_id} does not match its messages (offset or time)"
        )


def _chunk_problems(chunk: _GoodChunk, messages: dict[int, tuple[int, int]]) -> None:
    """The chunk's time range and the channels its indexes cover, against its messages."""
    where = f"chunk at byte {chunk.offset}"
    times = [t for _, t in messages.values()]
    if times and (min(times) < chunk.start_ns or max(times) > chunk.end_ns):
        chunk.problems.append(f"{where}: messages outside the time range its header gives")
    if chunk.indexes and set(chunk.indexes) != set(chunk.counts):  # (indexes are optional)
        chunk.problems.append(
            f"{where}: message indexes for channels {sorted(chunk.indexes)}, "
            f"messages of channels {sorted(chunk.counts)}"
        )


def _reason(exc: Exception) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _take_outside(result: Scan, opcode: int, content: bytes | memoryview, in_summary: bool) -> None:
    """A record outside the chunks: the header, metadata, schemas and channels (the
    summary repeats these: they serve where the chunk that held them is lost)."""
    readers: dict[int, Callable[[ReadDataStream], object]] = {
        _HEADER: Header.read,
        _SCHEMA: Schema.read,
        _CHANNEL: Channel.read,
        _METADATA: Metadata.read,
        _CHUNK_INDEX: ChunkIndex.read,
        _STATISTICS: Statistics.read,
        # not kept, but parsed: a record is known by its structure as well
        _ATTACHMENT: Attachment.read,
        _ATTACHMENT_INDEX: AttachmentIndex.read,
        _METADATA_INDEX: MetadataIndex.read,
        _SUMMARY_OFFSET: SummaryOffset.read,
    }
    reader = readers.get(opcode)
    if reader is not None:
        _take(result, parse_record(reader, content), in_summary)


def _take(result: Scan, record: object, in_summary: bool) -> None:
    if isinstance(record, Header):
        result.header = record
    elif isinstance(record, Schema):
        result.schemas.setdefault(record.id, record)
    elif isinstance(record, Channel):
        result.channels.setdefault(record.id, record)
    elif isinstance(record, Metadata) and not in_summary:
        result.metadata.append(record)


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
    """Everything a reader relies on (module docstring); valid only when it all holds.
    Reads the file once, a record at a time, and its summary once more."""
    with _Source(path) as src:
        found = _scan(src)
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
        problems.extend(
            f"damaged: the chunk at byte {c.offset} is a copy of the chunk at byte {c.duplicate_of}"
            for c in found.good_chunks
            if c.duplicate_of is not None
        )
        if found.header is not None and not truncated:
            problems.extend(_data_problems(found))
            summary_messages, more = _summary_problems(src, found)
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


def _data_problems(found: Scan) -> list[str]:
    """The data section's CRC, and each chunk's time range and message indexes."""
    problems = []
    if found.data_end is None:
        problems.append("no DataEnd record (the data section does not end)")
    else:
        _, stored = found.data_end
        if stored and found.data_crc is not None and found.data_crc != stored:
            problems.append("data section CRC mismatch: a record outside the chunks is damaged")
    for c in found.good_chunks:
        problems.extend(c.problems)
    return problems


def _index_problem(ci: ChunkIndex, chunks: dict[int, _GoodChunk]) -> str | None:
    """What a chunk index of the summary says against the chunk it points at."""
    c = chunks.get(ci.chunk_start_offset)
    if c is None:
        return f"a chunk index points at byte {ci.chunk_start_offset}: no chunk"
    if (
        (ci.chunk_length, ci.message_start_time, ci.message_end_time)
        != (c.length, c.start_ns, c.end_ns)
        or (ci.compression, ci.compressed_size, ci.uncompressed_size)
        != (c.compression, c.compressed_size, c.uncompressed_size)
        or ci.message_index_offsets != c.indexes
        or ci.message_index_length != c.indexes_length
    ):
        return f"the chunk index of the chunk at byte {c.offset} disagrees with it"
    return None


def _summary_problems(src: _Source, found: Scan) -> tuple[int | None, list[str]]:
    """The summary section against the data: its CRC, the chunk indexes, the statistics.
    A file without a summary (the spec allows it) has nothing here to disagree."""
    if found.footer_record is None:
        return None, ["no footer"]
    at, footer = found.footer_record
    if footer.summary_start == 0:
        return found.message_count, []  # no summary: readers read the data section
    if not (0 < footer.summary_start <= at):
        return None, ["the footer points outside the file"]
    summary = src.at(footer.summary_start, at + 9 + 16 - footer.summary_start)
    if footer.summary_crc and zlib.crc32(summary) != footer.summary_crc:
        return None, ["summary CRC mismatch"]
    statistics: Statistics | None = None
    problems = []
    chunks = {c.offset: c for c in found.good_chunks}
    indexed = 0
    view = memoryview(summary)
    pos = 0
    try:
        while pos < at - footer.summary_start:
            opcode = summary[pos]
            (length,) = _U64.unpack_from(summary, pos + 1)
            content = view[pos + 9 : pos + 9 + length]
            if opcode == _CHUNK_INDEX:  # each held against its chunk, and let go
                indexed += 1
                problem = _index_problem(parse_record(ChunkIndex.read, content), chunks)
                if problem is not None:
                    problems.append(problem)
            elif opcode == _STATISTICS:
                statistics = parse_record(Statistics.read, content)
            pos += 9 + length
    except Exception as exc:  # noqa: BLE001
        return None, [f"summary unreadable: {_reason(exc)}"]
    if (indexed or found.good_chunks) and indexed != len(found.good_chunks):
        problems.insert(0, f"the summary indexes {indexed} chunks, the file has {len(chunks)}")
    if statistics is None:
        return found.message_count, problems  # optional: a writer may leave it out
    counts = {k: v for k, v in found.counts().items() if v}
    times = [t for c in found.kept_chunks if c.message_count for t in (c.start_ns, c.end_ns)]
    if (
        statistics.message_count != found.message_count
        or statistics.chunk_count != found.chunks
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
    """Write every message of every good chunk of ``src`` (each chunk once), and every
    message outside chunks, into a new valid MCAP ``dst``; in two passes over ``src``
    (where the records are, then their messages), a chunk in memory at a time."""
    found = scan(src)
    if found.header is None and not found.good_chunks and not found.loose:
        raise RecorderError(f"{src}: nothing to recover ({found.error or 'no MCAP header'})")
    copies = [c for c in found.good_chunks if c.duplicate_of is not None]
    dropped = tuple(found.damage) + tuple(
        Damage(c.offset, c.length, f"a copy of the chunk at byte {c.duplicate_of}") for c in copies
    )
    try:
        out = open(dst, "wb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecorderError(f"cannot write {dst}: {exc.strerror}") from None
    try:
        saved = _write_recovered(found, src, out, dropped)
    except OSError as exc:
        raise RecorderError(f"cannot write {dst}: {exc.strerror or exc}") from None
    return Recovery(saved, found.chunks, dropped, found.cut)


def _write_recovered(found: Scan, src: str | Path, out: Any, dropped: tuple[Damage, ...]) -> int:
    header = found.header or Header(profile="", library="")
    saved = 0
    with out, _Source(src) as source:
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
        if found.error is not None or not found.footer or dropped:
            writer.add_metadata(
                "recovery",
                {
                    "source": str(src),
                    "reason": found.error or ("truncated" if not found.footer else "copies"),
                    "messages": json.dumps(found.message_count),
                    "dropped": json.dumps([d.describe() for d in dropped]),
                },
            )

        def add(msg: Message) -> None:
            nonlocal saved
            if msg.channel_id in channel_ids:
                writer.add_message(
                    channel_ids[msg.channel_id],
                    msg.log_time,
                    msg.data,
                    msg.publish_time,
                    msg.sequence,
                )
                saved += 1

        for c in found.kept_chunks:
            record = source.at(c.offset, c.length)
            _, records = _read_chunk(memoryview(record)[9:])
            for msg in sorted(
                (r for _, r in records if isinstance(r, Message)), key=lambda m: m.log_time
            ):
                add(msg)
        for offset in found.loose:
            (length,) = _U64.unpack_from(source.at(offset + 1, 8))
            add(Message.read(_stream(source.at(offset + 9, length)), length))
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
    markers: Sequence[dict[str, object]]
    """Each marker: ``time_s`` and its fields (:class:`Markers`)."""
    metadata: dict[str, dict[str, str]]
    warnings: tuple[dict[str, object], ...] = ()
    """The events of level warning and above: ``time_s``, ``level``, ``message``."""

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    def as_json(self, markers: bool = True) -> dict[str, object]:
        """The JSON ``logs info --json`` prints (without ``markers``: their list empty)."""
        return {
            "log": self.path,
            "valid": self.valid,
            "messages": self.messages,
            "duration_s": self.duration_s,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "channels": list(self.channels),
            "markers": list(self.markers) if markers else [],
            "metadata": self.metadata,
            "warnings": list(self.warnings),
        }

    def iter_json(self) -> Iterator[str]:
        """:meth:`as_json` as JSON text, in pieces: a marker at a time (the text of a
        log's 120,000 markers is not held whole, nor their dicts)."""
        head = json.dumps(self.as_json(markers=False))
        before, after = head.split('"markers": []', 1)
        yield before + '"markers": ['
        for k, marker in enumerate(self.markers):
            yield ("" if k == 0 else ", ") + json.dumps(marker)
        yield "]" + after


class Markers(Sequence[dict[str, object]]):
    """The markers of a log as ``logs info`` shows them (``time_s`` and the marker's
    fields), held as the bytes the log holds them in and decoded when asked for: a
    2 GB log has 120,000 of them, 120 MB as dicts."""

    def __init__(self, found: list[tuple[int, bytes]]) -> None:
        self._found = found

    def __len__(self) -> int:
        return len(self._found)

    @overload
    def __getitem__(self, k: int) -> dict[str, object]: ...
    @overload
    def __getitem__(self, k: slice) -> list[dict[str, object]]: ...
    def __getitem__(self, k: int | slice) -> dict[str, object] | list[dict[str, object]]:
        if isinstance(k, slice):
            return [self._decoded(*x) for x in self._found[k]]
        return self._decoded(*self._found[k])

    @staticmethod
    def _decoded(t: int, data: bytes) -> dict[str, object]:
        body = json.loads(data)
        body.pop("timestamp", None)
        return {"time_s": t * 1e-9, **body}


def info(path: str | Path) -> LogInfo:
    """Channels, counts, duration, markers and metadata; works on damaged logs too.
    The markers and events are read again from the chunks that hold them."""
    found = scan(path)
    if found.header is None and not found.good_chunks:
        raise RecorderError(f"{path}: {found.error or 'not an MCAP file'}")
    wanted = frozenset(cid for cid, c in found.channels.items() if c.topic in (MARKERS, EVENTS))
    markers: list[tuple[int, bytes]] = []
    warnings: list[tuple[int, dict[str, object]]] = []

    def take(m: Message) -> None:  # each message as it is read: none is held
        topic = found.channels[m.channel_id].topic
        try:
            body = json.loads(m.data)
        except ValueError:
            return  # not ours: a foreign channel of that name
        if not isinstance(body, dict):
            return
        if topic == MARKERS:
            markers.append((m.log_time, bytes(m.data)))
        else:
            warning = warning_event(m.log_time, body)
            if warning is not None:
                warnings.append((m.log_time, warning))

    with _Source(path) as source:
        for c in found.kept_chunks:
            if wanted & set(c.counts):
                record = memoryview(source.at(c.offset, c.length))[9:]
                _, records = _read_chunk(record, heads=True, keep=wanted)
                for _, r in records:
                    if isinstance(r, Message):
                        take(r)
                del records
        for offset in found.loose:
            (length,) = _U64.unpack_from(source.at(offset + 1, 8))
            m = Message.read(_stream(source.at(offset + 9, length)), length)
            if m.channel_id in wanted:
                take(m)
    markers.sort(key=lambda x: x[0])  # (stable: the file's order where times tie)
    warnings.sort(key=lambda x: x[0])
    schemas = found.schemas
    counts = found.counts()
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
    times = [t for c in found.kept_chunks if c.message_count for t in (c.start_ns, c.end_ns)]
    if found.loose_times is not None:
        times += list(found.loose_times)
    return LogInfo(
        path=str(path),
        valid=found.footer and found.error is None,
        channels=channels,
        messages=found.message_count,
        start_ns=min(times) if times else None,
        end_ns=max(times) if times else None,
        markers=Markers(markers),
        metadata={m.name: dict(m.metadata) for m in found.metadata},
        warnings=tuple(w for _, w in warnings),
    )
