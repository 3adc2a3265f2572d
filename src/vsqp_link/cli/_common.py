"""What the commands share: the consoles, the checks of
options as they are parsed, and the printing helpers.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.measure import Measurement
from rich.progress import (
    BarColumn,
    Progress,
    ProgressColumn,
    Task,
    TaskID,
    TextColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

from vsqp_link.airframe import (
    MAX_RATE_HZ,
    Airframe,
    default_airframe,
    default_airframe_text,
    parse_airframe,
)
from vsqp_link.analysis.repetitions import group_steps
from vsqp_link.analysis.steps import STEPPED_AXES, STEPPED_UNITS, HoldResult, StepResult
from vsqp_link.cli._paths import figure_kind, output_file, write_output
from vsqp_link.control import (
    LAWS,
    ActuatorGain,
    Allocation,
    ControllerConfig,
    FilterForm,
    LawConfig,
    LawName,
    OuterLoopConfig,
    PipelineConfig,
    law_of,
)
from vsqp_link.errors import AirframeError, ConfigError, VsqpLinkError, read_text_file
from vsqp_link.hil.bridge import StopRequest
from vsqp_link.hil.link import check_url
from vsqp_link.plans import Plan
from vsqp_link.usertext import shown

if TYPE_CHECKING:
    from vsqp_link.logs.live import LiveServer


class _TextConsole(Console):
    """A console that prints every string as the text it is, its own and a user's alike
    (names, descriptions, messages and paths come from files, logs and flight
    controllers): no markup, no emoji codes, no highlighting, and the characters a
    terminal acts on escaped (:func:`~vsqp_link.usertext.shown`). ``[deg/s]`` stays,
    ``[/bold]`` is no error, an escape sequence moves no cursor."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(markup=False, emoji=False, highlight=False, **kwargs)

    def render_str(self, text: str, **kwargs: Any) -> Text:
        # (every string printed, a table's cells and titles among them, passes here)
        return super().render_str(shown(text), **kwargs)


# piped output gets room for the wider tables; a terminal keeps its own width
# soft_wrap: a line of text is never broken (a path cut in two cannot be copied or
# grepped); tables are still laid out to the width
out = _TextConsole(width=None if sys.stdout.isatty() else 140, soft_wrap=True)


err = _TextConsole(stderr=True, soft_wrap=True)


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
    groups = group_steps(steps)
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


def _mean_std_text(mean: float | None, std: float | None, scale: float, spec: str) -> str:
    """``mean +/- std`` times ``scale`` (``-`` without a mean, no std without one)."""
    if mean is None:
        return "-"
    text = f"{mean * scale:{spec}}"
    return text if std is None else f"{text} +/- {std * scale:{spec.lstrip('+')}}"


def _unsettled_note(
    controller: str, axis: str, amplitude: float, unsettled: int, steps: int, worst: float
) -> str:
    """The note on steps that started before the vehicle settled (``hil``, ``analyze``)."""
    unit = STEPPED_UNITS[STEPPED_AXES.index(axis)]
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


def _figure_path(path: Path, option: str = "--plot", inputs: Iterable[Path | None] = ()) -> Path:
    """The file a ``--plot FILE`` figure goes to, checked before any work is done
    (:func:`~vsqp_link.cli._paths.output_file`; ``inputs``: what the command reads).

    A name without an extension gets ``.png`` (as matplotlib would add silently); a
    folder is refused, where matplotlib would write ``FOLDER.png`` beside it.
    """
    if not path.suffix and path.name not in ("", ".", "..") and not os.path.isdir(path):
        path = path.with_suffix(".png")
    return output_file(path, option, figure_kind(path), inputs)


def _save_figure(
    fig: Any, path: Path, dpi: int, option: str = "--plot", inputs: Iterable[Path | None] = ()
) -> Path:
    """Save a figure where ``--plot`` says (checked again: :func:`_figure_path`), in the
    format its extension names, and return the file written."""
    path = _figure_path(path, option, inputs)
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format=path.suffix.lstrip(".").lower(), dpi=dpi)
    except ValueError as exc:  # an extension matplotlib has no writer for
        raise ConfigError(f"{option}: {exc}") from None
    write_output(path, buffer.getvalue(), option)
    return path


def _airframe(path: Path | None) -> tuple[Airframe, str]:
    if path is None:
        return default_airframe(), default_airframe_text()
    text = read_text_file(path, "airframe file", AirframeError)
    return parse_airframe(text, source=str(path)), text


def _kinds(names: list[str] | None) -> list[LawName]:
    """``--controller``: the laws named (repeated, or comma-separated); every law of the
    registry where none is."""
    if not names:
        return list(LAWS)
    try:
        return [law_of(name).name for item in names for name in item.split(",")]
    except ConfigError as exc:
        raise ConfigError(f"--controller: {exc}") from None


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


_RATE_HZ = _in_range(above=0, hi=MAX_RATE_HZ)


def _available_memory_bytes() -> int | None:
    """What this process may still take: the smaller of the memory the system has
    available and the address-space limit set on it (None where neither is known)."""
    limits = []
    try:
        import resource  # (POSIX; Linux's /proc below)

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            with open("/proc/self/statm", encoding="ascii") as f:
                size = int(f.read().split()[0]) * resource.getpagesize()
            limits.append(soft - size)
    except (ImportError, OSError):
        pass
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
    typer.Option(
        help="Butterworth cut-off [Hz], or 'none'.", callback=_cutoff_check("Hz", MAX_RATE_HZ / 2)
    ),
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


LIVE_DEFAULT = "127.0.0.1:8765"
"""Where ``--live`` given alone serves the live view."""


def _live_check(value: str | None) -> str | None:
    if value is not None:
        from vsqp_link.logs.live import parse_address

        try:
            parse_address(value)
        except ConfigError as exc:
            raise typer.BadParameter(str(exc).removeprefix("--live: ")) from None
    return value


_LiveOption = Annotated[
    str | None,
    typer.Option(
        "--live",
        metavar="[HOST:PORT]",
        help=f"Stream the log's channels live to Foxglove (its WebSocket protocol) at "
        f"HOST:PORT; alone, {LIVE_DEFAULT}. A slow client loses messages, never the loop "
        "a tick.",
        callback=_live_check,
    ),
]


def _live_server(address: str | None, n_actuators: int, rounded: bool = True) -> LiveServer | None:
    """The live view of ``--live``, listening; None without the option. ``rounded``: as
    the log's ticks are (``--exact-log``)."""
    if address is None:
        return None
    from vsqp_link.logs.live import LiveServer, parse_address
    from vsqp_link.logs.recorder import channel_descriptions

    host, port = parse_address(address)
    return LiveServer(channel_descriptions(n_actuators, rounded), host, port).start()


_RtPriorityOption = Annotated[
    int,
    typer.Option(
        min=0,
        max=99,
        help="SCHED_FIFO priority of the loop while it keeps the wall clock (0: normal "
        "scheduling); without the right to it, normal, with a warning.",
    ),
]


_SpinOption = Annotated[
    float | None,
    typer.Option(
        "--spin-us",
        callback=_in_range(0, 1e6),
        help="How long a wait polls before it sleeps \\[us]: the start of a wait for the "
        "other side's answer, the end (200 at most) of a real-time tick's wait; polling "
        "sees the bytes or the time without waking a sleeping process (default: 500 with "
        "two cores or more, else 0; 0 turns polling off).",
    ),
]


def _spin_s(spin_us: float | None) -> float:
    """``--spin-us`` in seconds; the machine's default without it."""
    from vsqp_link.hil.priority import default_spin_s

    return default_spin_s() if spin_us is None else spin_us * 1e-6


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
    kind: LawName,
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


class _DescriptionColumn(ProgressColumn):
    """A task's description as text (it names a sequence or a file): as
    :class:`_TextConsole` prints it."""

    def render(self, task: Task) -> Text:
        return Text(shown(task.description))


def _progress(quiet: bool, thread: bool = True) -> Progress:
    """A progress bar on stderr, shown only on a terminal and not with --json.

    ``thread=False``: the bar is drawn by :func:`_advancing` alone, not by a thread of
    its own; work shared with forked workers (``vsqp_link.workers``) asks for it.
    """
    return Progress(
        _DescriptionColumn(),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        console=err,
        transient=True,
        disable=quiet or not err.is_terminal,
        auto_refresh=thread,
    )


def _advancing(bar: Progress, description: str, total: int) -> Callable[[int], None]:
    """A task of ``total`` on ``bar``, and the callback that advances it and draws it."""
    task = bar.add_task(description, total=total)

    def advance(k: int) -> None:
        bar.advance(task, k)
        bar.refresh()

    return advance


def _check_workers(value: int | None) -> int | None:
    if value is not None and value < 1:
        raise typer.BadParameter(f"must be at least 1, got {value}")
    return value


_WorkersOption = Annotated[
    int | None,
    typer.Option(
        "--workers",
        "-j",
        help="Processes to share the work (default: every core this process may use).",
        callback=_check_workers,
        show_default=False,
    ),
]


def _workers(value: int | None) -> int:
    """The ``--workers`` given, or every core."""
    from vsqp_link.workers import available

    return available() if value is None else value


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


_TIMELINE_ROWS = 200
"""Rows of a timeline ``--dry-run`` prints; a longer one is summed up after them."""


def _print_timeline(plan: Plan, kinds: list[LawName] | None = None) -> None:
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


def _warn(text: str) -> None:
    """A warning of a run (a flight controller's, a link's) on stderr, as text."""
    print(shown(text), file=sys.stderr)


def _fail(message: str) -> None:
    """One line on stderr, whatever the terminal width and whatever the message quotes
    (the characters a terminal acts on escaped)."""
    print(f"vsqp-link: error: {shown(' '.join(message.split()))}", file=sys.stderr)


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


def _optional(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _with_rate(af: Airframe, rate: float) -> Airframe:
    """The airframe at ``--rate`` (checked as the line is parsed: ``_RATE_HZ``)."""
    return af.with_control_rate(rate)
