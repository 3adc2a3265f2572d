"""``vsqp-link logs export``: the log's channels as columns for other tools."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from vsqp_link.errors import ConfigError, RecorderError
from vsqp_link.logs.reader import open_log, refuse_unless_whole

__all__ = ["export", "flatten"]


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


def _columns(path: Path, topic: str) -> dict[str, list[Any]]:
    cols: dict[str, list[Any]] = {"log_time_ns": []}
    with open_log(path) as reader:
        for _, _, m, body in reader.iter_decoded_messages(topics=[topic]):
            cols["log_time_ns"].append(m.log_time)
            for key, v in flatten(body):
                cols.setdefault(key, []).append(v)
    return cols


def _array(values: list[Any]) -> np.ndarray:
    """A column as a plain array: text with "" for missing, numbers with NaN for missing."""
    if any(isinstance(v, str) for v in values):
        return np.array(["" if v is None else str(v) for v in values])
    if any(v is None for v in values):
        return np.array([np.nan if v is None else v for v in values], dtype=float)
    return np.asarray(values)


def export(path: str | Path, out: str | Path, fmt: str, channels: list[str] | None) -> list[Path]:
    """Write channels as CSV files (one per channel, in folder ``out``) or one ``.npz``."""
    path, out = Path(path), Path(out)
    if fmt not in ("csv", "npz"):
        raise ConfigError(f"--format: expected csv or npz, got {fmt!r}")
    refuse_unless_whole(path)  # nothing exported comes from a damaged file
    with open_log(path) as reader:
        summary = reader.get_summary()
    if summary is None:
        raise RecorderError(f"{path}: no summary (a truncated log? run `vsqp-link logs recover`)")
    topics = sorted({c.topic for c in summary.channels.values()})
    wanted = channels or topics
    missing = [c for c in wanted if c not in topics]
    if missing:
        raise ConfigError(
            f"--channels: no channel {', '.join(missing)} in {path} (it has {', '.join(topics)})"
        )
    try:
        return _write(path, out, fmt, wanted)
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
            cols = _columns(path, topic)
            target = out / (topic.strip("/").replace("/", "_") + ".csv")
            n = len(cols["log_time_ns"])
            with open(target, "w", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                w.writerow(list(cols))
                for i in range(n):
                    w.writerow([c[i] if i < len(c) else "" for c in cols.values()])
            written.append(target)
    else:
        if out.is_dir():
            raise ConfigError(f"-o {out}: a folder, not a file (npz export writes one file)")
        target = out if out.suffix == ".npz" else out.with_suffix(".npz")
        if target.is_dir():
            raise ConfigError(f"-o {target}: a folder, not a file")
        if target.exists() and target.resolve() == path.resolve():
            raise ConfigError(f"-o {target}: that is the log being exported")
        arrays = {}
        for topic in wanted:
            for key, values in _columns(path, topic).items():
                arrays[f"{topic}/{key}"] = _array(values)
        target.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(target, **arrays)  # type: ignore[arg-type]
        written.append(target)
    return written
