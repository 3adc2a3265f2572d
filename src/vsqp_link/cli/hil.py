"""``vsqp-link hil``: fly the simulated VSQP against a flight controller, record MCAP."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.progress import Progress, TaskID
from rich.table import Table

from vsqp_link.airframe import (
    Airframe,
)
from vsqp_link.analysis.repetitions import (
    NO_RATIO_UNRESOLVED,
    StepSummary,
    summarize_steps,
    unresolved_note,
)
from vsqp_link.analysis.steps import HoverResult
from vsqp_link.cli._common import (
    _BAUD,
    _RATE_HZ,
    _SECONDS,
    _SYSID,
    _airframe,
    _AllocationOption,
    _AndiGainOption,
    _CutoffOption,
    _fail,
    _FilterOption,
    _in_range,
    _kinds,
    _law_config,
    _live_server,
    _LiveOption,
    _mean_std_text,
    _OuterLoopsOption,
    _print_holds_and_limits,
    _print_timeline,
    _progress,
    _RtPriorityOption,
    _spin_s,
    _SpinOption,
    _stop_on_signals,
    _url,
    _warn,
    _with_rate,
    err,
    out,
)
from vsqp_link.cli._paths import MCAP_LOG, file_name_part, input_file, output_file
from vsqp_link.control import (
    ActuatorGain,
    Allocation,
    ControllerConfig,
    ControllerKind,
    FilterForm,
    LawName,
)
from vsqp_link.errors import ConfigError
from vsqp_link.hil.bridge import RunOutcome, WholeTickSink
from vsqp_link.hil.link import is_serial, load_signing_key
from vsqp_link.hil.mavlink_fc import Failsafe, HilSettings, MavlinkFlightController
from vsqp_link.hil.priority import ClockMode
from vsqp_link.hil.protocol import Dialect
from vsqp_link.hil.runs import (
    SERVE_S,
    HilOptions,
    HilResult,
    Session,
    SessionResult,
    check_duration,
    check_plan_link,
    flown_and_disarmed,
    link_rates,
    run_ended,
)
from vsqp_link.plans import Plan, plan_to_toml, resolve_plan
from vsqp_link.plant import ActuatorModel, ImuConfig, PlantConfig
from vsqp_link.signals import Marker, MarkerKind
from vsqp_link.timeline import Timeline

if TYPE_CHECKING:
    from vsqp_link.logs.live import LiveServer, LiveStats


def hil(
    sequence: Annotated[
        str | None,
        typer.Option(
            "--sequence",
            "-s",
            help="Built-in sequence name or a TOML file (default: yaw-step; with PX4, "
            "none: the bridge serves as PX4's simulator until stopped).",
        ),
    ] = None,
    controller: Annotated[
        list[str] | None,
        typer.Option("--controller", "-c", help="andi, indi or ll-indi; repeat for several."),
    ] = None,
    airframe: Annotated[
        Path | None, typer.Option("--airframe", "-a", help="Airframe TOML (default: VSQP).")
    ] = None,
    out_path: Annotated[
        Path | None, typer.Option("--out", "-o", help="MCAP file (default: logs/...).")
    ] = None,
    exact_log: Annotated[
        bool,
        typer.Option(
            "--exact-log",
            help="Keep every value of the log's ticks as float32 holds it, not rounded to "
            "the resolution its schema gives (a log about 1.6 times as large).",
        ),
    ] = False,
    seed: Annotated[int, typer.Option(min=0, help="Seed of every random source.")] = 0,
    realtime: Annotated[
        bool,
        typer.Option(
            "--realtime/--lockstep",
            help="Pace to the wall clock; lockstep (default) steps the plant once per "
            "answer (loopback: as fast as it can).",
        ),
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    port: Annotated[
        str | None,
        typer.Option(
            "--port",
            "-p",
            help="Flight controller: serial device, or udpin:/udpout:/tcp:/tcpin:HOST:PORT. "
            "Without it, the laws run in-process (loopback).",
            callback=_url,
        ),
    ] = None,
    baud: Annotated[int, typer.Option(help="Serial baud rate.", callback=_BAUD)] = 921600,
    rate: Annotated[
        float | None,
        typer.Option(
            help="Sensor (tick) rate [Hz]; default: the airframe's control rate.",
            callback=_RATE_HZ,
        ),
    ] = None,
    signing_key: Annotated[
        Path | None,
        typer.Option(help="MAVLink 2 signing key file (64 hex digits, or a passphrase)."),
    ] = None,
    gcs: Annotated[
        str | None,
        typer.Option(
            help="Show the vehicle to a ground station at this URL (with --port, the "
            "flight controller's own traffic; without, the loopback's).",
            callback=_url,
        ),
    ] = None,
    offboard: Annotated[
        str,
        typer.Option(
            help="PX4's API link, where a sequence that takes off flies PX4 through "
            "offboard setpoints (PX4 SITL streams it to UDP 14540).",
            callback=_url,
        ),
    ] = "udpin:127.0.0.1:14540",
    timeout: Annotated[
        float,
        typer.Option(
            help="Flight controller silence before the failsafe \\[s].", callback=_SECONDS
        ),
    ] = 0.5,
    failsafe: Annotated[
        Failsafe, typer.Option(help="While silent: cut the motors, or hold (then cut).")
    ] = Failsafe.CUT,
    hold: Annotated[
        float,
        typer.Option(help="How long --failsafe hold holds \\[s].", callback=_in_range(0, 1e7)),
    ] = 1.0,
    lost_after: Annotated[
        float | None,
        typer.Option(
            help="How long the failsafe waits for a silent flight controller to come back "
            "before the run ends (exit 4) \\[s] (default: --hold).",
            callback=_in_range(above=0, hi=1e7),
        ),
    ] = None,
    fc_sysid: Annotated[
        int, typer.Option(help="The flight controller's system id.", callback=_SYSID)
    ] = 1,
    fc: Annotated[
        Dialect,
        typer.Option(
            "--fc",
            help="What the flight controller speaks: PX4's simulator contract, the VSQP "
            "protocol, or auto (from its HEARTBEAT).",
        ),
    ] = Dialect.AUTO,
    duration: Annotated[
        float | None,
        typer.Option(
            help="With PX4 and no --sequence: serve this long \\[s of simulated time].",
            callback=_SECONDS,
        ),
    ] = None,
    connect_timeout: Annotated[
        float,
        typer.Option(
            help="How long to wait for the flight controller to be heard \\[s].",
            callback=_SECONDS,
        ),
    ] = 30.0,
    rt_priority: _RtPriorityOption = 10,
    spin_us: _SpinOption = None,
    live: _LiveOption = None,
    compare: Annotated[
        Path | None,
        typer.Option(
            help="A log whose INDI steps the coupling is held against, where this run "
            "flies none (PX4's px4-yaw-step against a yaw-rate-step log, say).",
        ),
    ] = None,
    live_wait: Annotated[
        float | None,
        typer.Option(
            help="With --live: before the first tick, wait up to this long for a client "
            "to subscribe \\[s].",
            callback=_SECONDS,
        ),
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print the timeline (and link budget); fly nothing.")
    ] = False,
    yes: Annotated[
        bool, typer.Option("--yes", "-y", help="No confirmation before flying real hardware.")
    ] = False,
    filter_form: _FilterOption = FilterForm.COMPLEMENTARY,
    cutoff: _CutoffOption = "20",
    allocation: _AllocationOption = Allocation.PINV,
    andi_gain: _AndiGainOption = ActuatorGain.ZOH,
    actuators: Annotated[
        ActuatorModel, typer.Option(help="Plant motors: first-order or realistic.")
    ] = ActuatorModel.FIRST_ORDER,
    noise: Annotated[
        bool,
        typer.Option(
            "--noise/--no-noise",
            help="Sensor noise: IMU and motor speed; on a HIL link also magnetometer, "
            "barometer and GPS.",
        ),
    ] = False,
    outer_loops: _OuterLoopsOption = True,
) -> None:
    """Fly the simulated VSQP against a flight controller, record MCAP.

    Without --port the control laws run in-process (loopback); with it, over MAVLink
    (docs/protocol.md), for instance against `vsqp-link fc`.
    """
    af, af_text = _airframe(airframe)
    if rate is not None:
        af = _with_rate(af, rate)
    check_duration(duration, port, sequence)
    indi = None if compare is None else _indi_peaks_of(compare)  # (read before flying)
    plan = resolve_plan(sequence or "yaw-step", af)
    kinds = plan.kinds(_kinds(controller) if controller else None)
    read = [airframe, compare, signing_key, Path(sequence) if sequence else None]  # (inputs)
    check_plan_link(plan, port, dry_run)
    if plan.bench:
        _bench_plan(plan, af, af_text, out_path, seed, dry_run, read)
        return
    session = _session(
        plan,
        {k: _law_config(k, filter_form, cutoff, allocation, andi_gain, outer_loops) for k in kinds},
        af,
        af_text,
        out_path,
        read,
        PlantConfig(actuators=actuators),
        ImuConfig.noisy(seed) if noise else ImuConfig(seed=seed),
        ClockMode.WALL if realtime else ClockMode.SIMULATED,
    )
    spin_s = _spin_s(spin_us)  # the loop's clock and, with --port, the link's waits
    session = dataclasses.replace(
        session, rt_priority=rt_priority, spin_s=spin_s, exact_log=exact_log
    )
    options = None
    if port is not None:
        settings = HilSettings(
            rates=link_rates(af, plan),
            timeout_s=timeout,
            failsafe=failsafe,
            hold_s=hold,
            lost_after_s=lost_after,
            fc_system=fc_sysid,
            connect_timeout_s=connect_timeout,
            spin_s=spin_s,
        )
        options = HilOptions(
            port,
            baud,
            settings,
            None if signing_key is None else load_signing_key(signing_key),
            _loopback_url(gcs),
            dialect=fc,
            sequence_given=sequence is not None,
            duration_s=duration,
            rate_hz=rate,
            offboard=offboard,
        )
    elif signing_key is not None:
        raise ConfigError("--signing-key needs --port (a MAVLink flight controller)")
    if dry_run:
        _print_timeline(plan, kinds)
        if options is not None:
            out.print(options.budget(int(af.channels.max()) + 1).describe())
        return
    if live_wait is not None and live is None:
        raise ConfigError("--live-wait needs --live")
    # the live view listens before anything waits or flies: a taken port runs nothing
    live_server = _live_server(live, af.n_actuators, rounded=not exact_log)
    ask = options is not None and is_serial(port or "") and not yes
    session = dataclasses.replace(session, live=live_server)
    result, session = _fly(session, options, plan, ask, gcs, as_json, live_wait, out_path is None)
    report = _Report(result, session, indi, None if live_server is None else live_server.close())
    if as_json:
        print(json.dumps(report.as_json(compare)))
    else:
        report.print(allocation if port is None else None)
    _exit_as_ended(result, plan)


def _indi_peaks_of(compare: Path) -> dict[tuple[str, float], float]:
    """The INDI peaks of a log this run's coupling is held against (its figures
    unfiltered, as the loop's are)."""
    from vsqp_link.analysis.repetitions import indi_peaks
    from vsqp_link.logs.analyze import analyze_log

    input_file(compare, "log file")
    return indi_peaks(analyze_log(compare, None, controller=ControllerKind.INDI))


def _session(
    plan: Plan,
    laws: dict[LawName, ControllerConfig],
    af: Airframe,
    af_text: str,
    out_path: Path | None,
    read: list[Path | None],
    plant: PlantConfig,
    imu: ImuConfig,
    clock_mode: ClockMode,
) -> Session:
    """The session the plan flies, logged to ``out_path`` (refused where it would write
    over what the run reads)."""
    from vsqp_link.hil.runs import default_log_path

    runs = plan.runs(list(laws))
    seq = runs[0][1]
    path = out_path or default_log_path(file_name_part(seq.name))
    if path.suffix != ".mcap":
        raise ConfigError(f"--out: {path} should end in .mcap")
    output_file(path, "--out", MCAP_LOG, read, make_folders=True)
    return Session(
        af,
        af_text,
        seq,
        laws,
        path,
        plant,
        imu,
        clock_mode,
        runs=runs,
        sequence_toml=plan_to_toml(plan),
    )


def _fly(
    session: Session,
    options: HilOptions | None,
    plan: Plan,
    ask: bool,
    gcs: str | None,
    quiet: bool,
    live_wait: float | None,
    named_by_what_flies: bool,
) -> tuple[SessionResult, Session]:
    """Fly the session, in loopback or over the link (connected first), with a
    progress bar; the result, and the session as it flew. A log named by default is
    named after what flies: PX4 served as its simulator is no yaw-step (the default
    sequence of our laws)."""
    from vsqp_link.hil.runs import connect_hil, default_log_path, run_hil, run_loopback

    port, live_server, connection = "" if options is None else options.port, session.live, None
    with contextlib.ExitStack() as stack:
        if live_server is not None:
            stack.callback(live_server.close)
        if options is not None:

            def can_ask() -> None:  # (before waiting for one that may never come)
                if ask and not sys.stdin.isatty():
                    raise ConfigError(_NO_TERMINAL.format(port=port))

            connection = connect_hil(session, options, warn=_warn, ready=can_ask)
            stack.callback(connection.close)
            flies = connection.session.timeline.name
            if named_by_what_flies and flies != session.timeline.name:
                served = dataclasses.replace(connection.session, out=default_log_path(flies))
                connection = dataclasses.replace(connection, session=served)
            session = connection.session
        _wait_for_live_client(live_server, live_wait)
        total = None if connection is not None and connection.serve else session.n_ticks
        bar = stack.enter_context(_progress(quiet=quiet))
        task = bar.add_task(f"flying {session.timeline.name}", total=total)
        stop = stack.enter_context(_stop_on_signals())
        if options is None:
            progress = functools.partial(bar.advance, task)
            result = run_loopback(
                session, progress=progress, stop=stop, warn=_warn, gcs=_loopback_url(gcs)
            )
            return result, session
        status = _HilStatus(bar, task)
        confirm = functools.partial(_confirm, plan, session, port, bar) if ask else None
        result = run_hil(
            session,
            options,
            progress=status.update,
            extra_sinks=[status],
            stop=stop,
            warn=_warn,
            watch=status.watch,
            confirm=confirm,
            connection=connection,
        )
        return result, session


class _Report:
    """What a session gave, as `vsqp-link hil` prints it: its steps (repetitions one row,
    mean +/- std; the coupling into a_z of a step on another axis against INDI's on the
    same step, where INDI's is above the resolution), holds and hovers of the runs that
    flew, and how each run ended."""

    def __init__(
        self,
        result: SessionResult,
        session: Session,
        indi: dict[tuple[str, float], float] | None,
        live: LiveStats | None,
    ) -> None:
        self.result, self.session, self.live = result, session, live
        self.flown, self.disarmed = flown_and_disarmed(result.outcomes)
        self.steps = [s for o in self.flown for s in o.steps]
        self.holds = [h for o in self.flown for h in o.holds]
        self.hovers = [h for o in self.flown for h in o.hovers]
        self.summaries = summarize_steps(self.steps, indi)
        self.rate_hz = session.airframe.control_rate_hz
        self.sim_s = result.timing.ticks / self.rate_hz

    def as_json(self, compare: Path | None) -> dict[str, object]:
        result, rate_hz = self.result, self.rate_hz
        doc: dict[str, object] = {
            "log": str(result.log),
            "results": [s.as_json() for s in self.steps],
        }
        doc["steps"] = [s.as_json() for s in self.summaries]  # the table's rows
        if compare is not None:
            doc["compare"] = str(compare)
        doc["simulated_s"], doc["wall_s"] = self.sim_s, result.timing.total_s
        doc["messages"] = result.messages
        if self.live is not None:
            doc["live"] = self.live.as_json()
        if self.holds:
            doc["holds"] = [h.as_json() for h in self.holds]
        if self.hovers:
            doc["hovers"] = [h.as_json() for h in self.hovers]
        if self.disarmed:
            doc["disarmed_runs"] = [o.controller for o in self.disarmed]
        doc["runs"] = [_run_json(o, rate_hz) for o in result.outcomes]
        if result.lost is not None:
            doc["lost"] = result.lost
        if isinstance(result, HilResult):
            doc["flight_controller"] = result.dialect.value
            doc["armed_s"] = sum(o.armed_ticks for o in result.outcomes) / rate_hz
            doc["link"] = {
                **dataclasses.asdict(result.counters),
                **dataclasses.asdict(result.link),
            }
        return doc

    def print(self, allocation: Allocation | None) -> None:
        result, session, rate_hz = self.result, self.session, self.rate_hz
        name, t = session.timeline.name, result.timing
        if self.steps:
            title = f"{name} on {session.airframe.name}  (log: {result.log})"
            table, note = _step_table(title, self.summaries)
            out.print(table)
            if note is not None:
                out.print(note)
        # (an aborted run ended before its steps: the line on the abort says so)
        ended = not (result.interrupted or result.error is not None or result.aborted)
        holds = self.holds
        if isinstance(result, HilResult) and result.dialect is Dialect.PX4:
            holds, ended = [], False  # PX4's simulator: no step of ours, nor hover to hold
        _print_holds_and_limits(name, self.steps, holds, ended, allocation)
        for h in self.hovers:
            out.print(_hover_line(h))
        for o in result.outcomes:
            if o.aborted is not None:
                out.print(_aborted_line(o, session.flights()[o.run_index][1]))
        for o in self.disarmed:
            out.print(
                f"{o.controller}: the flight controller stayed disarmed through the run "
                f"({o.ticks / rate_hz:.1f} s): nothing was flown, no figures"
            )
        for o in self.flown:
            if o.armed_ticks < o.ticks:
                out.print(
                    f"{o.controller}: armed for {o.armed_ticks / rate_hz:.1f} s of "
                    f"{o.ticks / rate_hz:.1f} s"
                )
        out.print(
            f"{self.sim_s:.1f} s simulated in {_wall(t.total_s)} "
            f"({self.sim_s / max(t.total_s, 1e-9):.1f}x real time), "
            f"{result.messages} messages recorded"
        )
        if isinstance(result, HilResult):
            out.print(_hil_summary(result))
        if self.live is not None:
            out.print(self.live.describe())


def _wall(seconds: float) -> str:
    """A wall time as the session's last line gives it: a loopback run of seconds
    flies in milliseconds, which "0.0 s" would hide."""
    return f"{seconds * 1e3:.0f} ms" if seconds < 0.9995 else f"{seconds:.1f} s"


def _run_json(o: RunOutcome, rate_hz: float) -> dict[str, object]:
    """A run of the session, as the JSON's ``runs`` lists it."""
    return {
        "controller": o.controller,
        "sequence": o.sequence,
        "flown_s": o.ticks / rate_hz,
        "armed_s": o.armed_ticks / rate_hz,
        "steps": len(o.steps),
        "ended": run_ended(o),
        **(
            {}
            if o.aborted is None or o.abort_us is None
            else {"abort": o.aborted, "aborted_at_s": (o.abort_us - o.start_us) / 1e6}
        ),
    }


def _hover_line(h: HoverResult) -> str:
    """The hover after a takeoff, as flown."""
    span = f"{h.duration_s:.1f} s"
    if h.cut_short is not None and h.planned_s is not None:
        span += f" of {h.planned_s:.1f} s, cut short by the {h.cut_short},"
    return (
        f"{h.controller}: hover after the takeoff to {h.target_m:g} m: "
        f"{h.min_altitude_m:.3f} to {h.max_altitude_m:.3f} m for {span} "
        f"from {h.start_s:.1f} s (at most {h.max_error_m:.3f} m off)"
    )


def _exit_as_ended(result: SessionResult, plan: Plan) -> None:
    """The exit of a session as it ended: 0, or 2 (an error), 130 (interrupted; a PX4
    served until stopped ends so, with 0), 3 (aborted), 4 (the flight controller lost)."""
    if result.error is not None:
        _fail(result.error)
        raise typer.Exit(2)
    if result.interrupted and isinstance(result, HilResult) and result.serve:
        err.print(f"stopped: the log {result.log} is complete")  # how a serving run ends
        return
    if result.interrupted:
        err.print(f"interrupted: the log {result.log} is complete up to the interruption")
        raise typer.Exit(130)
    if result.aborted is not None:
        _fail(f"sequence {plan.name} aborted: {result.aborted}; the log {result.log} is complete")
        raise typer.Exit(3)
    if result.lost is not None:
        _fail(f"{result.lost}; the log {result.log} is complete")
        raise typer.Exit(4)


def _wait_for_live_client(live: LiveServer | None, wait_s: float | None) -> None:
    """With --live-wait, before the first tick: up to that long for a client."""
    if live is not None and wait_s is not None:
        err.print(f"live view on ws://{live.host}:{live.port}: waiting for a client")
        if not live.wait_for_subscriber(wait_s):
            err.print(f"no client subscribed within {wait_s:g} s: flying without one")


def _aborted_line(outcome: RunOutcome, timeline: Timeline) -> str:
    """What an aborted run flew: when it stopped, of what, and why; its steps; the
    hover after a takeoff it did not reach."""
    at_s = ((outcome.abort_us or outcome.end_us) - outcome.start_us) / 1e6
    steps = len(timeline.steps)
    text = (
        f"{outcome.controller}: aborted at {at_s:.1f} s of {timeline.duration_s:.1f} s "
        f"({outcome.aborted}): {len(outcome.steps)} of {steps} step{'s' if steps != 1 else ''} "
        "flown"
    )
    window = timeline.hover_window()
    if window is not None and not outcome.hovers:
        text += f"; the hover after the takeoff (from {window[1]:.1f} s) was not reached"
    return text


def _step_table(title: str, summaries: list[StepSummary]) -> tuple[Table, str | None]:
    """The steps' table, and under it the note on the ratios with no reference above
    the resolution (``n/a``: once for all of them)."""
    repeated = any(s.repetitions > 1 for s in summaries)
    table = Table(title=title)
    for col in (
        "controller",
        "axis",
        "step",
        *(["reps"] if repeated else []),
        "rise time (ms)",
        "peak a_z (m/s^2)",
        "|peak a_z| / INDI",
    ):
        table.add_column(col, justify="right" if col != "controller" else "left")
    unresolved: dict[tuple[str, float], float] = {}
    for s in summaries:
        ratio = s.peak_az_ratio_to_indi
        rise = _mean_std_text(s.rise_time_s, s.rise_time_std_s, 1e3, ".1f")
        if s.rises and s.rises < s.repetitions:
            rise += f" ({s.rises} of {s.repetitions})"
        cell = "-" if ratio is None else f"{ratio:.3f}"
        if s.peak_az_ratio_reason == NO_RATIO_UNRESOLVED and s.reference_peak_az is not None:
            cell = "n/a"
            unresolved.setdefault((s.axis, s.amplitude), s.reference_peak_az)
        table.add_row(
            s.controller,
            s.axis,
            f"{s.amplitude:+g}",
            *([str(s.repetitions)] if repeated else []),
            rise,
            _mean_std_text(s.peak_az, s.peak_az_std, 1.0, "+.4f"),
            cell,
        )
    if not unresolved:
        return table, None
    return table, unresolved_note([(a, amp, ref) for (a, amp), ref in unresolved.items()])


_NO_TERMINAL = (
    "flying real hardware on {port} needs a confirmation: run on a terminal, or pass --yes"
)


def _confirm(plan: Plan, session: Session, port: str, bar: Progress) -> None:
    """Ask before the first step on real hardware (a serial port)."""
    minutes = session.n_ticks / session.airframe.control_rate_hz / 60.0
    what = f"{len(session.flights())} runs, {minutes:.1f} min"
    if session.timeline.duration_s >= SERVE_S:
        what = "as its simulator, until stopped"
    question = (
        f"About to fly {session.timeline.name} ({what}) with the flight controller on "
        f"{port}. Type 'yes' to go on: "
    )
    if not sys.stdin.isatty():
        raise ConfigError(_NO_TERMINAL.format(port=port))
    bar.stop()  # the prompt gets the terminal to itself
    try:
        answer = input(question)
    except EOFError:
        answer = ""
    bar.start()
    if answer.strip().lower() not in ("yes", "y"):
        raise ConfigError("not confirmed: nothing flown")


def _bench_plan(
    plan: Plan,
    af: Airframe,
    af_text: str,
    out_path: Path | None,
    seed: int,
    dry_run: bool,
    read: list[Path | None],
) -> None:
    """A motor test-bench sequence: open-loop motor steps, the vehicle clamped."""
    from vsqp_link.hil.motorbench import MotorBench
    from vsqp_link.hil.runs import BenchSession, default_log_path, run_bench

    path = out_path or default_log_path(file_name_part(plan.name))
    output_file(path, "--out", MCAP_LOG, read, make_folders=True)
    if dry_run:
        _print_timeline(plan)
        return
    test = plan.motor_test(af)
    session = BenchSession(af, af_text, test, path, imu=ImuConfig(motor_noise_pprz=20.0, seed=seed))
    result = run_bench(session, MotorBench(test))
    out.print(
        f"{test.duration_s:g} s of motor steps recorded to {result.log} ({result.messages} "
        f"messages); identify with: vsqp-link logs identify {result.log}"
    )
    if result.error is not None:
        _fail(result.error)
        raise typer.Exit(2)


class _HilStatus(WholeTickSink):
    """The live status line of a HIL run: rates in and out, drops, errors, loop, step."""

    def __init__(self, bar: Progress, task: TaskID) -> None:
        self.bar, self.task = bar, task
        self.fc: MavlinkFlightController | None = None
        self.step = "hover"
        self._last = (time.monotonic(), 0, 0, 0)

    def watch(self, fc: MavlinkFlightController) -> None:
        self.fc = fc

    def marker(self, marker: Marker) -> None:
        if marker.kind is MarkerKind.STEP_START:
            self.step = f"{marker.controller} {marker.axis} {marker.amplitude:+g}"
        elif marker.kind in (MarkerKind.STEP_END, MarkerKind.RUN_START):
            self.step = f"{marker.controller} hover"

    def record_plant(self, *args: object) -> None:
        pass  # (the status line shows no value of a tick)

    def record_command(self, *args: object) -> None:
        pass

    def update(self, ticks: int) -> None:
        fc = self.fc
        if fc is None:
            self.bar.advance(self.task, ticks)
            return
        st, c = fc.link.stats, fc.counters
        now = time.monotonic()
        t0, out0, in0, ticks0 = self._last
        dt = max(now - t0, 1e-6)
        self._last = (now, st.frames_out, st.frames_in, c.ticks)
        text = (
            f"{self.step} | out {(st.frames_out - out0) / dt:.0f}/s in "
            f"{(st.frames_in - in0) / dt:.0f}/s | loop {(c.ticks - ticks0) / dt:.0f} Hz | "
            f"drops {c.missing + c.late} | CRC {st.crc_errors} | failsafe {c.failsafes}"
        )
        self.bar.update(self.task, advance=ticks, description=text)


def _loopback_url(url: str | None) -> str | None:
    """``--gcs``: a URL, or a bare port (then on 127.0.0.1, UDP out)."""
    if url is None:
        return None
    if url.isdigit():
        return f"udpout:127.0.0.1:{url}"
    scheme, _, rest = url.partition(":")
    if rest.isdigit():
        return f"{scheme}:127.0.0.1:{rest}"
    return url


def _hil_summary(result: HilResult) -> str:
    c, link = result.counters, result.link
    if result.dialect is Dialect.PX4:
        lock = (
            "not locked"
            if c.locked_at_us is None
            else f"locked at {c.locked_at_us / 1e6:.3f} s of simulated time"
        )
        said = f"; PX4 said last: {result.fc_said!r}" if result.fc_said else ""
        return (
            f"PX4 link: {link.frames_out} frames out, {link.frames_in} in; {lock}; "
            f"{c.answers} answers ({c.late} late, {c.superseded} superseded, "
            f"{c.unmatched} matching no step); {c.unanswered} steps unanswered, "
            f"{c.missing} ticks without a new answer; {link.crc_errors} CRC errors; "
            f"{c.failsafes} failsafes{said}"
        )
    return (
        f"link: {link.frames_out} frames out, {link.frames_in} in; {c.answers} answers; "
        f"{c.missing} missing, {c.late} late, {c.reference_late} before their reference; "
        f"{link.crc_errors} CRC errors, "
        f"{link.signature_rejected} bad signatures, {link.foreign} foreign; "
        f"{c.resent} ticks and {c.reference_resent} references sent again; "
        f"{c.rejected_controls} rejected and {c.clamped_controls} clamped controls; "
        f"{c.failsafes} failsafes"
    )
