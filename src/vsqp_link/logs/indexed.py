"""The indexed read of a log: its summary taken record by record into arrays, and a
channel's messages a chunk at a time, as numpy arrays of times and of bytes.

The ``mcap`` library's reader keeps every chunk index of the summary as an object (a
2 GB log has 130,000 of them: about 100 MB) and orders the messages of the chunks it
reads through a heap, message by message (most of an analysis's time). What the
analysis needs is plainer: the chunks whose time range meets a window, and in each the
messages of one channel, whose offsets and times the chunk's message index lists. This
module reads just that, following the MCAP specification's record layouts
(https://mcap.dev/spec): the chunk indexes into five arrays, a chunk's message index
into two, and a message's bytes gathered by those offsets, without a Python object per
message.

A file without a summary or without chunk indexes (unchunked, or written by a tool
that leaves them out: the format allows both) gives :func:`read_summary` None, and its
readers go through the ``mcap`` library instead.
"""

from __future__ import annotations

import io
import struct
from array import array
from collections.abc import Iterator
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np
from mcap.records import Channel, Chunk, Schema

from vsqp_link.logs.integrity import MAGIC, decompress, parse_record

__all__ = ["Batch", "IndexedSummary", "batches", "read_summary"]

_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX = 3, 4, 5, 6, 7
_CHUNK_INDEX, _METADATA_INDEX, _FOOTER = 8, 13, 2
_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, two times


@dataclass(frozen=True)
class IndexedSummary:
    """What a log's summary says, held as arrays: per chunk (in the order of its
    message start time) its time range [ns], offset and length in the file, and the
    offset of each channel's message index in it (-1: the chunk has none)."""

    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    start_ns: np.ndarray
    end_ns: np.ndarray
    offset: np.ndarray
    length: np.ndarray
    index_offset: np.ndarray  # (chunks, len(columns)), int64
    columns: dict[int, int]  # channel id: its column of ``index_offset``
    metadata: dict[str, tuple[int, int]]  # name: the record's offset and length

    def by_topic(self) -> dict[str, tuple[Channel, Schema | None]]:
        return {c.topic: (c, self.schemas.get(c.schema_id)) for c in self.channels.values()}


def read_summary(f: BinaryIO) -> IndexedSummary | None:
    """The summary of the open file ``f`` (None where it has none, or no chunk index:
    a file of one of the layouts the mcap library reads for us)."""
    size = f.seek(0, io.SEEK_END)
    tail = 9 + 20 + len(MAGIC)
    if size < len(MAGIC) + tail:
        return None
    f.seek(size - tail)
    end = f.read(tail)
    if end[0] != _FOOTER or end[-len(MAGIC) :] != MAGIC:
        return None
    (summary_start,) = struct.unpack_from("<Q", end, 9)
    if not summary_start:
        return None
    f.seek(summary_start)
    left = size - tail - summary_start
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    metadata: dict[str, tuple[int, int]] = {}
    fixed = array("q")  # per chunk: start, end, offset, length
    pairs = array("q")  # per message index: its chunk's row, channel id, offset
    reader = f  # buffered: a record at a time
    while left >= 9:
        opcode, length = _HEAD.unpack(reader.read(9))
        content = reader.read(length)
        if len(content) != length:
            raise ValueError("a summary record cut short")
        left -= 9 + length
        if opcode == _CHUNK_INDEX:
            row = len(fixed) // 4
            fixed.extend(struct.unpack_from("<QQQQ", content))
            (map_len,) = struct.unpack_from("<I", content, 32)
            for k in range(map_len // 10):
                cid, at = struct.unpack_from("<HQ", content, 36 + 10 * k)
                pairs.extend((row, cid, at))
        elif opcode == _CHANNEL:
            channel = parse_record(Channel.read, content)
            channels[channel.id] = channel
        elif opcode == _SCHEMA:
            schema = parse_record(Schema.read, content)
            schemas[schema.id] = schema
        elif opcode == _METADATA_INDEX:
            at, n, name_len = struct.unpack_from("<QQI", content)
            metadata[content[20 : 20 + name_len].decode()] = (at, n)
    if not fixed:
        return None
    table = np.frombuffer(fixed, dtype=np.int64).reshape(-1, 4)
    found = np.frombuffer(pairs, dtype=np.int64).reshape(-1, 3)
    ids = np.unique(found[:, 1])
    columns = {int(cid): k for k, cid in enumerate(ids)}
    index_offset = np.full((len(table), len(columns)), -1, dtype=np.int64)
    index_offset[found[:, 0], np.searchsorted(ids, found[:, 1])] = found[:, 2]
    del found, pairs
    order = np.argsort(table[:, 0], kind="stable")
    table, index_offset = table[order], index_offset[order]
    return IndexedSummary(
        channels,
        schemas,
        table[:, 0].copy(),
        table[:, 1].copy(),
        table[:, 2].copy(),
        table[:, 3].copy(),
        index_offset,
        columns,
        metadata,
    )


@dataclass(frozen=True)
class Batch:
    """One channel's messages of a run of chunks, in log-time order: their times [ns],
    and where their data lies in ``buf`` (offset and length of each)."""

    channel_id: int
    times: np.ndarray
    at: np.ndarray
    size: np.ndarray
    buf: np.ndarray  # uint8

    def prefix(self, width: int) -> np.ndarray:
        """The first ``width`` bytes of every message's data, as a (messages, width)
        array (every message must be as long)."""
        if len(self.size) and int(self.size.min()) < width:
            raise ValueError(f"a message of {int(self.size.min())} bytes, {width} expected")
        out: np.ndarray = self.buf[self.at[:, None] + np.arange(width)]
        return out

    def values(self, offsets: np.ndarray, dtype: str) -> np.ndarray:
        """The values of type ``dtype`` at byte ``offsets`` of every message's data,
        as a (messages, len(offsets)) array."""
        width = np.dtype(dtype).itemsize
        where = (np.asarray(offsets, np.int64)[:, None] + np.arange(width)).ravel()
        if len(where) and len(self.size) and int(self.size.min()) <= int(where.max()):
            raise ValueError(f"a message of {int(self.size.min())} bytes: too short")
        raw = self.buf[self.at[:, None] + where]
        out: np.ndarray = raw.view(dtype).reshape(len(self.at), len(offsets))
        return out

    def data(self, k: int) -> bytes:
        """Message ``k``'s data."""
        return self.buf[self.at[k] : self.at[k] + self.size[k]].tobytes()


def _gather_u64(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    out: np.ndarray = buf[at[:, None] + np.arange(8)].view("<u8").ravel()
    return out


def _index_entries(f: BinaryIO, at: int) -> tuple[np.ndarray, np.ndarray]:
    """(log times, offsets in the chunk) of the message index record at ``at``."""
    f.seek(at)
    opcode, length = _HEAD.unpack(f.read(9))
    content = f.read(length)
    if opcode != _MESSAGE_INDEX or len(content) != length or length < 6:
        raise ValueError("a message index offset points at no message index")
    (n_bytes,) = struct.unpack_from("<I", content, 2)
    pairs = np.frombuffer(content, dtype="<u8", count=n_bytes // 8, offset=6)
    return pairs[0::2].astype(np.int64), pairs[1::2].astype(np.int64)


_NONE = np.empty(0, np.int64)


def _chunk_messages(
    f: BinaryIO, summary: IndexedSummary, row: int, channel_id: int, with_data: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(times, data offsets, data sizes, records) of one channel's messages in chunk
    ``row``: by its message index where it has one, else by a walk of its records.
    Without ``with_data``, an indexed chunk is not read at all (its times are in the
    index; the offsets, sizes and records come back empty)."""
    column = summary.columns.get(channel_id)
    index_at = -1 if column is None else int(summary.index_offset[row, column])
    if index_at >= 0 and not with_data:
        return _index_entries(f, index_at)[0], _NONE, _NONE, np.empty(0, np.uint8)
    f.seek(int(summary.offset[row]))
    record = f.read(int(summary.length[row]))
    if len(record) < 9 or record[0] != _CHUNK:
        raise ValueError("a chunk index points at no chunk")
    chunk = parse_record(Chunk.read, memoryview(record)[9:])
    assert isinstance(chunk, Chunk)
    buf = np.frombuffer(decompress(chunk), dtype=np.uint8)
    if index_at >= 0:
        times, starts = _index_entries(f, index_at)
        if len(starts) and int(starts.max()) + _MESSAGE_HEAD > len(buf):
            raise ValueError("a message index entry outside its chunk")
        lengths = _gather_u64(buf, starts + 1).astype(np.int64)
        if len(starts) and (
            np.any(buf[starts] != _MESSAGE)
            or np.any(starts + 9 + lengths > len(buf))
            or np.any(buf[starts + 9] + 256 * buf[starts + 10].astype(np.int64) != channel_id)
        ):
            raise ValueError("a message index entry points at no message of its channel")
        return times, starts + _MESSAGE_HEAD, lengths - (_MESSAGE_HEAD - 9), buf
    found_t, found_at, found_n = [], [], []
    raw = buf.tobytes()
    pos = 0
    while pos + 9 <= len(raw):
        opcode, length = _HEAD.unpack_from(raw, pos)
        if opcode == _MESSAGE and struct.unpack_from("<H", raw, pos + 9)[0] == channel_id:
            found_t.append(struct.unpack_from("<Q", raw, pos + 15)[0])
            found_at.append(pos + _MESSAGE_HEAD)
            found_n.append(length - (_MESSAGE_HEAD - 9))
        pos += 9 + length
    return (
        np.array(found_t, dtype=np.int64),
        np.array(found_at, dtype=np.int64),
        np.array(found_n, dtype=np.int64),
        buf,
    )


def batches(
    f: BinaryIO,
    summary: IndexedSummary,
    channel_id: int,
    start_ns: int = 0,
    end_ns: int = (1 << 63) - 1,
    with_data: bool = True,
) -> Iterator[Batch]:
    """The channel's messages with a log time in ``[start_ns, end_ns]``, a run of chunks
    at a time, in log-time order: chunks whose time ranges overlap are read together
    and their messages merged (a stable sort: ties keep the file's order). Without
    ``with_data`` only their times are sure to be filled (a count)."""
    column = summary.columns.get(channel_id)
    if column is None and summary.columns:  # indexed, and the channel in no chunk
        return
    rows = np.flatnonzero((summary.end_ns >= start_ns) & (summary.start_ns <= end_ns))
    if column is not None:
        rows = rows[summary.index_offset[rows, column] >= 0]
    k = 0
    while k < len(rows):
        run = [int(rows[k])]
        reach = int(summary.end_ns[rows[k]])
        k += 1
        while k < len(rows) and int(summary.start_ns[rows[k]]) <= reach:
            run.append(int(rows[k]))
            reach = max(reach, int(summary.end_ns[rows[k]]))
            k += 1
        yield _merged(f, summary, run, channel_id, start_ns, end_ns, with_data)


def _merged(
    f: BinaryIO,
    summary: IndexedSummary,
    run: list[int],
    channel_id: int,
    lo: int,
    hi: int,
    with_data: bool,
) -> Batch:
    parts = [_chunk_messages(f, summary, row, channel_id, with_data) for row in run]
    if not with_data:  # times alone (some chunks may have been walked, some not)
        parts = [(p[0], _NONE, _NONE, np.empty(0, np.uint8)) for p in parts]
    if len(parts) == 1:
        times, at, size, buf = parts[0]
    else:
        base = np.cumsum([0] + [len(p[3]) for p in parts[:-1]])
        times = np.concatenate([p[0] for p in parts])
        at = np.concatenate([p[1] + b for p, b in zip(parts, base, strict=True)])
        at = at.astype(np.int64)
        size = np.concatenate([p[2] for p in parts])
        buf = np.concatenate([p[3] for p in parts])
    placed = len(at) == len(times)  # (not where only times were read)
    if len(times) > 1 and np.any(np.diff(times) < 0):
        order = np.argsort(times, kind="stable")
        times = times[order]
        if placed:
            at, size = at[order], size[order]
    keep = (times >= lo) & (times <= hi)
    if not keep.all():
        times = times[keep]
        if placed:
            at, size = at[keep], size[keep]
    return Batch(channel_id, times, at, size, buf)
