"""``vsqp-link bench``: the speed and memory figures."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer
from rich.table import Table

from vsqp_link.cli._common import (
    _in_range,
    out,
)
from vsqp_link.errors import ConfigError


def bench(
    as_json: Annotated[bool, typer.Option("--json")] = False,
    minutes: Annotated[
        float,
        typer.Option(
            help="Simulated minutes of the memory run.", callback=_in_range(above=0, hi=600)
        ),
    ] = 10.0,
    only: Annotated[str | None, typer.Option(help="Only these figures: 'loop' or 'hil'.")] = None,
    realtime_s: Annotated[
        float,
        typer.Option(
            help="Wall seconds of the 1 kHz real-time HIL run.",
            callback=_in_range(above=0, hi=3600),
        ),
    ] = 60.0,
) -> None:
    """Speed and memory: the loopback loop, the MAVLink HIL path, the live view."""
    if not sys.platform.startswith("linux"):
        raise ConfigError(
            f"vsqp-link bench measures through Linux's /proc and getrusage; this is {sys.platform}"
        )
    from vsqp_link.bench import run_all

    if only not in (None, "loop", "hil"):
        raise ConfigError(f"--only: expected 'loop' or 'hil', got {only!r}")
    results = run_all(minutes=minutes, progress=not as_json, only=only, realtime_s=realtime_s)
    if as_json:
        print(json.dumps(results))
        return
    table = Table(title="vsqp-link bench (a repeated figure: its median, and the range)")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_column("min - max", justify="right")

    def shown(v: object) -> str:
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    for k, v in results.items():
        if k.endswith(("_min", "_max")) and k.rsplit("_", 1)[0] in results:
            continue
        low, high = results.get(f"{k}_min"), results.get(f"{k}_max")
        extent = "" if low is None else f"{shown(low)} - {shown(high)}"
        table.add_row(k, shown(v), extent)
    out.print(table)
