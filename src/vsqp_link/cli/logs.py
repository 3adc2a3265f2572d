"""``vsqp-link logs ...``: inspect, validate, repair, analyse and export MCAP logs."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from vsqp_link.airframe import (
    airframe_to_toml,
    parse_airframe,
)
from vsqp_link.cli._common import (
    MAX_RATE_HZ,
    _at_limit_note,
    _count,
    _cutoff,
    _cutoff_check,
    _optional,
    _print_table,
    _progress,
    _steps_read,
    _unsettled_note,
    logs_app,
    out,
)
from vsqp_link.errors import ConfigError


def _existing(path: Path) -> Path:
    if not path.is_file():
        raise ConfigError(f"{path}: no such log file")
    return path


@logs_app.command("info")
def logs_info(
    log: Annotated[Path, typer.Argument(help="MCAP file.")],
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Channels, message counts, duration, markers and metadata of a log."""
    from vsqp_link.logs.integrity import info

    i = info(_existing(log))
    if as_json:
        print(json.dumps(i.as_json()))
        return
    state = "valid" if i.valid else "NOT valid (run `vsqp-link logs check`)"
    out.print(f"{i.path}: {i.messages} messages over {i.duration_s:.3f} s, {state}")
    table = Table(title="channels")
    for col in ("topic", "schema", "encoding", "messages"):
        table.add_column(col, justify="right" if col == "messages" else "left")
    for c in i.channels:
        table.add_row(str(c["topic"]), str(c["schema"]), str(c["encoding"]), str(c["messages"]))
    out.print(table)
    for c in i.channels:
        if c.get("rounded"):
            out.print(f"{c['topic']}: each value rounded to the resolution its schema states")
    if i.markers:
        table = Table(title="markers")
        for col in ("time (s)", "kind", "controller", "sequence", "axis", "amplitude", "note"):
            table.add_column(col)
        for m in i.markers:
            amp = m.get("amplitude")
            table.add_row(
                f"{m['time_s']:.3f}",
                str(m.get("kind")),
                str(m.get("controller")),
                str(m.get("sequence")),
                str(m.get("axis") or ""),
                "" if amp is None else f"{amp:+g}",
                str(m.get("note") or ""),
            )
        out.print(table)
    if i.warnings:
        table = Table(title="warnings and errors")
        for col in ("time (s)", "level", "message"):
            table.add_column(col)
        for w in i.warnings:
            table.add_row(f"{w['time_s']:.3f}", str(w["level"]), str(w["message"]))
        out.print(table)
    for name, data in i.metadata.items():
        keys = ", ".join(k for k in data if k != "toml")
        out.print(f"metadata {name}: {keys}")


@logs_app.command("check")
def logs_check(
    log: Annotated[Path, typer.Argument(help="MCAP file.")],
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Validate a log (CRCs, summary, indexes); exit code 1 when it is not valid."""
    from vsqp_link.logs.integrity import check

    report = check(_existing(log))
    if as_json:
        print(json.dumps(report.as_json()))
    elif report.valid:
        print(
            f"{report.path}: valid, {report.summary_messages} messages in "
            f"{report.complete_chunks} chunks; CRCs, summary and index agree"
        )
    else:
        for problem in report.problems:
            print(f"{report.path}: {problem}")
        if report.truncated:
            print(f"recover with: vsqp-link logs recover {report.path} -o FIXED.mcap")
    if not report.valid:
        raise typer.Exit(1)


@logs_app.command("recover")
def logs_recover(
    log: Annotated[Path, typer.Argument(help="A truncated or damaged MCAP file.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="The valid MCAP to write.")],
) -> None:
    """Write every complete message of a truncated or damaged log to a valid MCAP."""
    from vsqp_link.logs.integrity import recover

    if output.resolve() == _existing(log).resolve():
        raise ConfigError("--output must differ from the log being recovered")
    done = recover(log, output)
    out.print(f"saved {done.saved} messages of {done.chunks} intact chunks to {output}")
    for line in done.describe():
        out.print(f"dropped: {line}")


@logs_app.command("import")
def logs_import(
    source: Annotated[Path, typer.Argument(help="A ground station's telemetry log (.tlog).")],
    output: Annotated[Path, typer.Option("--output", "-o", help="The MCAP to write.")],
) -> None:
    """A MAVProxy or QGroundControl telemetry log (.tlog) as an MCAP with the channels
    `vsqp-link watch` records."""
    from vsqp_link.logs.telemetry import import_tlog

    if source.suffix.lower() != ".tlog":
        raise ConfigError(
            f"{source}: not a .tlog; logs import reads MAVLink telemetry logs (MAVProxy's, "
            "QGroundControl's)"
        )
    if output.suffix != ".mcap":
        raise ConfigError(f"-o {output}: the log is an MCAP file (name it .mcap)")
    if output.resolve() == source.resolve():
        raise ConfigError("--output must differ from the file imported")
    with _progress(quiet=False) as bar:
        task = bar.add_task(f"importing {source.name}", total=None)
        frames = import_tlog(_existing(source), output, lambda n: bar.update(task, completed=n))
    out.print(f"imported {frames:,} frames of {source} to {output}")


@logs_app.command("analyze")
def logs_analyze(
    log: Annotated[Path, typer.Argument(help="MCAP file of vsqp-link.")],
    cutoff: Annotated[
        str,
        typer.Option(
            help="Zero-phase post-filter cut-off \\[rad/s], or 'none'.",
            callback=_cutoff_check("rad/s", math.pi * MAX_RATE_HZ),
        ),
    ] = "40",
    axis: Annotated[str | None, typer.Option(help="Only steps on this axis.")] = None,
    controller: Annotated[str | None, typer.Option(help="Only this controller.")] = None,
    compare: Annotated[
        Path | None,
        typer.Option(
            help="A log whose INDI steps the coupling is held against, where this "
            "log has none (a PX4 flight against yaw-rate-step, say)."
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Step statistics over repetitions: mean, std, rise, overshoot, settling, coupling."""
    from vsqp_link.logs.analyze import analyze_log
    from vsqp_link.logs.reader import read_warnings

    with _progress(quiet=as_json) as bar:
        stats = analyze_log(
            _existing(log),
            _cutoff(cutoff, "rad/s"),
            axis,
            controller,
            _steps_read(bar),
            None if compare is None else _existing(compare),
        )
    # what went wrong in the runs (a failsafe, a late reference) changes what the steps show
    warned = read_warnings(log)
    if as_json:
        steps = [s.as_json() for s in stats]
        print(json.dumps({"log": str(log), "steps": steps, "warnings": warned}))
        return
    headers = (
        "controller",
        "sequence",
        "axis",
        "step",
        "reps",
        "rise (ms)",
        "overshoot",
        "settling (ms)",
        "peak a_z",
        "std",
        "/ INDI",
    )
    rows: list[tuple[str, ...]] = []
    for s in stats:
        rise = _optional(None if s.rise_time_s is None else s.rise_time_s * 1e3, ".1f")
        if s.rise_time_std_s is not None:
            rise += f" +/- {s.rise_time_std_s * 1e3:.1f}"
        rows.append(
            (
                s.controller,
                s.sequence,
                s.axis,
                f"{s.amplitude:+g}",
                str(s.repetitions),
                rise,
                _optional(s.overshoot, ".1%"),
                "-" if s.settling_time_s is None else f"{s.settling_time_s * 1e3:.0f}",
                f"{s.peak_mean['a_z']:+.4f}",
                _optional(s.peak_std["a_z"], ".4f"),
                _optional(s.peak_az_ratio_to_indi, ".3f"),
            )
        )
    _print_table(f"{log}: steps (post-filter {cutoff} rad/s, zero phase)", headers, rows)
    for s in stats:
        if s.at_limit_fraction:
            out.print(
                _at_limit_note(
                    s.controller, s.axis, s.amplitude, s.at_limit_fraction, s.repetitions
                )
            )
        if s.unsettled_repetitions:
            out.print(
                _unsettled_note(
                    s.controller,
                    s.axis,
                    s.amplitude,
                    s.unsettled_repetitions,
                    s.repetitions,
                    s.start_offset_max,
                )
            )
    if warned:
        first, level = warned[0], str(warned[0]["level"])
        if len(warned) == 1:
            what, them = f"{'an' if level[0] in 'aeiou' else 'a'} {level}", "it"
        else:
            what, them = f"{len(warned)} warnings and errors, the first", "them"
        out.print(
            f"note: {what} in this log's runs, at {first['time_s']:.3f} s: "
            f"{first['message']}; `vsqp-link logs info {log}` lists {them}"
        )


@logs_app.command("plot")
def logs_plot(
    log: Annotated[Path, typer.Argument(help="MCAP file of vsqp-link.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Folder for the PNGs.")],
    cutoff: Annotated[
        str,
        typer.Option(
            help="Post-filter cut-off \\[rad/s] or 'none'.",
            callback=_cutoff_check("rad/s", math.pi * MAX_RATE_HZ),
        ),
    ] = "40",
) -> None:
    """Figures like the paper's Fig. 6, 7, 10, 11: mean and +/- 1 std per controller."""
    from vsqp_link.analysis import plots
    from vsqp_link.logs.analyze import analyze_log

    with _progress(quiet=False) as bar:
        stats = analyze_log(_existing(log), _cutoff(cutoff, "rad/s"), progress=_steps_read(bar))
    try:
        output.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--output: cannot create {output}: {exc.strerror}") from None
    groups: dict[tuple[str, str, float], list] = {}
    for s in stats:
        groups.setdefault((s.sequence, s.axis, s.amplitude), []).append(s)
    for (seq, ax, amp), group in groups.items():
        reps = max(g.repetitions for g in group)
        fig = plots.repetitions(
            group,
            f"{seq}: {ax} step {amp:+g}, {_count(reps, 'repetition')}, post-filter {cutoff} rad/s",
        )
        target = output / f"{seq}-{ax}{'' if amp >= 0 else '-neg'}.png"
        fig.savefig(target, dpi=110)
        out.print(f"wrote {target}")


@logs_app.command("export")
def logs_export(
    log: Annotated[Path, typer.Argument(help="MCAP file.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Folder (csv) or .npz file.")],
    fmt: Annotated[str, typer.Option("--format", help="csv or npz.")] = "csv",
    channels: Annotated[
        list[str] | None, typer.Option("--channels", help="Topics to export; repeat.")
    ] = None,
) -> None:
    """The log's channels as columns (one CSV per channel, or one .npz)."""
    from vsqp_link.logs.export import export

    names = [c for item in channels or [] for c in item.split(",") if c]
    for path in export(_existing(log), output, fmt, names or None):
        out.print(f"wrote {path}")


@logs_app.command("identify")
def logs_identify(
    log: Annotated[Path, typer.Argument(help="MCAP file with actuator steps (motor-test).")],
    asymmetric: Annotated[
        bool, typer.Option("--asymmetric", help="Fit spin-up and spin-down separately.")
    ] = False,
    write_airframe: Annotated[
        Path | None, typer.Option(help="Write the log's airframe with the fitted values.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """First-order corner frequency of each actuator, least squares over all its steps."""
    from vsqp_link.analysis.identify import fit_first_order
    from vsqp_link.logs.reader import read_metadata, read_topic

    _existing(log)
    meta = read_metadata(log)
    if "airframe" not in meta:
        raise ConfigError(f"{log}: no airframe metadata: not a vsqp-link log")
    af = parse_airframe(meta["airframe"]["toml"], source=f"{log} (airframe metadata)")
    times, msgs = read_topic(log, "/vsqp/actuators")
    if not msgs:
        raise ConfigError(f"{log}: no /vsqp/actuators messages to identify from")
    commands = np.array([m["command_pprz"] for m in msgs], dtype=float)
    measured = np.array([m.get("measured_pprz", [np.nan]) for m in msgs], dtype=float)
    if measured.shape != commands.shape or not np.all(np.isfinite(measured)):
        raise ConfigError(f"{log}: the log has no measured motor state (measured_pprz)")
    # every run starts from hover again: the fit's recursion must too
    marker_times, markers = read_topic(log, "/vsqp/markers")
    run_starts = marker_times[[m.get("kind") == "run_start" for m in markers]] * 1e-9
    fits = fit_first_order(
        times * 1e-9, commands, measured, [m.name for m in af.motors], asymmetric, run_starts
    )
    if write_airframe is not None:
        motors = tuple(
            dataclasses.replace(
                m,
                corner_frequency_rad_s=f.corner_frequency_rad_s,
                spin_up_rad_s=f.spin_up_rad_s if asymmetric else m.spin_up_rad_s,
                spin_down_rad_s=f.spin_down_rad_s if asymmetric else m.spin_down_rad_s,
            )
            for m, f in zip(af.motors, fits, strict=True)
        )
        fitted = dataclasses.replace(af, motors=motors)
        text = airframe_to_toml(fitted, f"{af.name}, corner frequencies identified from {log}")
        try:
            write_airframe.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise ConfigError(
                f"--write-airframe: cannot write {write_airframe}: {exc.strerror}"
            ) from None
    if as_json:
        print(json.dumps({"log": str(log), "actuators": [f.as_json() for f in fits]}))
        return
    table = Table(title=f"{log}: first-order fits ({len(times)} samples)")
    for col in ("actuator", "corner (rad/s)", "95 % CI", "spin-up", "spin-down", "rms (pprz)"):
        table.add_column(col, justify="right")
    for f in fits:
        table.add_row(
            f.actuator,
            f"{f.corner_frequency_rad_s:.3f}",
            f"+/- {f.corner_frequency_ci95:.3f}",
            "-" if f.spin_up_rad_s is None else f"{f.spin_up_rad_s:.3f} +/- {f.spin_up_ci95:.3f}",
            "-"
            if f.spin_down_rad_s is None
            else f"{f.spin_down_rad_s:.3f} +/- {f.spin_down_ci95:.3f}",
            f"{f.residual_rms_pprz:.2f}",
        )
    out.print(table)
    differ = [f.actuator for f in fits if f.phases_differ]
    if differ and not asymmetric:
        out.print(
            f"note: spin-up and spin-down differ ({', '.join(differ)}): a single corner "
            "frequency is a compromise between them, and its interval understates its "
            "error; --asymmetric fits both"
        )
    if write_airframe is not None:
        out.print(f"wrote {write_airframe}")
