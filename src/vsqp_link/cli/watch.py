"""``vsqp-link watch``: a vehicle's status live in the terminal, its telemetry recorded."""

from __future__ import annotations

import contextlib
import math
import sys
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.live import Live
from rich.table import Table

from vsqp_link.cli._common import (
    _BAUD,
    _SECONDS,
    _SYSID,
    _LiveOption,
    _stop_on_signals,
    _url,
    err,
    out,
)
from vsqp_link.cli._paths import MCAP_LOG, output_file
from vsqp_link.errors import ConfigError

_SEVERITY = ("EMERG", "ALERT", "CRIT", "ERROR", "WARN", "NOTICE", "INFO", "DEBUG")
_SENSORS = (
    ("gyro", 0x01),
    ("accel", 0x02),
    ("mag", 0x04),
    ("baro", 0x08),
    ("GPS", 0x20),
    ("AHRS", 0x200000),
    ("battery", 0x2000000),
    ("pre-arm", 0x10000000),
)


_ESTIMATES = (  # ESTIMATOR_STATUS_FLAGS a vehicle that holds its position has
    ("attitude", 1),
    ("horizontal velocity", 2),
    ("vertical velocity", 4),
    ("horizontal position", 8),
    ("vertical position", 32),
)
_ESTIMATOR_FAULTS = (("GPS glitch", 1024), ("accelerometer error", 2048))


def _deg(rad: float) -> str:
    return f"{math.degrees(rad):+7.2f}°"


def _rows(w: Any) -> list[tuple[str, str]]:
    from vsqp_link.hil.watch import mode_name

    v = w.shown()
    rows: list[tuple[str, str]] = []
    others = w.others()
    heard = ", ".join(f"{o.system}:{o.component}" for o in others[:8])
    heard += f" and {len(others) - 8} more" if len(others) > 8 else ""
    traffic = f"{w.frames:,} frames ({w.rate_hz():.0f}/s)"
    if w.untracked:
        traffic += f", {w.untracked:,} from senders beyond the first {len(w.vehicles)}"
    if v is None:
        rows.append(("vehicle", f"none yet on {w.link.url}"))
        rows.append(("link", traffic + f"; CRC errors {w.link.stats.crc_errors}"))
        return rows
    hb = v.heartbeat
    from vsqp_link.logs.telemetry import DIALECT as D

    autopilot = D.enums["MAV_AUTOPILOT"].get(hb.autopilot)
    kind = D.enums["MAV_TYPE"].get(hb.type)
    armed = "ARMED" if hb.base_mode & D.MAV_MODE_FLAG_SAFETY_ARMED else "disarmed"
    name = autopilot.name.removeprefix("MAV_AUTOPILOT_") if autopilot else str(hb.autopilot)
    kind_name = kind.name.removeprefix("MAV_TYPE_").lower() if kind else str(hb.type)
    stale = w.stale(v)
    state = f"LOST: nothing heard for {stale:.0f} s" if stale else "heard"
    rows.append(
        (
            "vehicle",
            f"{v.system}:{v.component}  {name} {kind_name}  mode {mode_name(v)}  {armed}  {state}",
        )
    )
    rows += _motion_rows(v.last)
    rows += _health_rows(v.last)
    rows.append(("link", f"{traffic}, lost {v.lost:,} of its {v.frames + v.lost:,}"))
    if heard:
        rows.append(("also heard", heard))
    for severity, text in v.said:
        rows.append(("said", f"[{_SEVERITY[min(severity, 7)]}] {text}"))
    return rows


def _motion_rows(last: dict[str, Any]) -> list[tuple[str, str]]:
    """The attitude, the position (global, else local), the battery and the GPS fix, of
    the last messages heard of each."""
    from vsqp_link.logs.telemetry import DIALECT as D

    rows: list[tuple[str, str]] = []
    if "ATTITUDE" in last:
        a = last["ATTITUDE"]
        rows.append(("attitude", f"roll {_deg(a.roll)}  pitch {_deg(a.pitch)}  yaw {_deg(a.yaw)}"))
    if "GLOBAL_POSITION_INT" in last:
        g = last["GLOBAL_POSITION_INT"]
        rows.append(
            (
                "position",
                f"{g.lat / 1e7:.7f}, {g.lon / 1e7:.7f}  alt {g.alt / 1000:.1f} m "
                f"(relative {g.relative_alt / 1000:+.2f} m)",
            )
        )
    elif "LOCAL_POSITION_NED" in last:
        p = last["LOCAL_POSITION_NED"]
        rows.append(("position", f"N {p.x:+.2f}  E {p.y:+.2f}  D {p.z:+.2f} m (local)"))
    if "BATTERY_STATUS" in last or "SYS_STATUS" in last:
        b = last.get("BATTERY_STATUS")
        s = last.get("SYS_STATUS")
        volts = (
            b.voltages[0] / 1000
            if b is not None and b.voltages[0] != 65535
            else (
                s.voltage_battery / 1000 if s is not None and s.voltage_battery != 65535 else None
            )
        )
        held = b if b is not None else s
        assert held is not None  # (one of the two was heard)
        remaining = held.battery_remaining
        text = "voltage unknown" if volts is None else f"{volts:.2f} V"
        text += "" if remaining < 0 else f"  {remaining} %"
        rows.append(("battery", text))
    if "GPS_RAW_INT" in last:
        g = last["GPS_RAW_INT"]
        fix = D.enums["GPS_FIX_TYPE"].get(g.fix_type)
        fix_name = fix.name.removeprefix("GPS_FIX_TYPE_") if fix else str(g.fix_type)
        sats = "?" if g.satellites_visible == 255 else str(g.satellites_visible)
        rows.append(("GPS", f"{fix_name}, {sats} satellites"))
    return rows


def _health_rows(last: dict[str, Any]) -> list[tuple[str, str]]:
    """The sensors' health and what the estimator estimates, as last heard."""
    rows: list[tuple[str, str]] = []
    if "SYS_STATUS" in last:
        s = last["SYS_STATUS"]
        watched = s.onboard_control_sensors_present & s.onboard_control_sensors_enabled
        bad = [
            n for n, bit in _SENSORS if watched & bit and not s.onboard_control_sensors_health & bit
        ]
        rows.append(("health", "unhealthy: " + ", ".join(bad) if bad else "every sensor healthy"))
    if "ESTIMATOR_STATUS" in last:
        flags = last["ESTIMATOR_STATUS"].flags
        missing = [name for name, bit in _ESTIMATES if not flags & bit]
        faults = [name for name, bit in _ESTIMATOR_FAULTS if flags & bit]
        text = (
            "attitude, velocity and position estimated"
            if not missing
            else ("no " + ", ".join(missing))
        )
        rows.append(("estimator", text + ("; " + ", ".join(faults) if faults else "")))
    return rows


def _table(w: Any) -> Table:
    table = Table.grid(padding=(0, 2))
    table.add_column(style="bold")
    table.add_column()
    for key, value in _rows(w):
        table.add_row(key, value)
    return table


def watch(
    port: Annotated[
        str,
        typer.Option(
            help="The vehicle's telemetry: a MAVLink URL (udpin:127.0.0.1:14550 for PX4 "
            "SITL) or a serial port.",
            callback=_url,
        ),
    ],
    baud: Annotated[int, typer.Option(help="Serial baud rate.", callback=_BAUD)] = 57600,
    out_path: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Record every frame, raw and decoded, to this MCAP."),
    ] = None,
    live: _LiveOption = None,
    system: Annotated[
        int | None,
        typer.Option(help="The system id to show (default: the first heard).", callback=_SYSID),
    ] = None,
    duration: Annotated[
        float | None,
        typer.Option(help="Stop after this long \\[s] (default: Ctrl-C).", callback=_SECONDS),
    ] = None,
) -> None:
    """Watch a MAVLink vehicle live (listens only: it flies nothing).

    Its mode, arming, attitude, position, battery, GPS, health and messages; with --out,
    every frame recorded."""
    from vsqp_link.hil.link import open_link
    from vsqp_link.hil.watch import Watcher
    from vsqp_link.logs.live import LiveServer, parse_address
    from vsqp_link.logs.telemetry import DIALECT, TelemetryRecorder, all_channel_descriptions

    if out_path is not None:
        if out_path.suffix != ".mcap":
            raise ConfigError(f"--out {out_path}: the log is an MCAP file (name it .mcap)")
        output_file(out_path, "--out", MCAP_LOG, make_folders=True)
    with contextlib.ExitStack() as stack:
        link = open_link(port, baud, dialect=DIALECT, keep_unknown=True)
        stack.callback(link.close)
        recorder = None
        if out_path is not None:
            started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
            recorder = stack.enter_context(
                TelemetryRecorder(out_path, {"watch": {"port": port, "started": started}})
            )
        server = None
        if live is not None:
            host, live_port = parse_address(live)
            server = LiveServer(all_channel_descriptions(), host, live_port).start()
            stack.callback(server.close)
            if recorder is not None:
                recorder.live = server
        watcher = Watcher(link, recorder, system)
        stop = stack.enter_context(_stop_on_signals())
        err.print(f"vsqp-link watch: listening on {port}; Ctrl-C stops")
        interactive = sys.stdout.isatty()
        display = (
            stack.enter_context(
                Live(_table(watcher), console=out, refresh_per_second=4, transient=False)
            )
            if interactive
            else None
        )
        told: Any = None
        lost = False
        end = None if duration is None else time.monotonic() + duration
        last_draw = 0.0
        while not stop.is_set() and (end is None or time.monotonic() < end):
            watcher.poll(0.1)
            shown = watcher.shown()
            if shown is not None and shown is not told:
                told = shown
                err.print(f"vsqp-link watch: showing vehicle {shown.system}:{shown.component}")
            if shown is not None and (watcher.stale(shown) is not None) != lost:
                lost = not lost
                who = f"vehicle {shown.system}:{shown.component}"
                err.print(
                    f"vsqp-link watch: {who} lost: nothing heard for {watcher.stale(shown):.0f} s"
                    if lost
                    else f"vsqp-link watch: {who} heard again"
                )
            now = time.monotonic()
            if display is not None and now - last_draw >= 0.25:
                last_draw = now
                display.update(_table(watcher))
    elapsed = time.monotonic() - watcher.started
    shown = watcher.shown()
    who = "no vehicle" if shown is None else f"vehicle {shown.system}:{shown.component}"
    losses = "" if shown is None else f", {shown.lost:,} of its frames lost"
    line = f"watched {elapsed:.1f} s: {watcher.frames:,} frames, {who}{losses}"
    if recorder is not None:
        line += f"; {recorder.messages:,} messages recorded to {out_path}"
    if not interactive:
        for key, value in _rows(watcher):
            out.print(f"{key}: {value}")
    out.print(line)
