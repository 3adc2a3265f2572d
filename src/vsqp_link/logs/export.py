"""``vsqp-link logs export``: the log's channels as columns for other tools.

Every row of a channel gets every column its messages have (the union of their fields,
in the order they first appear: a JSON channel's optional fields too), a missing value
empty in CSV and NaN (numbers) or "" (text) in npz, the rows in the log's order. The
file is read twice, a message at a time: once for the columns and their types, once
to write them (CSV row by row; npz column by column into files of their own, then
each into the archive), so memory does not grow with the log. Channels the readers
do not decode (foreign encodings) are skipped, and said.
"""

from __future__ import annotations

import csv
import tempfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from vsqp_link.errors import ConfigError, RecorderError
from vsqp_link.logs.reader import (
    channels_of,
    iter_messages,
    open_log,
    readable,
    refuse_unless_whole,
)

__all__ = ["Exported", "export", "flatten"]

_BATCH = 8192
"""Rows gathered per column before they are written (npz)."""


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


def _layout(path: Path, topic: str) -> _Layout:
    """The columns of ``topic``, their types and the rows: the first of the two reads."""
    layout = _Layout()
    columns = layout.columns
    for _, _, body in iter_messages(path, [topic]):
        layout.rows += 1
        for key, v in flatten(body):
            column = columns.get(key)
            if column is None:
                column = columns[key] = _Column()
            column.take(v)
    return layout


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
    with open_log(path) as reader:
        ours = {t: readable(c, schema) for t, (c, schema) in channels_of(path, reader).items()}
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
    written = []
    if fmt == "csv":
        if out.exists() and not out.is_dir():
            raise ConfigError(f"-o {out}: a file, not a folder (CSV export writes a folder)")
        out.mkdir(parents=True, exist_ok=True)
        for topic in wanted:
            keys = ["log_time_ns", *_layout(path, topic).columns]
            target = out / (topic.strip("/").replace("/", "_") + ".csv")
            with open(target, "w", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                w.writerow(keys)
                for _, t, body in iter_messages(path, [topic]):
                    row = dict(flatten(body))
                    row["log_time_ns"] = t
                    w.writerow(["" if row.get(k) is None else row[k] for k in keys])
            written.append(target)
        return written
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
    ):
        for topic in wanted:
            _npz_channel(path, topic, Path(folder), archive)
    written.append(target)
    return written


def _npz_channel(path: Path, topic: str, folder: Path, archive: zipfile.ZipFile) -> None:
    """The arrays ``<topic>/<column>`` of one channel into the archive: each column
    written to a file of its own as the rows come, then copied in as a ``.npy``."""
    layout = _layout(path, topic)
    types = {"log_time_ns": np.dtype("<i8")}
    types.update({k: c.dtype(layout.rows) for k, c in layout.columns.items()})
    files: dict[str, BinaryIO] = {}
    batches: dict[str, list[Any]] = {k: [] for k in types}
    try:
        for i, key in enumerate(types):
            files[key] = open(folder / f"{i}.bin", "wb")  # noqa: SIM115 - closed below

        def flush() -> None:
            for key, values in batches.items():
                if values:
                    files[key].write(np.asarray(values, dtype=types[key]).tobytes())
                    values.clear()

        for n, (_, t, body) in enumerate(iter_messages(path, [topic]), 1):
            row = dict(flatten(body))
            row["log_time_ns"] = t
            for key, values in batches.items():
                v = row.get(key)
                values.append(_missing(types[key]) if v is None else v)
            if n % _BATCH == 0:
                flush()
        flush()
    finally:
        for f in files.values():
            f.close()
    for i, (key, dtype) in enumerate(types.items()):
        with (
            archive.open(f"{topic}/{key}.npy", "w", force_zip64=True) as member,
            open(folder / f"{i}.bin", "rb") as data,
        ):
            header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False}
            np.lib.format.write_array_header_1_0(member, {**header, "shape": (layout.rows,)})
            while block := data.read(1 << 20):
                member.write(block)
        (folder / f"{i}.bin").unlink()
