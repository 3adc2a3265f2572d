"""``vsqp-link logs export``: the log's channels as columns for other tools.

Every row of a channel gets every column it has: a CDR channel's from its schema, any
other's the union of its messages' fields in the order they first appear (a JSON
channel's optional fields too); a missing value empty in CSV and NaN (numbers) or ""
(text) in npz, the rows in the log's order. The file is read a message at a time, one
read for all channels exported: once to learn the columns and types where the schema
does not give them, once to write (CSV row by row; npz column by column into files of
their own, then each into the archive), so memory does not grow with the log. Channels the readers
do not decode (foreign encodings) are skipped, and said.
"""

from __future__ import annotations

import contextlib
import csv
import tempfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from vsqp_link.errors import ConfigError, RecorderError
from vsqp_link.logs.cdr import CdrLayout
from vsqp_link.logs.indexed import Batch
from vsqp_link.logs.reader import open_indexed, readable, refuse_unless_whole

__all__ = ["Exported", "export", "flatten"]


def flatten(value: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``("outputs.a_z", x)``, ``("motors_pprz[2]", x)``... for a decoded message."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from flatten(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from flatten(v, f"{prefix}[{i}]")
    else:
        yield prefix, value


@dataclass
class _Column:
    text: bool = False
    real: bool = False  # a float, or a number missing somewhere
    boolean: bool = True
    width: int = 1
    seen: int = 0

    def take(self, v: Any) -> None:
        self.seen += 1
        if v is None:
            self.real = True
            return
        self.width = max(self.width, len(str(v)))  # as text, should the column be text
        if isinstance(v, str):
            self.text = True
        elif isinstance(v, bool):
            pass
        elif isinstance(v, float):
            self.real, self.boolean = True, False
        else:
            self.boolean = False
            if not -(2**63) <= v < 2**63:  # no int64 holds it: kept exactly, as text
                self.text = True

    def dtype(self, rows: int) -> np.dtype:
        if self.text:
            return np.dtype(f"<U{self.width}")
        if self.real or self.seen < rows:
            return np.dtype("<f8")
        return np.dtype("?") if self.boolean else np.dtype("<i8")


def _missing(dtype: np.dtype) -> Any:
    return "" if dtype.kind == "U" else np.nan


@dataclass
class _Layout:
    rows: int = 0
    columns: dict[str, _Column] = field(default_factory=dict)


class _Channel:
    """How one channel's messages become rows: a CDR channel of vsqp-link's form in
    batches through numpy (its columns from its schema), any other decodable one
    message by message as dicts (its columns the union of its messages' fields)."""

    def __init__(self, topic: str, cdr: CdrLayout | None, decode: Any) -> None:
        self.topic, self.cdr, self.decode = topic, cdr, decode
        self.layout = _Layout()  # of a dict channel: its columns, from the first read
        self.widths: list[int] = []  # of a CDR channel: its strings', from the first read
        if cdr is not None:
            self.n_bools = len(cdr.tail_names) - len(cdr.string_names)
            self.widths = [1] * len(cdr.string_names)
            self.fixed = np.dtype(
                [
                    ("head", "V4"),
                    ("sec", "<i4"),
                    ("nsec", "<u4"),
                    ("floats", cdr.dtype, (cdr.n_floats,)),
                    ("bools", "?", (self.n_bools,)),
                ]
            )
            assert self.fixed.itemsize == cdr.fixed_size

    @property
    def keys(self) -> list[str]:
        if self.cdr is None:
            return ["log_time_ns", *self.layout.columns]
        cdr = self.cdr
        return ["log_time_ns", "timestamp.sec", "timestamp.nsec", *cdr.names, *cdr.tail_names]

    @property
    def types(self) -> list[np.dtype]:
        if self.cdr is None:
            rows = self.layout.rows
            return [np.dtype("<i8")] + [c.dtype(rows) for c in self.layout.columns.values()]
        return (
            [np.dtype("<i8")] * 3
            + [np.dtype("<f8")] * self.cdr.n_floats
            + [np.dtype("?")] * self.n_bools
            + [np.dtype(f"<U{w}") for w in self.widths]
        )

    def survey(self, batch: Batch) -> None:
        """The first read: a dict channel's columns, a CDR channel's string widths."""
        if self.cdr is None:
            columns = self.layout.columns
            for k in range(len(batch.times)):
                self.layout.rows += 1
                for key, v in flatten(self.decode(batch.data(k))):
                    column = columns.get(key)
                    if column is None:
                        column = columns[key] = _Column()
                    column.take(v)
        elif self.widths:
            for j, values in enumerate(self.strings(batch)):
                self.widths[j] = max([self.widths[j], *map(len, values)])

    def row(self, t: int, data: bytes) -> list[Any]:
        """A dict channel's message as a row of every column (None: missing)."""
        row = dict(flatten(self.decode(data)))
        row["log_time_ns"] = t
        return [row.get(k) for k in self.keys]

    def strings(self, batch: Batch) -> list[list[str]]:
        """A CDR channel's strings of every message of ``batch``, column by column:
        each distinct tail (the bytes after the fixed part) decoded once."""
        assert self.cdr is not None
        cdr, size = self.cdr, self.cdr.fixed_size
        columns: list[list[str]] = [[""] * len(batch.times) for _ in self.widths]
        for length in np.unique(batch.size):
            rows = np.flatnonzero(batch.size == length)
            whole = batch.buf[batch.at[rows, None] + np.arange(int(length))]
            tails, inverse = np.unique(whole[:, size:], axis=0, return_inverse=True)
            decoded = [cdr.tail_values(whole[0, :size].tobytes() + t.tobytes()) for t in tails]
            for row, k in zip(rows.tolist(), inverse.ravel().tolist(), strict=True):
                for j, v in enumerate(decoded[k][self.n_bools :]):
                    columns[j][row] = str(v)
        return columns

    def columns(self, path: Path, batch: Batch) -> list[Any]:
        """A CDR channel's messages of ``batch`` as columns (arrays, and lists of
        strings)."""
        assert self.cdr is not None
        try:
            rows = batch.prefix(self.cdr.fixed_size).view(self.fixed).ravel()
        except ValueError:
            raise RecorderError(
                f"{path}: a message of {self.topic} is shorter than its schema"
            ) from None
        return [
            batch.times,
            rows["sec"].astype(np.int64),
            rows["nsec"].astype(np.int64),
            *rows["floats"].astype(np.float64).T,
            *rows["bools"].T,
            *(self.strings(batch) if self.widths else []),
        ]


def _channels(path: Path, wanted: list[str]) -> dict[int, _Channel]:
    """The wanted channels by channel id (a topic may have several)."""
    from vsqp_link.logs.reader import Decoders

    out: dict[int, _Channel] = {}
    with open_indexed(path) as log:
        found = log.channels_by_id()
    for channel, schema in found:
        if channel.topic not in wanted or not readable(channel, schema):
            continue
        if any(c.topic == channel.topic for c in out.values()):
            continue  # a second channel of a topic (another tool's): the first is exported
        cdr = None
        if channel.message_encoding == "cdr" and schema is not None:
            try:
                cdr = CdrLayout(schema.data.decode())
            except (ValueError, UnicodeDecodeError):
                cdr = None
        decode = Decoders().decoder_for(channel.message_encoding, schema)
        out[channel.id] = _Channel(channel.topic, cdr, decode)
    return out


def _batches(path: Path, channels: dict[int, _Channel]) -> Iterator[tuple[_Channel, Batch]]:
    """Each exported channel's messages in log-time order, a run of chunks at a time,
    one channel after the other (each goes to files of its own)."""
    with open_indexed(path) as log:
        found = {c.id: c for c, _ in log.channels_by_id()}  # (a topic may have two)
        for cid, ch in channels.items():
            for batch in log.batches(found[cid]):
                yield ch, batch


@dataclass(frozen=True)
class Exported:
    """What :func:`export` wrote, and the channels it skipped (no decoder)."""

    written: list[Path]
    skipped: list[str]


def export(path: str | Path, out: str | Path, fmt: str, channels: list[str] | None) -> Exported:
    """Write channels as CSV files (one per channel, in folder ``out``) or one ``.npz``."""
    path, out = Path(path), Path(out)
    if fmt not in ("csv", "npz"):
        raise ConfigError(f"--format: expected csv or npz, got {fmt!r}")
    refuse_unless_whole(path)  # nothing exported comes from a damaged file
    with open_indexed(path) as log:
        ours = {t: readable(c, schema) for t, (c, schema) in log.channels().items()}
    topics = sorted(ours)
    missing = [c for c in channels or [] if c not in ours]
    if missing:
        raise ConfigError(
            f"--channels: no channel {', '.join(missing)} in {path} (it has {', '.join(topics)})"
        )
    foreign = [t for t in (channels or topics) if not ours[t]]
    if channels and foreign:
        raise ConfigError(
            f"--channels: {', '.join(foreign)} in {path} is of an encoding or schema the "
            "readers do not decode"
        )
    wanted = [t for t in (channels or topics) if ours[t]]
    try:
        return Exported(_write(path, out, fmt, wanted), foreign)
    except OSError as exc:
        where = exc.filename or out
        raise RecorderError(f"cannot write {where}: {exc.strerror or exc}") from None


def _write(path: Path, out: Path, fmt: str, wanted: list[str]) -> list[Path]:
    channels = _channels(path, wanted)
    if fmt == "npz" or any(c.cdr is None for c in channels.values()):
        surveyed = {
            cid: ch
            for cid, ch in channels.items()
            if ch.cdr is None or (fmt == "npz" and ch.widths)
        }
        for ch, batch in _batches(path, surveyed):  # the first read: columns, widths
            ch.survey(batch)
    by_topic: dict[str, list[_Channel]] = {}
    for ch in channels.values():
        by_topic.setdefault(ch.topic, []).append(ch)
    if fmt == "csv":
        if out.exists() and not out.is_dir():
            raise ConfigError(f"-o {out}: a file, not a folder (CSV export writes a folder)")
        out.mkdir(parents=True, exist_ok=True)
        targets = {t: out / (t.strip("/").replace("/", "_") + ".csv") for t in wanted}
        with contextlib.ExitStack() as files:
            writers = {}
            for topic, target in targets.items():
                writers[topic] = csv.writer(
                    files.enter_context(open(target, "w", newline="", encoding="utf-8"))
                )
                writers[topic].writerow(by_topic[topic][0].keys if by_topic.get(topic) else [])

            for ch, batch in _batches(path, channels):
                if ch.cdr is None:
                    writers[ch.topic].writerows(
                        ["" if v is None else v for v in ch.row(int(t), batch.data(k))]
                        for k, t in enumerate(batch.times)
                    )
                    continue
                cols = [c if isinstance(c, list) else c.tolist() for c in ch.columns(path, batch)]
                writers[ch.topic].writerows(zip(*cols, strict=True))
        return list(targets.values())
    if out.is_dir():
        raise ConfigError(f"-o {out}: a folder, not a file (npz export writes one file)")
    target = out if out.suffix == ".npz" else out.with_suffix(".npz")
    if target.is_dir():
        raise ConfigError(f"-o {target}: a folder, not a file")
    if target.exists() and target.resolve() == path.resolve():
        raise ConfigError(f"-o {target}: that is the log being exported")
    target.parent.mkdir(parents=True, exist_ok=True)
    with (
        tempfile.TemporaryDirectory(dir=target.parent, prefix=".export-") as folder,
        zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as archive,
        contextlib.ExitStack() as files,
    ):
        # a topic's columns, each to a file of its own as the rows come
        sinks: dict[str, list[BinaryIO]] = {}
        counts: dict[str, int] = {}
        for topic in wanted:
            first = by_topic[topic][0]
            sinks[topic] = [
                files.enter_context(open(Path(folder) / f"{len(sinks)}-{i}.bin", "wb"))
                for i in range(len(first.keys))
            ]
            counts[topic] = 0

        def flush_npz(ch: _Channel, columns: list[Any]) -> None:
            for f, values, dtype in zip(sinks[ch.topic], columns, ch.types, strict=True):
                f.write(np.asarray(values, dtype=dtype).tobytes())
            counts[ch.topic] += len(columns[0])

        for ch, batch in _batches(path, channels):
            if ch.cdr is not None:
                flush_npz(ch, ch.columns(path, batch))
                continue
            rows = [
                [
                    _missing(d) if v is None else v
                    for v, d in zip(ch.row(int(t), batch.data(k)), ch.types, strict=True)
                ]
                for k, t in enumerate(batch.times)
            ]
            if rows:
                flush_npz(ch, [list(c) for c in zip(*rows, strict=True)])
        for f in [f for group in sinks.values() for f in group]:
            f.close()
        for n, topic in enumerate(wanted):
            first = by_topic[topic][0]
            for i, (key, dtype) in enumerate(zip(first.keys, first.types, strict=True)):
                part = Path(folder) / f"{n}-{i}.bin"
                with archive.open(f"{topic}/{key}.npy", "w", force_zip64=True) as member:
                    header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False}
                    np.lib.format.write_array_header_1_0(
                        member, {**header, "shape": (counts[topic],)}
                    )
                    with open(part, "rb") as column:
                        while block := column.read(1 << 20):
                            member.write(block)
                part.unlink()
    return [target]
