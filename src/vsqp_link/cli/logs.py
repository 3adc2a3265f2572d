"""``vsqp-link logs ...``: inspect, validate, repair, analyse and export MCAP logs."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from vsqp_link.airframe import (
    MAX_RATE_HZ,
    Airframe,
    airframe_to_toml,
    parse_airframe,
)
from vsqp_link.analysis.repetitions import Comparison, StepStatistics
from vsqp_link.cli._common import (
    _airframe,
    _at_limit_note,
    _count,
    _cutoff,
    _cutoff_check,
    _in_range,
    _optional,
    _print_table,
    _progress,
    _save_figure,
    _steps_read,
    _unsettled_note,
    out,
)
from vsqp_link.cli._paths import (
    MCAP_LOG,
    NPZ_ARCHIVE,
    TOML_TEXT,
    file_name_part,
    input_file,
    output_file,
    output_folder,
    write_output,
)
from vsqp_link.errors import ConfigError
from vsqp_link.logs.schemas import ACTUATORS, MARKERS, MOTOR_COMMANDS, MOTOR_STATES
from vsqp_link.signals import MarkerKind


def _existing(path: Path) -> Path:
    return input_file(path, "log file")


_ULOG_SUFFIX = ".ulg"


@contextmanager
def _mcap_of(
    log: Path, airframe: Path | None = None, rpm_at_full: float | None = None
) -> Iterator[Path]:
    """``log`` itself, or where it is a PX4 ULog, its import (``logs import``) in a
    folder that goes with the command."""
    from vsqp_link.logs.ulog import import_ulog, is_ulog

    _existing(log)
    if log.suffix.lower() != _ULOG_SUFFIX and not is_ulog(log):
        yield log
        return
    af, _ = _airframe(airframe)
    with tempfile.TemporaryDirectory(prefix="vsqp-ulog-") as folder:
        target = Path(folder) / f"{log.stem}.mcap"
        import_ulog(log, target, af, rpm_at_full)
        try:
            yield target
        except ConfigError as exc:  # said of the file the user named, not of the import
            raise ConfigError(str(exc).replace(str(target), str(log))) from None


_RPM_AT_FULL = typer.Option(
    help="Of a PX4 ULog: the motors' speed at full command \\[rpm], which maps its ESC "
    "telemetry (esc_status) to motor states.",
    callback=_in_range(above=0, hi=1e6),
)
_ULOG_AIRFRAME = typer.Option(
    "--airframe",
    "-a",
    help="Of a PX4 ULog: the airframe whose units its motor commands take (default: VSQP).",
)


_MARKERS_SHOWN = 200
"""Markers ``logs info`` lists in its table: the first and last half of them (a long
plan's log has tens of thousands; ``--json`` gives all)."""


def logs_info(
    log: Annotated[Path, typer.Argument(help="MCAP file, or a PX4 ULog.")],
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Channels, message counts, duration, markers and metadata of a log."""
    from vsqp_link.logs.integrity import info

    with _mcap_of(log) as mcap:
        i = dataclasses.replace(info(mcap), path=str(log))
    if as_json:
        for piece in i.iter_json():
            sys.stdout.write(piece)
        sys.stdout.write("\n")
        return
    state = "valid" if i.valid else "NOT valid (run `vsqp-link logs check`)"
    out.print(f"{i.path}: {i.messages} messages over {i.duration_s:.3f} s, {state}")
    imported = i.metadata.get("import", {})
    if imported.get("format") == "ulog":
        px4 = i.metadata.get("px4", {})
        version = px4.get("version") or px4.get("ver_sw", "?")[:12]
        out.print(
            f"from PX4: the ULog {imported.get('source')} (PX4 {version}, "
            f"{px4.get('ver_hw', '?')}), imported; no truth, no law's internals"
        )
        for note in json.loads(imported.get("notes", "[]")):
            out.print(f"note: {note}")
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
        shown = _MARKERS_SHOWN // 2
        few = len(i.markers) <= _MARKERS_SHOWN
        for k, m in enumerate(i.markers if few else [*i.markers[:shown], *i.markers[-shown:]]):
            if not few and k == shown:
                more = len(i.markers) - 2 * shown
                table.add_row("...", *[""] * 5, f"{more} more markers: logs info --json lists all")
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
        out.print(
            f"{report.path}: valid, {report.summary_messages} messages in "
            f"{report.complete_chunks} chunks; CRCs, summary and index agree"
        )
    else:
        for problem in report.problems:
            out.print(f"{report.path}: {problem}")
        if report.truncated:
            out.print(f"recover with: vsqp-link logs recover {report.path} -o FIXED.mcap")
    if not report.valid:
        raise typer.Exit(1)


def logs_recover(
    log: Annotated[Path, typer.Argument(help="A truncated or damaged MCAP file.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="The valid MCAP to write.")],
) -> None:
    """Write every complete message of a truncated or damaged log to a valid MCAP."""
    from vsqp_link.logs.integrity import recover

    output_file(output, "--output", MCAP_LOG, [_existing(log)])
    done = recover(log, output)
    out.print(f"saved {done.saved} messages of {done.chunks} intact chunks to {output}")
    for line in done.describe():
        out.print(f"dropped: {line}")


def logs_import(
    source: Annotated[
        Path, typer.Argument(help="A PX4 flight log (.ulg) or a ground station's (.tlog).")
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="The MCAP to write.")],
    airframe: Annotated[Path | None, _ULOG_AIRFRAME] = None,
    rpm_at_full: Annotated[float | None, _RPM_AT_FULL] = None,
    partial: Annotated[
        bool,
        typer.Option(
            "--partial", help="Of a ULog cut short: import the whole messages before the cut."
        ),
    ] = False,
) -> None:
    """A PX4 flight log (.ulg) or a telemetry log (.tlog) as an MCAP log.

    A .ulg becomes the project's channels (docs/logs.md); a MAVProxy or QGroundControl
    .tlog becomes what `vsqp-link watch` records."""
    from vsqp_link.logs.telemetry import import_tlog
    from vsqp_link.logs.ulog import import_ulog, is_ulog

    _existing(source)
    ulog = source.suffix.lower() == _ULOG_SUFFIX or is_ulog(source)
    if not ulog and source.suffix.lower() != ".tlog":
        raise ConfigError(
            f"{source}: neither a PX4 ULog (.ulg) nor a telemetry log (.tlog), the logs "
            "`logs import` reads"
        )
    if output.suffix != ".mcap":
        raise ConfigError(f"-o {output}: the log is an MCAP file (name it .mcap)")
    output_file(output, "--output", MCAP_LOG, [source, airframe], make_folders=True)
    if ulog:
        af, _ = _airframe(airframe)
        with _progress(quiet=False) as bar:
            task = bar.add_task(f"importing {source.name}", total=None)
            done = import_ulog(
                source,
                output,
                af,
                rpm_at_full,
                partial,
                lambda stage: bar.update(task, description=f"{stage} {source.name}"),
            )
        out.print(
            f"imported {done.messages:,} messages over {done.duration_s:.1f} s of {source} "
            f"to {output}: {_count(done.steps, 'step')} found in the rate setpoints"
        )
        for topic, c in done.channels.items():
            out.print(f"  {topic}: {c['px4_topic']}, {c['messages']:,} at {c['rate_hz']:g} Hz")
        for note in done.notes:
            out.print(f"note: {note}")
        return
    with _progress(quiet=False) as bar:
        task = bar.add_task(f"importing {source.name}", total=None)
        frames = import_tlog(source, output, lambda n: bar.update(task, completed=n))
    out.print(f"imported {frames:,} frames of {source} to {output}")


def logs_analyze(
    log: Annotated[Path, typer.Argument(help="MCAP file of vsqp-link, or a PX4 ULog.")],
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
            help="Another log of the same steps (a PX4 flight against its bridge log or "
            "a loopback run): each step beside it, and the coupling held against its "
            "INDI steps where this log has none."
        ),
    ] = None,
    airframe: Annotated[Path | None, _ULOG_AIRFRAME] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Step statistics over repetitions: mean, std, rise, overshoot, settling, coupling."""
    from vsqp_link.analysis.repetitions import (
        compare_steps,
        explain_peak_az_ratios,
    )
    from vsqp_link.logs.analyze import analyze_pair
    from vsqp_link.logs.reader import read_warnings

    with contextlib.ExitStack() as files:
        mcap = files.enter_context(_mcap_of(log, airframe))
        other = None if compare is None else files.enter_context(_mcap_of(compare, airframe))
        with _progress(quiet=as_json) as bar:
            stats, against = analyze_pair(
                mcap, other, _cutoff(cutoff, "rad/s"), axis, controller, _steps_read(bar)
            )
        # what went wrong in the runs (a failsafe, a late reference) changes what the
        # steps show
        warned = read_warnings(mcap)
    stats = explain_peak_az_ratios(stats, against if compare is not None else None)
    compared = compare_steps(stats, against)
    if as_json:
        steps = [s.as_json() for s in stats]
        body: dict[str, object] = {"log": str(log), "steps": steps, "warnings": warned}
        if compare is not None:
            body["compared"] = [c.as_json() for c in compared]
        print(json.dumps(body))
        return
    _print_steps(log, stats, cutoff)
    if compare is not None:
        _print_compared(log, compare, compared)
    _print_step_notes(stats)
    if warned:
        _print_warned(log, warned)


def _print_steps(log: Path, stats: list[StepStatistics], cutoff: str) -> None:
    """The steps' table: a row per controller, axis and amplitude over its repetitions;
    the coupling ratio to INDI where INDI's peak is resolved (a note where not)."""
    from vsqp_link.analysis.repetitions import NO_RATIO_UNRESOLVED, unresolved_note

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
        "of mean",
        "/ INDI",
    )
    rows: list[tuple[str, ...]] = []
    unresolved: dict[tuple[str, float], float] = {}
    for s in stats:
        ratio = _optional(s.peak_az_ratio_to_indi, ".3f")
        if s.peak_az_ratio_reason == NO_RATIO_UNRESOLVED and s.reference_peak_az is not None:
            ratio = "n/a"
            unresolved.setdefault((s.axis, s.amplitude), s.reference_peak_az)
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
                f"{s.peak_of_mean['a_z']:+.4f}",
                ratio,
            )
        )
    _print_table(f"{log}: steps (post-filter {cutoff} rad/s, zero phase)", headers, rows)
    if unresolved:
        out.print(unresolved_note([(a, amp, ref) for (a, amp), ref in unresolved.items()]))


def _print_step_notes(stats: list[StepStatistics]) -> None:
    """A note for each step held at a command limit or unsettled in a repetition."""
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


def _print_warned(log: Path, warned: list[dict[str, object]]) -> None:
    """A note on what went wrong in the log's runs (a failsafe, a late reference): it
    changes what the steps show."""
    first, level = warned[0], str(warned[0]["level"])
    if len(warned) == 1:
        what, them = f"{'an' if level[0] in 'aeiou' else 'a'} {level}", "it"
    else:
        what, them = f"{len(warned)} warnings and errors, the first", "them"
    out.print(
        f"note: {what} in this log's runs, at {first['time_s']:.3f} s: "
        f"{first['message']}; `vsqp-link logs info {log}` lists {them}"
    )


def _print_compared(log: Path, compare: Path, compared: list[Comparison]) -> None:
    """The steps of ``log`` beside the same steps of ``compare``."""
    if not compared:
        out.print(f"note: {compare} has none of the steps of {log} (same axis and amplitude)")
        return
    rows: list[tuple[str, ...]] = []
    for c in compared:
        diff = c.rise_time_difference_s
        rows.append(
            (
                f"{c.axis} {c.amplitude:+g}",
                f"{c.controller} ({c.repetitions})",
                f"{c.other_controller} ({c.other_repetitions})",
                _optional(None if c.rise_time_s is None else c.rise_time_s * 1e3, ".1f"),
                _optional(
                    None if c.other_rise_time_s is None else c.other_rise_time_s * 1e3, ".1f"
                ),
                "-" if diff is None else f"{diff * 1e3:+.1f}",
                f"{c.peak_of_mean_az:+.4f}",
                f"{c.other_peak_of_mean_az:+.4f}",
                "n/a"
                if c.peak_az_ratio is None and c.axis != "a_z"
                else _optional(c.peak_az_ratio, ".2f"),
            )
        )
    headers = (
        "step",
        "this log",
        "compared",
        "rise (ms)",
        "compared",
        "difference",
        "peak a_z of mean",
        "compared",
        "ratio",
    )
    _print_table(f"{log} against {compare}", headers, rows)
    unresolved = {
        (c.axis, c.amplitude): c.other_peak_of_mean_az
        for c in compared
        if c.peak_az_ratio is None and c.axis != "a_z"
    }
    if unresolved:
        from vsqp_link.analysis.repetitions import unresolved_note

        refs = [(a, amp, ref) for (a, amp), ref in unresolved.items()]
        out.print(unresolved_note(refs, "the compared log's mean"))


def logs_plot(
    log: Annotated[Path, typer.Argument(help="MCAP file of vsqp-link, or a PX4 ULog.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Folder for the PNGs.")],
    cutoff: Annotated[
        str,
        typer.Option(
            help="Post-filter cut-off \\[rad/s] or 'none'.",
            callback=_cutoff_check("rad/s", math.pi * MAX_RATE_HZ),
        ),
    ] = "40",
    airframe: Annotated[Path | None, _ULOG_AIRFRAME] = None,
) -> None:
    """Figures like the paper's Fig. 6, 7, 10, 11: mean and +/- 1 std per controller."""
    from vsqp_link.analysis import plots
    from vsqp_link.logs.analyze import analyze_log

    output_folder(output, "--output", [_existing(log), airframe])
    with _mcap_of(log, airframe) as mcap, _progress(quiet=False) as bar:
        stats = analyze_log(mcap, _cutoff(cutoff, "rad/s"), progress=_steps_read(bar))
    try:
        output.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--output {output}: cannot make it: {exc.strerror}") from None
    groups: dict[tuple[str, str, float], list[StepStatistics]] = {}
    for s in stats:
        groups.setdefault((s.sequence, s.axis, s.amplitude), []).append(s)
    for (seq, ax, amp), group in groups.items():
        reps = max(g.repetitions for g in group)
        fig = plots.repetitions(
            group,
            f"{seq}: {ax} step {amp:+g}, {_count(reps, 'repetition')}, post-filter {cutoff} rad/s",
        )
        # (the name from the log: no separator takes it out of the folder)
        target = output / f"{file_name_part(seq)}-{ax}{'' if amp >= 0 else '-neg'}.png"
        out.print(f"wrote {_save_figure(fig, target, 110, '--output', [log, airframe])}")


def logs_export(
    log: Annotated[Path, typer.Argument(help="MCAP file, or a PX4 ULog.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Folder (csv) or .npz file.")],
    fmt: Annotated[str, typer.Option("--format", help="csv or npz.")] = "csv",
    channels: Annotated[
        list[str] | None, typer.Option("--channels", help="Topics to export; repeat.")
    ] = None,
    airframe: Annotated[Path | None, _ULOG_AIRFRAME] = None,
) -> None:
    """The log's channels as columns (one CSV per channel, or one .npz)."""
    from vsqp_link.logs.export import export

    names = [c for item in channels or [] for c in item.split(",") if c]
    inputs = [_existing(log), airframe]
    if fmt == "csv":
        output_folder(output, "--output", inputs)
    elif fmt == "npz":  # (export adds the extension)
        npz = output if output.suffix == ".npz" else output.with_suffix(".npz")
        output_file(npz, "--output", NPZ_ARCHIVE, inputs, make_folders=True)
    with _mcap_of(log, airframe) as mcap:
        done = export(mcap, output, fmt, names or None)
    for path in done.written:
        out.print(f"wrote {path}")
    if done.skipped:
        out.print(f"skipped {', '.join(done.skipped)}: no decoder for their encoding or schema")


def _flight_motors(
    log: Path, mcap: Path, meta: dict[str, dict[str, str]], af: Airframe
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times [ns], commands and measured states of a flight controller's log: at the
    measurements' times, each with the command last sent before it (the ESC holds it)."""
    from vsqp_link.logs.reader import read_topic
    from vsqp_link.px4_params import LOG_PROFILE

    t_state, states = read_topic(mcap, MOTOR_STATES)
    if not states:
        why = "; ".join(n for n in json.loads(meta["import"].get("notes", "[]")) if "motor" in n)
        raise ConfigError(f"{log}: no measured motor state ({why or 'no esc_status'})")
    t_cmd, cmds = read_topic(mcap, MOTOR_COMMANDS)
    if not cmds:
        raise ConfigError(f"{log}: no motor commands (actuator_motors) to identify from")
    fastest = max(m.corner_frequency_rad_s for m in af.motors)
    for what, t in (("esc_status", t_state), ("actuator_motors", t_cmd)):
        rate = 1e9 / float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        if rate < fastest:  # the state would settle between two samples
            raise ConfigError(
                f"{log}: {what} is logged at {rate:.0f} Hz, too coarse to identify motors "
                f"of {fastest:g} rad/s (it needs {fastest:.0f} Hz: one sample per time "
                f"constant); SDLOG_PROFILE {LOG_PROFILE} logs it at the rate it is published"
            )
    command = np.array([m["command_pprz"] for m in cmds], dtype=float)
    measured = np.array([m["measured_pprz"] for m in states], dtype=float)
    last = np.searchsorted(t_cmd, t_state, side="right") - 1
    keep = (last >= 0) & np.all(np.isfinite(command[np.maximum(last, 0)]), axis=1)
    return t_state[keep], command[last[keep]], measured[keep]


def logs_identify(
    log: Annotated[
        Path,
        typer.Argument(help="MCAP file with actuator steps (motor-test), or a PX4 ULog."),
    ],
    asymmetric: Annotated[
        bool, typer.Option("--asymmetric", help="Fit spin-up and spin-down separately.")
    ] = False,
    write_airframe: Annotated[
        Path | None, typer.Option(help="Write the log's airframe with the fitted values.")
    ] = None,
    airframe: Annotated[Path | None, _ULOG_AIRFRAME] = None,
    rpm_at_full: Annotated[float | None, _RPM_AT_FULL] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """First-order corner frequency of each actuator, least squares over all its steps."""
    from vsqp_link.analysis.identify import fit_first_order
    from vsqp_link.logs.reader import read_metadata, read_topic

    if write_airframe is not None:
        output_file(write_airframe, "--write-airframe", TOML_TEXT, [_existing(log), airframe])
    with _mcap_of(log, airframe, rpm_at_full) as mcap:
        meta = read_metadata(mcap, ["airframe", "import"])
        if "airframe" not in meta:
            raise ConfigError(f"{log}: no airframe metadata: not a vsqp-link log")
        af = parse_airframe(meta["airframe"]["toml"], source=f"{log} (airframe metadata)")
        if meta.get("import", {}).get("format") == "ulog":
            times, commands, measured = _flight_motors(log, mcap, meta, af)
        else:
            times, msgs = read_topic(mcap, ACTUATORS)
            if not msgs:
                raise ConfigError(f"{log}: no {ACTUATORS} messages to identify from")
            commands = np.array([m["command_pprz"] for m in msgs], dtype=float)
            measured = np.array([m.get("measured_pprz", [np.nan]) for m in msgs], dtype=float)
            if measured.shape != commands.shape or not np.all(np.isfinite(measured)):
                raise ConfigError(f"{log}: the log has no measured motor state (measured_pprz)")
        # every run starts from hover again: the fit's recursion must too
        marker_times, markers = read_topic(mcap, MARKERS)
    run_starts = marker_times[[m.get("kind") == MarkerKind.RUN_START for m in markers]] * 1e-9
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
        write_output(write_airframe, text.encode("utf-8"), "--write-airframe")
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
