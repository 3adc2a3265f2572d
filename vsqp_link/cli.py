"""The ``vsqp-link`` command line: parse, call, print.

Errors a user can cause end in one line on stderr and exit code 2; Ctrl-C during a
run finishes the log, prints what ran and exits 130.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.measure import Measurement
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeRemainingColumn
from rich.table import Table

from vsqp_link import __version__
from vsqp_link.airframe import (
    OUTPUT_UNITS,
    OUTPUTS,
    Airframe,
    airframe_to_toml,
    default_airframe,
    default_airframe_text,
    load_airframe,
    parse_airframe,
)
from vsqp_link.analysis.steps import HoldResult, StepResult
from vsqp_link.control import (
    ActuatorGain,
    Allocation,
    Controller,
    ControllerConfig,
    ControllerKind,
    FilterForm,
    LawConfig,
    OuterLoopConfig,
    PipelineConfig,
)
from vsqp_link.errors import ConfigError, VsqpLinkError
from vsqp_link.hil.bridge import StopRequest
from vsqp_link.hil.gcs import GroundStation
from vsqp_link.hil.link import check_url, is_serial, load_signing_key
from vsqp_link.hil.mavlink_fc import Failsafe, HilSettings, MavlinkFlightController
from vsqp_link.hil.protocol import Dialect, LinkRates
from vsqp_link.hil.runs import SERVE_S, HilResult, LoopbackSession
from vsqp_link.plans import BUILTIN_PLANS, Plan, plan_to_toml, resolve_plan
from vsqp_link.plant import ActuatorModel, ImuConfig, PlantConfig
from vsqp_link.signals import Marker

app = typer.Typer(
    name="vsqp-link",
    help="MAVLink HIL bridge and ground station for ANDI, INDI and LL-INDI on the VSQP.",
    pretty_exceptions_show_locals=False,
    no_args_is_help=True,
    add_completion=False,
)
airframe_app = typer.Typer(help="Inspect airframe files.", no_args_is_help=True)
study_app = typer.Typer(help="Studies of the control laws (no log).", no_args_is_help=True)
sequence_app = typer.Typer(help="Step sequences.", no_args_is_help=True)
logs_app = typer.Typer(help="Inspect, validate and repair MCAP logs.", no_args_is_help=True)
app.add_typer(airframe_app, name="airframe")
app.add_typer(study_app, name="study")
app.add_typer(sequence_app, name="sequence")
app.add_typer(logs_app, name="logs")

# piped output gets room for the wider tables; a terminal keeps its own width
# soft_wrap: a line of text is never broken (a path cut in two cannot be copied or
# grepped); tables are still laid out to the width
out = Console(highlight=False, width=None if sys.stdout.isatty() else 140, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)


def _count(n: int, noun: str) -> str:
    """``1 run``, ``3 runs``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _print_holds_and_limits(
    name: str,
    steps: list[StepResult],
    holds: list[HoldResult],
    ended: bool,
    allocation: Allocation | None,
) -> None:
    """Under the summary table: how runs without steps held hover, the steps whose
    commands sat at a limit (with a hint when the loopback law clipped a pseudo-inverse;
    ``allocation`` is None when the flight controller allocates), and the steps that
    started before the vehicle settled."""
    for h in holds:
        out.print(
            f"{h.sequence}: {h.controller} held its attitude within "
            f"{h.max_attitude_deg:.2f} deg and its altitude within "
            f"{h.max_altitude_dev_m * 100:.2f} cm over {h.duration_s:g} s"
        )
    if not steps and not holds and ended:
        out.print(
            f"{name}: no step on an inner-loop output (a_z, p_dot, q_dot, r_dot) to "
            "measure; its segments are in the log's markers"
        )
    hint = " (pinv clips; --allocation wls allocates within the limits)"
    groups = _step_groups(steps)
    for (controller, axis, amplitude), group in groups.items():
        ticks = sum(s.ticks for s in group)
        at_limit = sum(s.ticks_at_limit for s in group)
        if at_limit:
            out.print(
                _at_limit_note(controller, axis, amplitude, at_limit / ticks, len(group))
                + (hint if allocation is Allocation.PINV else "")
            )
    for (controller, axis, amplitude), group in groups.items():
        late = [s.start_offset for s in group if s.unsettled]
        if late:
            worst = max(late, key=abs)
            out.print(_unsettled_note(controller, axis, amplitude, len(late), len(group), worst))


def _step_groups(steps: list[StepResult]) -> dict[tuple[str, str, float], list[StepResult]]:
    """The steps by controller, axis and amplitude (the repetitions of one step), in the
    order they first flew."""
    groups: dict[tuple[str, str, float], list[StepResult]] = {}
    for s in steps:
        groups.setdefault((s.controller, s.axis, s.amplitude), []).append(s)
    return groups


def _mean_std(values: list[float], scale: float, spec: str) -> str:
    """``mean +/- std`` of ``values`` times ``scale`` (the std only from two or more)."""
    if not values:
        return "-"
    mean = f"{np.mean(values) * scale:{spec}}"
    if len(values) < 2:
        return mean
    return f"{mean} +/- {np.std(values, ddof=1) * scale:{spec.lstrip('+')}}"


def _unsettled_note(
    controller: str, axis: str, amplitude: float, unsettled: int, steps: int, worst: float
) -> str:
    """The note on steps that started before the vehicle settled (``hil``, ``analyze``)."""
    unit = OUTPUT_UNITS[OUTPUTS.index(axis)]
    which = "the step" if steps == 1 else f"{unsettled} of {steps} steps"
    return (
        f"note: {controller} {axis} {amplitude:+g}: {which} started before the vehicle "
        f"settled ({axis} up to {worst:+.2g} {unit} from hover at the start), so the "
        "figures are measured from a moving start; rest longer before the step"
    )


def _at_limit_note(
    controller: str, axis: str, amplitude: float, fraction: float, steps: int
) -> str:
    """The note on steps whose commands sat at a limit (``hil``, ``logs analyze``)."""
    share = "under 1%" if fraction < 0.005 else f"{fraction:.0%}"
    where = "the step's ticks" if steps == 1 else f"the ticks of its {steps} steps"
    return f"note: {controller} {axis} {amplitude:+g}: a command at its limit in {share} of {where}"


def _figure_path(path: Path) -> Path:
    """The file a ``--plot FILE`` figure goes to, checked before any work is done.

    A name without an extension gets ``.png`` (as matplotlib would add silently); a
    folder is refused, where matplotlib would write ``FOLDER.png`` beside it.
    """
    if path.is_dir():
        raise ConfigError(f"--plot: {path} is a folder; give a file name, such as {path}/fig.png")
    return path if path.suffix else path.with_suffix(".png")


def _save_figure(fig: Any, path: Path, dpi: int) -> Path:
    """Save a figure where ``--plot`` says, and return the file written."""
    path = _figure_path(path)
    try:
        fig.savefig(path, dpi=dpi)
    except OSError as exc:
        raise ConfigError(f"--plot: cannot write {path}: {exc.strerror}") from None
    except ValueError as exc:  # an extension matplotlib has no writer for
        raise ConfigError(f"--plot: {exc}") from None
    return path


def _airframe(path: Path | None) -> tuple[Airframe, str]:
    if path is None:
        return default_airframe(), default_airframe_text()
    airframe = load_airframe(path)
    return airframe, path.read_text(encoding="utf-8")


def _kinds(names: list[str] | None) -> list[ControllerKind]:
    if not names:
        return [ControllerKind.ANDI, ControllerKind.INDI, ControllerKind.LL_INDI]
    kinds = []
    for item in names:
        for name in item.split(","):
            try:
                kinds.append(ControllerKind(name.strip().lower()))
            except ValueError:
                choices = ", ".join(k.value for k in ControllerKind)
                raise ConfigError(
                    f"--controller: unknown control law {name!r} (expected one of {choices})"
                ) from None
    return kinds


def _cutoff(value: str, unit: str = "Hz") -> float | None:
    """``--cutoff``: a positive, finite frequency in ``unit``, or 'none' (also 'off')."""
    if value.lower() in ("none", "off"):
        return None
    try:
        cut = float(value)
    except ValueError:
        raise ConfigError(f"--cutoff: expected {unit} or 'none', got {value!r}") from None
    if not (cut > 0 and math.isfinite(cut)):
        raise ConfigError(f"--cutoff must be a positive number of {unit} or 'none', got {value}")
    return cut


def _in_range(
    lo: float | None = None,
    hi: float | None = None,
    *,
    above: float | None = None,
    below: float | None = None,
) -> Callable[[Any], Any]:
    """An option's check, run as the command line is parsed: the number is finite and
    at least ``lo`` (or strictly above ``above``) and at most ``hi`` (or strictly below
    ``below``); otherwise one line that says the range (click's "Invalid value for
    '--rate': ...")."""

    def check(value: Any) -> Any:
        if value is None or isinstance(value, bool):
            return value
        for v in value if isinstance(value, list | tuple) else (value,):
            if isinstance(v, float) and not math.isfinite(v):
                raise typer.BadParameter(f"must be a finite number, got {v}")
            if above is not None and not v > above:
                raise typer.BadParameter(f"must be above {above:g}, got {v:g}")
            if lo is not None and v < lo:
                raise typer.BadParameter(f"must be at least {lo:g}, got {v:g}")
            if hi is not None and v > hi:
                raise typer.BadParameter(f"must be at most {hi:g}, got {v:g}")
            if below is not None and not v < below:
                raise typer.BadParameter(f"must be below {below:g}, got {v:g}")
        return value

    return check


_SECONDS = _in_range(above=0, hi=1e7)
"""A duration or timeout [s]: positive, at most about four months."""
_SYSID = _in_range(1, 255)
"""A MAVLink system id (0 is the broadcast address)."""
_BAUD = _in_range(50, 20_000_000)
_RATE_HZ = _in_range(above=0, hi=100_000)


def _available_memory_bytes() -> int | None:
    """What this process may still take: the smaller of the memory the system has
    available and the address-space limit set on it (None where neither is known)."""
    import resource

    limits = []
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        with open("/proc/self/statm", encoding="ascii") as f:
            size = int(f.read().split()[0]) * resource.getpagesize()
        limits.append(soft - size)
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    limits.append(int(line.split()[1]) * 1024)
    except OSError:
        pass
    return min(limits) if limits else None


def _fits_in_memory(what: str, needed: int) -> None:
    """Refuse up front, with the estimate, work that would not fit in memory."""
    available = _available_memory_bytes()
    if available is not None and needed > available:
        raise ConfigError(
            f"{what} needs about {needed / 1e9:.3g} GB of memory, and {available / 1e9:.3g} GB "
            "is available"
        )


def _url(value: str | None) -> str | None:
    """A ``--port`` or ``--gcs``: a network URL's port is checked as it is parsed."""
    if value is None:
        return value
    try:
        check_url(value)
    except VsqpLinkError as exc:
        raise typer.BadParameter(str(exc)) from None
    return value


_FilterOption = Annotated[FilterForm, typer.Option("--filter", help="Measurement pipeline form.")]


def _cutoff_check(unit: str, hi: float) -> Callable[[str], str]:
    """``--cutoff`` checked as the line is parsed (:func:`_cutoff`), and at most ``hi``
    (the Nyquist frequency of the highest rate the loop takes, 100 kHz): the rate it
    applies to is checked later."""

    def check(value: str) -> str:
        try:
            cut = _cutoff(value, unit)
        except ConfigError as exc:
            raise typer.BadParameter(str(exc).removeprefix("--cutoff").lstrip(": ")) from None
        if cut is not None and cut > hi:
            raise typer.BadParameter(f"must be at most {hi:.6g} {unit}, got {value}")
        return value

    return check


_CutoffOption = Annotated[
    str,
    typer.Option(help="Butterworth cut-off [Hz], or 'none'.", callback=_cutoff_check("Hz", 50_000)),
]
_AllocationOption = Annotated[
    Allocation, typer.Option(help="pinv, or wls (active set, actuator limits).")
]
_AndiGainOption = Annotated[
    ActuatorGain, typer.Option(help="eps_u ANDI inverts: zoh (exact) or continuous.")
]
_OuterLoopsOption = Annotated[
    bool, typer.Option("--outer-loops/--no-outer-loops", help="Hold hover.")
]
_RtPriorityOption = Annotated[
    int,
    typer.Option(
        min=0,
        max=99,
        help="SCHED_FIFO priority of the loop while it keeps the wall clock (0: normal "
        "scheduling); without the right to it, normal, with a warning.",
    ),
]
_FcRtPriorityOption = Annotated[
    int,
    typer.Option(
        "--rt-priority",
        min=0,
        max=99,
        help="SCHED_FIFO priority of the serving loop, so answers are not late when "
        "another process has the core (0: normal scheduling); without the right to it, "
        "normal, with a warning.",
    ),
]


def _law_config(
    kind: ControllerKind,
    filter_form: FilterForm,
    cutoff: str,
    allocation: Allocation,
    andi_gain: ActuatorGain,
    outer_loops: bool,
) -> ControllerConfig:
    """The settings of one law from the law flags `hil` and `fc` share."""
    outer = OuterLoopConfig() if outer_loops else OuterLoopConfig(attitude=False, altitude=False)
    pipeline = PipelineConfig(form=filter_form, cutoff_hz=_cutoff(cutoff))
    law = LawConfig(kind=kind, pipeline=pipeline, allocation=allocation, andi_gain=andi_gain)
    return ControllerConfig(law, outer)


def _progress(quiet: bool) -> Progress:
    """A progress bar on stderr, shown only on a terminal and not with --json."""
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        console=err,
        transient=True,
        disable=quiet or not err.is_terminal,
    )


def _print_table(title: str, headers: tuple[str, ...], rows: list[tuple[str, ...]]) -> None:
    """A table of right-justified columns, or, on a terminal too narrow for it (where Rich
    would cut figures to "-0.0…"), each row on a line of its own as ``header value``
    pairs."""
    table = Table(title=title)
    for col in headers:
        table.add_column(col, justify="right")
    for row in rows:
        table.add_row(*row)
    need = Measurement.get(out, out.options.update(max_width=10_000), table).minimum
    if need <= out.width:
        out.print(table)
        return
    out.print(title)
    for row in rows:
        out.print("; ".join(f"{h} {v}" for h, v in zip(headers, row, strict=True)))


def _steps_read(bar: Progress) -> Callable[[int, int], None]:
    """A progress callback (done, total) for reading a log's steps."""
    task: TaskID | None = None

    def update(done: int, total: int) -> None:
        nonlocal task
        if task is None:
            task = bar.add_task("reading steps", total=total)
        bar.update(task, completed=done)

    return update


def _fmt(value: float | None, scale: float = 1.0, spec: str = ".3f") -> str:
    return "-" if value is None else format(value * scale, spec)


@app.command()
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
            help="Forward the flight controller's traffic to this ground station URL.",
            callback=_url,
        ),
    ] = None,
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
    from vsqp_link.hil.runs import (
        HilOptions,
        LoopbackSession,
        connect_hil,
        default_log_path,
        run_hil,
        run_loopback,
    )

    af, af_text = _airframe(airframe)
    if rate is not None:
        af = _with_rate(af, rate)
    if duration is not None and not (np.isfinite(duration) and duration > 0):
        raise ConfigError(f"--duration must be a positive number of seconds, got {duration:g}")
    if duration is not None and (port is None or sequence is not None):
        raise ConfigError("--duration is for serving PX4 without a --sequence (with --port)")
    plan = resolve_plan(sequence or "yaw-step", af)
    kinds = plan.kinds(_kinds(controller) if controller else None)
    if plan.bench:
        if port is not None:
            raise ConfigError(
                f"{plan.name} is a motor test-bench sequence: it runs in loopback only "
                "(the vehicle clamped), without --port"
            )
        _bench_plan(plan, af, af_text, out_path, seed, dry_run)
        return
    runs = plan.runs(kinds)
    seq = runs[0][1]
    configs = {
        k: _law_config(k, filter_form, cutoff, allocation, andi_gain, outer_loops) for k in kinds
    }
    imu = ImuConfig.noisy(seed) if noise else ImuConfig(seed=seed)
    path = out_path or default_log_path(seq.name)
    if path.suffix != ".mcap":
        raise ConfigError(f"--out: {path} should end in .mcap")
    session = LoopbackSession(
        af,
        af_text,
        seq,
        configs,
        path,
        PlantConfig(actuators=actuators),
        imu,
        realtime,
        runs=runs,
        sequence_toml=plan_to_toml(plan),
        rt_priority=rt_priority,
    )
    options = None
    if port is not None:
        key = None if signing_key is None else load_signing_key(signing_key)
        settings = HilSettings(
            lockstep=not realtime,
            # a ramp or chirp changes the reference every tick: budget it so
            rates=LinkRates(
                sensor_hz=af.control_rate_hz,
                reference_hz=af.control_rate_hz if plan.changes_every_tick else 10.0,
            ),
            timeout_s=timeout,
            failsafe=failsafe,
            hold_s=hold,
            fc_system=fc_sysid,
            connect_timeout_s=connect_timeout,
        )
        options = HilOptions(
            port,
            baud,
            settings,
            key,
            _loopback_url(gcs),
            dialect=fc,
            sequence_given=sequence is not None,
            duration_s=duration,
            rate_hz=rate,
        )
    elif signing_key is not None or gcs is not None:
        raise ConfigError("--signing-key and --gcs need --port (a MAVLink flight controller)")
    if dry_run:
        _print_timeline(plan, kinds)
        if options is not None:
            out.print(options.budget(int(af.channels.max()) + 1).describe())
        return
    ask = options is not None and is_serial(port or "") and not yes

    def can_ask() -> None:  # (before waiting for a flight controller that may never come)
        if ask and not sys.stdin.isatty():
            raise ConfigError(_NO_TERMINAL.format(port=port))

    connection = None
    if options is not None:
        connection = connect_hil(
            session, options, warn=lambda text: print(text, file=sys.stderr), ready=can_ask
        )
        session, seq = connection.session, connection.session.sequence
        af = session.airframe
    total = None if connection is not None and connection.serve else session.n_ticks
    with contextlib.ExitStack() as stack:
        if connection is not None:
            stack.callback(connection.close)
        bar = stack.enter_context(_progress(quiet=as_json))
        task = bar.add_task(f"flying {seq.name}", total=total)
        stop = stack.enter_context(_stop_on_signals())
        if options is None:
            result = run_loopback(
                session,
                progress=lambda n: bar.advance(task, n),
                stop=stop,
                warn=lambda text: print(text, file=sys.stderr),
            )
        else:
            status = _HilStatus(bar, task)
            result = run_hil(
                session,
                options,
                progress=status.update,
                extra_sinks=[status],
                stop=stop,
                warn=lambda text: print(text, file=sys.stderr),
                watch=status.watch,
                confirm=functools.partial(_confirm, plan, session, port or "", bar)
                if ask
                else None,
                connection=connection,
            )
    # a run the flight controller never armed flew nothing: its figures would be those of
    # a vehicle falling or at rest, not of a law
    disarmed = [o for o in result.outcomes if o.ticks and not o.armed_ticks]
    flown = [o for o in result.outcomes if o not in disarmed]
    steps = [s for o in flown for s in o.steps]
    holds = [h for o in flown for h in o.holds]
    rate_hz = af.control_rate_hz
    if as_json:
        doc: dict[str, object] = {"log": str(result.log), "results": [s.as_json() for s in steps]}
        if holds:
            doc["holds"] = [h.as_json() for h in holds]
        if disarmed:
            doc["disarmed_runs"] = [o.controller for o in disarmed]
        if isinstance(result, HilResult):
            doc["flight_controller"] = result.dialect.value
            doc["armed_s"] = sum(o.armed_ticks for o in result.outcomes) / rate_hz
            doc["link"] = {
                **dataclasses.asdict(result.counters),
                **dataclasses.asdict(result.link),
            }
        print(json.dumps(doc))
    else:
        # repetitions of a step are one row (mean +/- std); the coupling into a_z of a
        # step on another axis is against INDI's on the same step (on an a_z step the
        # peak is the step itself: no ratio)
        groups = _step_groups(steps)
        peak = {k: float(np.mean([s.peak_az for s in g])) for k, g in groups.items()}
        indi = {
            (axis, amp): p
            for (c, axis, amp), p in peak.items()
            if c == ControllerKind.INDI.value and axis != "a_z"
        }
        repeated = any(len(g) > 1 for g in groups.values())
        table = Table(title=f"{seq.name} on {af.name}  (log: {result.log})")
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
        for (law, axis, amplitude), group in groups.items():
            ref = indi.get((axis, amplitude))
            ratio = "-" if not ref else f"{abs(peak[law, axis, amplitude]) / abs(ref):.3f}"
            rises = [s.rise_time_s for s in group if s.rise_time_s is not None]
            rise = _mean_std(rises, 1e3, ".1f")
            if rises and len(rises) < len(group):
                rise += f" ({len(rises)} of {len(group)})"
            table.add_row(
                law,
                axis,
                f"{amplitude:+g}",
                *([str(len(group))] if repeated else []),
                rise,
                _mean_std([s.peak_az for s in group], 1.0, "+.4f"),
                ratio,
            )
        if steps:
            out.print(table)
        ended = not (result.interrupted or result.error is not None)
        px4 = isinstance(result, HilResult) and result.dialect is Dialect.PX4
        if px4:  # PX4's simulator: there is no step of ours to measure, nor hover to hold
            holds, ended = [], False
        _print_holds_and_limits(seq.name, steps, holds, ended, allocation if port is None else None)
        for o in disarmed:
            out.print(
                f"{o.controller}: the flight controller stayed disarmed through the run "
                f"({o.ticks / rate_hz:.1f} s): nothing was flown, no figures"
            )
        for o in flown:
            if o.armed_ticks < o.ticks:
                out.print(
                    f"{o.controller}: armed for {o.armed_ticks / rate_hz:.1f} s of "
                    f"{o.ticks / rate_hz:.1f} s"
                )
        t = result.timing
        sim_s = t.ticks / af.control_rate_hz
        out.print(
            f"{sim_s:.1f} s simulated in {t.total_s:.1f} s "
            f"({sim_s / max(t.total_s, 1e-9):.1f}x real time), "
            f"{result.messages} messages recorded"
        )
        if isinstance(result, HilResult):
            out.print(_hil_summary(result))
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


_NO_TERMINAL = (
    "flying real hardware on {port} needs a confirmation: run on a terminal, or pass --yes"
)


def _confirm(plan: Plan, session: LoopbackSession, port: str, bar: Progress) -> None:
    """Ask before the first step on real hardware (a serial port)."""
    minutes = session.n_ticks / session.airframe.control_rate_hz / 60.0
    what = f"{len(session.flights())} runs, {minutes:.1f} min"
    if session.sequence.duration_s >= SERVE_S:
        what = "as its simulator, until stopped"
    question = (
        f"About to fly {session.sequence.name} ({what}) with the flight controller on "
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


_TIMELINE_ROWS = 200
"""Rows of a timeline ``--dry-run`` prints; a longer one is summed up after them."""


def _print_timeline(plan: Plan, kinds: list[ControllerKind] | None = None) -> None:
    table = Table(title=f"{plan.name}: {plan.description}" if plan.description else plan.name)
    for col in ("segment", "axis", "start (s)", "duration (s)", "amplitude", "controller", "rep"):
        table.add_column(col, justify="right" if "(s)" in col or col == "rep" else "left")
    rows = plan.timeline_rows(kinds)
    for r in rows[:_TIMELINE_ROWS]:
        table.add_row(
            r.segment,
            r.axis,
            f"{r.start_s:.3f}",
            f"{r.duration_s:.3f}",
            r.amplitude,
            r.controller if not plan.bench else "bench",
            str(r.repetition),
        )
    out.print(table)
    if len(rows) > _TIMELINE_ROWS:
        out.print(f"... and {len(rows) - _TIMELINE_ROWS} more segments, as above")
    total = sum(seq.duration_s for _, seq in plan.runs(kinds))
    lim = plan.limits
    out.print(
        f"{len(plan.runs(kinds))} runs, {total:.1f} s simulated; order {plan.order.value}"
        + (f", seed {plan.seed}" if plan.order.value == "random" else "")
        + ("; abort limits set" if lim.any else "; no abort limits")
    )


def _bench_plan(
    plan: Plan, af: Airframe, af_text: str, out_path: Path | None, seed: int, dry_run: bool
) -> None:
    """A motor test-bench sequence: open-loop motor steps, the vehicle clamped."""
    from vsqp_link.hil.motorbench import MotorBench
    from vsqp_link.hil.runs import BenchSession, default_log_path, run_bench

    if dry_run:
        _print_timeline(plan)
        return
    test = plan.motor_test(af)
    path = out_path or default_log_path(plan.name)
    session = BenchSession(af, af_text, test, path, imu=ImuConfig(motor_noise_pprz=20.0, seed=seed))
    result = run_bench(session, MotorBench(test))
    out.print(
        f"{test.duration_s:g} s of motor steps recorded to {result.log} ({result.messages} "
        f"messages); identify with: vsqp-link logs identify {result.log}"
    )
    if result.error is not None:
        _fail(result.error)
        raise typer.Exit(2)


@app.command("fc")
def fc_command(
    port: Annotated[
        str,
        typer.Option("--port", "-p", help="Where to serve: udpin:/udpout:/tcp:/tcpin: or serial."),
    ],
    controller: Annotated[
        str, typer.Option("--controller", "-c", help="Law until the bridge selects one.")
    ] = "andi",
    airframe: Annotated[
        Path | None, typer.Option("--airframe", "-a", help="Airframe TOML (default: VSQP).")
    ] = None,
    baud: Annotated[int, typer.Option(help="Serial baud rate.", callback=_BAUD)] = 921600,
    rate: Annotated[
        float | None,
        typer.Option(help="Control rate [Hz]; default: the airframe's.", callback=_RATE_HZ),
    ] = None,
    filter_form: _FilterOption = FilterForm.COMPLEMENTARY,
    cutoff: _CutoffOption = "20",
    allocation: _AllocationOption = Allocation.PINV,
    andi_gain: _AndiGainOption = ActuatorGain.ZOH,
    outer_loops: _OuterLoopsOption = True,
    signing_key: Annotated[Path | None, typer.Option(help="MAVLink 2 signing key file.")] = None,
    sysid: Annotated[int, typer.Option(help="Our system id.", callback=_SYSID)] = 1,
    idle_exit: Annotated[
        float | None,
        typer.Option(help="Exit after this long without traffic \\[s].", callback=_SECONDS),
    ] = None,
    rt_priority: _FcRtPriorityOption = 10,
) -> None:
    """Serve the control laws over MAVLink, as a flight controller in HIL mode would."""
    from vsqp_link.hil.fc_server import FlightControllerServer
    from vsqp_link.hil.link import open_link
    from vsqp_link.hil.priority import realtime_priority
    from vsqp_link.hil.protocol import FC_COMPONENT

    af, _ = _airframe(airframe)
    if rate is not None:
        af = _with_rate(af, rate)
    kind = _kinds([controller])[0]
    config = _law_config(kind, filter_form, cutoff, allocation, andi_gain, outer_loops)
    Controller(af, config)  # a bad setting fails here, before the port opens
    key = None if signing_key is None else load_signing_key(signing_key)
    link = open_link(port, baud, system=sysid, component=FC_COMPONENT, signing_key=key)
    err.print(
        f"vsqp-link fc: serving {kind.value} for {af.name} at {af.control_rate_hz:g} Hz on "
        f"{port}{' (signed)' if key else ''}; Ctrl-C stops"
    )
    try:
        with _stop_on_signals() as stop, realtime_priority(rt_priority) as scheduling:
            if scheduling.refused is not None:
                err.print(f"vsqp-link fc: warning: {scheduling.refused}; answers may be late")
            server = FlightControllerServer(
                link,
                af,
                config,
                idle_exit_s=idle_exit,
                stop=stop,
                warn=lambda line: err.print(f"vsqp-link fc: warning: {line}"),
            )
            server.serve()
    finally:
        link.close()
    incomplete = (
        f", left {server.incomplete} without their state unanswered" if server.incomplete else ""
    )
    if server.closed_by_peer:
        err.print(f"vsqp-link fc: {port}: the other side closed the connection")
    rejected = link.stats.signature_rejected
    refused = f", rejected {rejected} frames for their signature" if rejected else ""
    err.print(f"vsqp-link fc: answered {server.answered} sensor packets{incomplete}{refused}")


param_app = typer.Typer(help="Flight-controller parameters over MAVLink.", no_args_is_help=True)
app.add_typer(param_app, name="param")

_PortOption = Annotated[
    str, typer.Option("--port", "-p", help="Serial device or MAVLink URL.", callback=_url)
]
_BaudOption = Annotated[int, typer.Option(help="Serial baud rate.", callback=_BAUD)]
_KeyOption = Annotated[Path | None, typer.Option(help="MAVLink 2 signing key file.")]
_SysidOption = Annotated[
    int, typer.Option(help="The flight controller's system id.", callback=_SYSID)
]
_WaitOption = Annotated[
    float,
    typer.Option(
        "--timeout",
        help="How long to wait for the flight controller's answer \\[s].",
        callback=_in_range(0.1, 3600),
    ),
]


@contextlib.contextmanager
def _ground_station(
    port: str, baud: int, signing_key: Path | None, fc_sysid: int, timeout_s: float
) -> Iterator[GroundStation]:
    from vsqp_link.hil.link import open_link

    key = None if signing_key is None else load_signing_key(signing_key)
    link = open_link(port, baud, peer_system=fc_sysid, signing_key=key)
    try:
        yield GroundStation(link, fc_system=fc_sysid, timeout_s=timeout_s)
    finally:
        link.close()


@param_app.command("list")
def param_list(
    port: _PortOption,
    baud: _BaudOption = 921600,
    signing_key: _KeyOption = None,
    fc_sysid: _SysidOption = 1,
    timeout: _WaitOption = 5.0,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Every parameter of the flight controller."""
    with _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs:
        values = gs.param_list()
    if as_json:
        print(json.dumps(values))
        return
    for name, value in values.items():
        out.print(f"{name:<16} {value:g}")


@param_app.command("get")
def param_get(
    name: Annotated[str, typer.Argument(help="Parameter name.")],
    port: _PortOption,
    baud: _BaudOption = 921600,
    signing_key: _KeyOption = None,
    fc_sysid: _SysidOption = 1,
    timeout: _WaitOption = 5.0,
) -> None:
    """One parameter of the flight controller."""
    with _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs:
        out.print(f"{name} {gs.param_get(name):g}")


# a negative value ("-5") is the value, not an unknown option
@param_app.command("set", context_settings={"ignore_unknown_options": True})
def param_set(
    name: Annotated[str, typer.Argument(help="Parameter name.")],
    value: Annotated[float, typer.Argument(help="New value.", callback=_in_range())],
    port: _PortOption,
    baud: _BaudOption = 921600,
    signing_key: _KeyOption = None,
    fc_sysid: _SysidOption = 1,
    timeout: _WaitOption = 5.0,
) -> None:
    """Set a parameter; prints the value the flight controller reports back."""
    with _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs:
        out.print(f"{name} {gs.param_set(name, value):g}")


@app.command()
def arm(
    port: _PortOption,
    baud: _BaudOption = 921600,
    signing_key: _KeyOption = None,
    fc_sysid: _SysidOption = 1,
    timeout: _WaitOption = 5.0,
) -> None:
    """Arm the flight controller."""
    with _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs:
        gs.arm(True)
    out.print("armed")


@app.command()
def disarm(
    port: _PortOption,
    baud: _BaudOption = 921600,
    signing_key: _KeyOption = None,
    fc_sysid: _SysidOption = 1,
    timeout: _WaitOption = 5.0,
) -> None:
    """Disarm the flight controller."""
    with _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs:
        gs.arm(False)
    out.print("disarmed")


class _HilStatus:
    """The live status line of a HIL run: rates in and out, drops, errors, loop, step."""

    def __init__(self, bar: Progress, task: TaskID) -> None:
        self.bar, self.task = bar, task
        self.fc: MavlinkFlightController | None = None
        self.step = "hover"
        self._last = (time.monotonic(), 0, 0, 0)

    def watch(self, fc: MavlinkFlightController) -> None:
        self.fc = fc

    def marker(self, marker: Marker) -> None:
        if marker.kind == "step_start":
            self.step = f"{marker.controller} {marker.axis} {marker.amplitude:+g}"
        elif marker.kind in ("step_end", "run_start"):
            self.step = f"{marker.controller} hover"

    def record(self, *args: object) -> None:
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


def _with_rate(af: Airframe, rate: float) -> Airframe:
    if not rate > 0:
        raise ConfigError(f"--rate must be positive, got {rate:g}")
    return af.with_control_rate(rate)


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


@airframe_app.command("show")
def airframe_show(
    file: Annotated[Path | None, typer.Argument(help="Airframe TOML (default: VSQP).")] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Print the airframe, its effectiveness matrices, eps_y and hover trim."""
    af, _ = _airframe(file)
    names = [m.name for m in af.motors]
    if as_json:
        print(
            json.dumps(
                {
                    "name": af.name,
                    "mass_kg": af.mass_kg,
                    "inertia_kg_m2": af.inertia_kg_m2.tolist(),
                    "motors": names,
                    "outputs": list(OUTPUTS),
                    "F_u": af.F_u.tolist(),
                    "F_udot": af.F_udot.tolist(),
                    "eps_u": af.eps_u.tolist(),
                    "eps_y": af.eps_y.tolist(),
                    "hover_trim_pprz": af.hover_trim.tolist(),
                }
            )
        )
        return
    out.print(f"[bold]{af.name}[/bold]  {af.description}")
    out.print(
        f"mass {af.mass_kg:g} kg, inertia {af.inertia_kg_m2.tolist()} kg m^2, "
        f"control rate {af.control_rate_hz:g} Hz"
    )
    for title, matrix, fmt in (("F_u", af.F_u, "{:+.4e}"), ("F_udot", af.F_udot, "{:+.4e}")):
        table = Table(title=f"{title} (rows: outputs, columns: motors)")
        table.add_column("output")
        for n in names:
            table.add_column(n, justify="right")
        for name, row in zip(OUTPUTS, matrix, strict=True):
            table.add_row(name, *(fmt.format(v) for v in row))
        out.print(table)
    table = Table(title="motors")
    for col in ("motor", "eps_u (rad/s)", "hover trim (pprz)", "range (pprz)"):
        table.add_column(col, justify="right")
    for m, e, u in zip(af.motors, af.eps_u, af.hover_trim, strict=True):
        table.add_row(m.name, f"{e:g}", f"{u:.0f}", f"{m.min_pprz:g}..{m.max_pprz:g}")
    out.print(table)
    out.print(
        "eps_y (rad/s): " + ", ".join(f"{n} {e:g}" for n, e in zip(OUTPUTS, af.eps_y, strict=True))
    )


@sequence_app.command("list")
def sequence_list() -> None:
    """The built-in sequences (`vsqp-link sequence show NAME` prints one)."""
    table = Table()
    for col in ("name", "runs", "duration (s)", "segments", "description"):
        table.add_column(col)
    for p in BUILTIN_PLANS.all():
        segments = "; ".join(
            f"{s.kind.value}" + (f" {s.axis} {s.amplitude:+g}" if s.axis else "")
            for s in p.segments[:4]
        ) + (" ..." if len(p.segments) > 4 else "")
        runs = p.runs()
        total = sum(seq.duration_s for _, seq in runs)
        table.add_row(p.name, str(len(runs)), f"{total:g}", segments, p.description)
    out.print(table)


@sequence_app.command("check")
def sequence_check(
    file: Annotated[str, typer.Argument(help="Sequence file (or a built-in name).")],
    airframe: Annotated[
        Path | None, typer.Option("--airframe", "-a", help="Check amplitudes against it.")
    ] = None,
) -> None:
    """Validate a sequence file: every error names the file, line and key."""
    af, _ = _airframe(airframe)
    plan = resolve_plan(file, af)
    runs = plan.runs()
    total = sum(seq.duration_s for _, seq in runs)
    out.print(
        f"{file}: ok: {plan.name}, {_count(len(plan.segments), 'segment')} x "
        f"{_count(plan.repetitions, 'repetition')}, {_count(len(runs), 'run')}, {total:g} s"
    )


@sequence_app.command("show")
def sequence_show(
    file: Annotated[str, typer.Argument(help="Sequence file or built-in name.")],
    controller: Annotated[
        list[str] | None, typer.Option("--controller", "-c", help="Override the laws.")
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Draw the references over time (PNG).")
    ] = None,
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    toml: Annotated[bool, typer.Option("--toml", help="Print the sequence as TOML.")] = False,
) -> None:
    """The timeline as a table: segment, axis, start, duration, amplitude, controller."""
    af, _ = _airframe(airframe)
    plan = resolve_plan(file, af)
    kinds = _kinds(controller) if controller else None
    if toml:
        print(plan_to_toml(plan), end="")
        return
    _print_timeline(plan, kinds)
    if plot is not None:
        from vsqp_link.analysis.plots import reference_figure

        written = _save_figure(reference_figure(plan.runs(kinds), af), plot, dpi=120)
        out.print(f"references drawn to {written}")


@study_app.command("filtering")
def study_filtering(
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    cutoffs: Annotated[
        str, typer.Option(help="Comma-separated cut-offs [Hz]; 'none' = off.")
    ] = "5,10,20,50,none",
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """ANDI/INDI a_z peak on a unit yaw step, per filter form, cut-off and ANDI gain."""
    from vsqp_link.studies import filtering_study

    af, _ = _airframe(airframe)
    cuts = [_cutoff(c.strip()) for c in cutoffs.split(",")]
    rows = [(gain, r) for gain in ActuatorGain for r in filtering_study(af, cuts, andi_gain=gain)]
    if as_json:
        print(
            json.dumps(
                {
                    "airframe": af.name,
                    "rows": [
                        {
                            "andi_gain": gain.value,
                            "form": r.form,
                            "cutoff_hz": r.cutoff_hz,
                            "indi_peak_az": r.indi_peak_az,
                            "andi_peak_az": r.andi_peak_az,
                            "ratio": r.ratio,
                        }
                        for gain, r in rows
                    ],
                }
            )
        )
        return
    table = Table(title="|ANDI/INDI| a_z peak: unit yaw step, perfect sensors, inner loop")
    for col in ("ANDI gain", "form", "cut-off Hz", "INDI a_z", "ANDI a_z", "ratio"):
        table.add_column(col, justify="right", no_wrap=True)
    for gain, r in rows:
        table.add_row(
            gain.value,
            r.form,
            _fmt(r.cutoff_hz, 1, "g"),
            f"{r.indi_peak_az:+.4f}",
            f"{r.andi_peak_az:+.5f}",
            f"{r.ratio:.3f}",
        )
    out.print(table)


@study_app.command("saturation")
def study_saturation(
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    amplitude: Annotated[
        float, typer.Option(help="Yaw step \\[rad/s^2].", callback=_in_range(-1e3, 1e3))
    ] = 2.5,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """A yaw step that saturates the fast motors, WLS allocation weighted to a_z."""
    from vsqp_link.sequences import Sequence, Step
    from vsqp_link.studies import ATTAIN_FRACTION, saturation_study

    af, _ = _airframe(airframe)
    seq = Sequence("yaw-step-saturating", 3.0, (Step("r_dot", amplitude, 1.0, 0.5),))
    r = saturation_study(af, seq)
    if as_json:
        print(
            json.dumps(
                {
                    "amplitude": r.amplitude,
                    "attainable": r.attainable,
                    "max_az_error": r.max_az_error,
                    "time_to_attain_s": r.time_to_attain_s,
                    "saturated_fraction": r.saturated_fraction,
                }
            )
        )
        return
    table = Table(
        title=f"yaw step {amplitude:+g} rad/s^2, WLS allocation; the motors allow "
        f"{r.attainable:+.3f} rad/s^2 at hover"
    )
    for col in (
        "controller",
        "max |a_z - demand| (m/s^2)",
        f"to {ATTAIN_FRACTION:.0%} of attainable r_dot (ms)",
        "ticks with a motor at a limit",
    ):
        table.add_column(col, justify="right")
    for k, v in r.max_az_error.items():
        attained = r.time_to_attain_s[k]
        table.add_row(
            k,
            f"{v:.2e}",
            _optional(None if attained is None else attained * 1e3, ".0f"),
            f"{r.saturated_fraction[k]:.0%}",
        )
    out.print(table)


def _parse_sweep(text: str) -> np.ndarray:
    """``e2/e1=LO:HI`` or ``e2/e1=LO:HI:POINTS`` into the ratios to sweep."""
    match = re.fullmatch(r"\s*e2/e1\s*=\s*([0-9.]+)\s*:\s*([0-9.]+)(?:\s*:\s*([0-9]+))?\s*", text)
    if not match:
        raise ConfigError(f"--sweep: expected e2/e1=LO:HI[:POINTS], e.g. e2/e1=1:10, got {text!r}")
    lo, hi = float(match.group(1)), float(match.group(2))
    points = int(match.group(3) or 19)
    if not (1.0 <= lo < hi) or points < 2:
        raise ConfigError(f"--sweep: need 1 <= LO < HI and at least 2 points, got {text!r}")
    return np.linspace(lo, hi, points)


def _optional(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


@app.command()
def coupling(
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    rate: Annotated[
        float | None,
        typer.Option(
            help="Control rate [Hz] for --discrete (default: airframe's).", callback=_RATE_HZ
        ),
    ] = None,
    discrete: Annotated[
        bool, typer.Option("--discrete", help="The loop as implemented, with filters and delays.")
    ] = False,
    plot: Annotated[Path | None, typer.Option(help="Folder for Bode plots (PNG).")] = None,
    sweep: Annotated[
        str | None, typer.Option(help="Strongest INDI coupling over e2/e1=LO:HI[:POINTS].")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Closed-loop coupling of INDI, ANDI and LL-INDI, predicted from the airframe."""
    from vsqp_link.analysis.coupling import coupling_report, heterogeneity_sweep

    if plot is not None:
        from vsqp_link.analysis import plots  # matplotlib only when plotting

    af, _ = _airframe(airframe)
    if rate is not None:
        if not rate > 0:
            raise ConfigError(f"--rate must be positive, got {rate}")
        af = dataclasses.replace(af, control_rate_hz=rate)
    if plot is not None:
        if plot.suffix.lower() in (".png", ".pdf", ".svg", ".jpg"):
            raise ConfigError(
                f"--plot: a folder for the figures (there are several), got the file name {plot}"
            )
        try:
            plot.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--plot: cannot create {plot}: {exc.strerror}") from None
    if sweep is not None:
        rows = heterogeneity_sweep(af, _parse_sweep(sweep))
        if plot is not None:
            plots.sweep(rows, f"{af.name}: strongest INDI coupling").savefig(
                plot / "sweep.png", dpi=110
            )
            err.print(f"figure written to {plot / 'sweep.png'}")
        if as_json:
            print(
                json.dumps(
                    {"airframe": af.name, "sweep": [{"ratio": r, **p.as_json()} for r, p in rows]}
                )
            )
            return
        table = Table(title=f"{af.name}: strongest INDI coupling as e2/e1 grows (e1 kept)")
        for col in ("e2/e1", "entry", "peak", "at (rad/s)", "closed form"):
            table.add_column(col, justify="right")
        for r, p in rows:
            table.add_row(
                f"{r:.2f}",
                "decoupled" if p.decoupled else f"{p.input} to {p.output}",
                f"{p.magnitude:.4g}",
                f"{p.frequency_rad_s:.2f}",
                _optional(p.predicted_magnitude, ".4g"),
            )
        out.print(table)
        return
    report = coupling_report(af, discrete=discrete)
    if plot is not None:
        names: list[str] = []

        def save(fig: Any, name: str) -> None:
            fig.savefig(plot / name, dpi=110)
            names.append(name)

        for name, loop in report.loops.items():
            save(plots.bode_matrix(loop, f"{name}: closed loop, {af.name}"), f"bode-{name}.png")
        strongest = report.strongest("indi")
        loop = report.loops["indi"]
        j = OUTPUTS.index(strongest.input)
        band = next(
            b for b in report.bandwidths if b.controller == "indi" and b.output == strongest.input
        )
        save(
            plots.diagonal_vs_first_orders(
                loop,
                j,
                band.slowest_actuator_rad_s,
                band.fastest_actuator_rad_s,
                f"INDI {strongest.input}: between first orders (paper Fig. 4)",
            ),
            "fig4-diagonal.png",
        )
        save(
            plots.off_diagonal_peak(
                loop, strongest, f"INDI {strongest.input} to {strongest.output} (paper Fig. 5)"
            ),
            "fig5-coupling.png",
        )
        err.print(f"figures written to {plot}: {', '.join(names)}")
    if as_json:
        print(json.dumps(report.as_json()))
        return
    mode = f"discrete, {af.control_rate_hz:g} Hz" if discrete else "continuous"
    table = Table(title=f"{af.name}: off-diagonal peaks ({mode})")
    for col in ("controller", "input", "output", "peak", "at (rad/s)", "closed form", "at"):
        table.add_column(col, justify="right")
    for p in report.peaks:
        if p.decoupled:
            continue
        table.add_row(
            p.controller,
            p.input,
            p.output,
            f"{p.magnitude:.4g}",
            f"{p.frequency_rad_s:.2f}",
            _optional(p.predicted_magnitude, ".4g"),
            _optional(p.predicted_frequency_rad_s, ".2f"),
        )
    out.print(table)
    for name in ("indi", "andi", "ll-indi"):
        n_dec = sum(1 for p in report.peaks if p.controller == name and p.decoupled)
        n_all = sum(1 for p in report.peaks if p.controller == name)
        out.print(f"{name}: {n_dec} of {n_all} off-diagonal entries decoupled (< 1e-9)")
    table = Table(title="diagonal: -3 dB bandwidth (rad/s)")
    for col in ("controller", "output", "bandwidth", "slowest", "fastest", "between (Fig. 4)"):
        table.add_column(col, justify="right")
    for b in report.bandwidths:
        between = (
            "-" if b.between_first_orders is None else ("yes" if b.between_first_orders else "no")
        )
        table.add_row(
            b.controller,
            b.output,
            _optional(b.bandwidth_rad_s, ".2f"),
            f"{b.slowest_actuator_rad_s:g}",
            f"{b.fastest_actuator_rad_s:g}",
            between,
        )
    out.print(table)


@app.command()
def montecarlo(
    parameter: Annotated[
        list[str] | None,
        typer.Option("--parameter", "-p", help="Uncertain: e1, e2, k1, k2, tau1, ...; repeat."),
    ] = None,
    uncertainty: Annotated[
        float,
        typer.Option(help="Relative, uniform +/- (0 to 1).", callback=_in_range(above=0, below=1)),
    ] = 0.25,
    n: Annotated[
        int,
        typer.Option("--n", help="Realisations.", callback=_in_range(1, 100_000_000)),
    ] = 500,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the draws.")] = 0,
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    plot: Annotated[Path | None, typer.Option(help="Envelope figure (PNG), like Fig. 8.")] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """ANDI with an uncertain actuator model inverted: yaw step, a_z peaks (Fig. 8)."""
    from vsqp_link.studies import UNIT_YAW_STEP, monte_carlo, monte_carlo_memory_bytes

    _fits_in_memory(f"--n {n}", monte_carlo_memory_bytes(n))
    af, _ = _airframe(airframe)
    names = [p for item in (parameter or ["e2"]) for p in item.split(",") if p.strip()]
    total = int(round(UNIT_YAW_STEP.duration_s * af.control_rate_hz))
    if plot is not None:
        _figure_path(plot)  # before the realisations, not after
    with _progress(quiet=as_json) as bar:
        task = bar.add_task(f"{n} realisations", total=total)
        run = monte_carlo(af, names, uncertainty, n, seed, lambda k: bar.advance(task, k))
    s = run.summary
    if plot is not None:
        from vsqp_link.analysis import plots  # matplotlib only when plotting

        fig = plots.envelope(
            run.t_s,
            run.indi_az,
            run.andi_nominal_az,
            run.andi_az,
            f"{af.name}: yaw step, {', '.join(names)} +/- {uncertainty:.0%}",
        )
        err.print(f"envelope drawn to {_save_figure(fig, plot, dpi=110)}")
    if as_json:
        print(json.dumps(s.as_json()))
        return
    table = Table(
        title=f"{af.name}: {n} ANDI realisations, {', '.join(names)} +/- "
        f"{uncertainty:.0%} in the inversion, seed {seed}"
    )
    table.add_column("figure")
    table.add_column("peak a_z (m/s^2)", justify="right")
    table.add_row("INDI", f"{s.indi_peak_az:+.4f}")
    table.add_row("ANDI nominal", f"{s.andi_nominal_peak_az:+.4f}")
    table.add_row("ANDI worst realisation", f"{s.andi_worst_peak_az:+.4f}")
    for k, v in s.percentiles.items():
        table.add_row(f"ANDI |peak|, {k}", f"{v:.4f}")
    out.print(table)
    out.print(
        f"worst ANDI / INDI: {abs(s.andi_worst_peak_az) / abs(s.indi_peak_az):.2f}; "
        f"realisations worse than INDI: {s.fraction_worse_than_indi:.1%}"
    )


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


@logs_app.command("analyze")
def logs_analyze(
    log: Annotated[Path, typer.Argument(help="MCAP file of vsqp-link.")],
    cutoff: Annotated[
        str,
        typer.Option(
            help="Zero-phase post-filter cut-off \\[rad/s], or 'none'.",
            callback=_cutoff_check("rad/s", math.pi * 100_000),
        ),
    ] = "40",
    axis: Annotated[str | None, typer.Option(help="Only steps on this axis.")] = None,
    controller: Annotated[str | None, typer.Option(help="Only this controller.")] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Step statistics over repetitions: mean, std, rise, overshoot, settling, coupling."""
    from vsqp_link.logs.analyze import analyze_log
    from vsqp_link.logs.reader import read_warnings

    with _progress(quiet=as_json) as bar:
        stats = analyze_log(
            _existing(log), _cutoff(cutoff, "rad/s"), axis, controller, _steps_read(bar)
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
            callback=_cutoff_check("rad/s", math.pi * 100_000),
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


@app.command("motor-test")
def motor_test(
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    out_path: Annotated[Path | None, typer.Option("--out", "-o", help="MCAP file.")] = None,
    actuators: Annotated[
        ActuatorModel, typer.Option(help="Motors: first-order or realistic.")
    ] = ActuatorModel.REALISTIC,
    noise_pprz: Annotated[
        float,
        typer.Option(help="Motor-speed sensor noise \\[pprz].", callback=_in_range(0, 1e4)),
    ] = 20.0,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the sensor noise.")] = 0,
) -> None:
    """A motor test bench: step commands of several magnitudes, the vehicle clamped."""
    from vsqp_link.hil.motorbench import MotorBench, motor_step_test
    from vsqp_link.hil.runs import BenchSession, default_log_path, run_bench

    af, af_text = _airframe(airframe)
    if noise_pprz < 0:
        raise ConfigError(f"--noise-pprz must be zero or positive, got {noise_pprz}")
    test = motor_step_test(af)
    path = out_path or default_log_path("motor-test")
    session = BenchSession(
        af, af_text, test, path, actuators, ImuConfig(motor_noise_pprz=noise_pprz, seed=seed)
    )
    result = run_bench(session, MotorBench(test))
    out.print(
        f"{test.duration_s:g} s of motor steps recorded to {result.log} "
        f"({result.messages} messages); identify with: vsqp-link logs identify "
        f"{result.log}"
    )
    if result.error is not None:
        _fail(result.error)
        raise typer.Exit(2)


@app.command()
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
    """Speed and memory: the loopback loop, the MAVLink HIL path (benchmarks/)."""
    from vsqp_link._bench_loader import load_benchmarks

    if only not in (None, "loop", "hil"):
        raise ConfigError(f"--only: expected 'loop' or 'hil', got {only!r}")
    results = load_benchmarks().run_all(
        minutes=minutes, progress=not as_json, only=only, realtime_s=realtime_s
    )
    if as_json:
        print(json.dumps(results))
        return
    table = Table(title="vsqp-link bench")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for k, v in results.items():
        table.add_row(k, f"{v:.3g}" if isinstance(v, float) else str(v))
    out.print(table)


@app.callback(invoke_without_command=True)
def _root(
    version: Annotated[bool, typer.Option("--version", help="Print the version.")] = False,
) -> None:
    if version:
        print(f"vsqp-link {__version__}")
        raise typer.Exit()


def _fail(message: str) -> None:
    """One line on stderr, whatever the terminal width."""
    print(f"vsqp-link: error: {' '.join(message.split())}", file=sys.stderr)


@contextlib.contextmanager
def _stop_on_signals() -> Iterator[StopRequest]:
    """Ctrl-C and SIGTERM request a stop at the next tick, so the log stays consistent;
    a second one interrupts at once."""
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def request(signum: int, frame: object) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.request("the user (Ctrl-C)" if signum == signal.SIGINT else signal.strsignal(signum))

    previous = {s: signal.signal(s, request) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM ends a run as Ctrl-C does: the log is finished


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app; user errors become one line and exit code 2."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        return _run(argv)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


_FLAG_PAIRS = (
    ("--realtime", "--lockstep"),
    ("--noise", "--no-noise"),
    ("--outer-loops", "--no-outer-loops"),
)
"""Options that say yes and no to one thing: given both, a command line contradicts
itself (the parser would take the last)."""


def _contradiction(argv: list[str]) -> str | None:
    given = set(argv[: argv.index("--")] if "--" in argv else argv)
    for yes, no in _FLAG_PAIRS:
        if yes in given and no in given:
            return f"{yes} and {no} contradict each other: give one"
    return None


def _run(argv: list[str] | None) -> int:
    contradiction = _contradiction(sys.argv[1:] if argv is None else argv)
    if contradiction is not None:
        _fail(contradiction)
        return 2
    try:
        rv = app(args=argv, prog_name="vsqp-link", standalone_mode=False)
    except VsqpLinkError as exc:
        _fail(str(exc))
        return 2
    except typer.Exit as exc:
        return int(getattr(exc, "exit_code", 0) or 0)
    except (KeyboardInterrupt, typer.Abort):
        print("vsqp-link: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        # usage errors (bad flag or value) of Typer's command-line parser
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            _fail(exc.format_message())
            return int(exc.exit_code)
        raise
    return rv if isinstance(rv, int) else 0


def entry() -> None:
    """Console script ``vsqp-link``."""
    sys.exit(main())
