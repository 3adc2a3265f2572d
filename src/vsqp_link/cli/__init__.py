"""The ``vsqp-link`` command line: parse, call, print.

One module per command group: ``hil``; ``watch``; ``mavlink`` (``fc``, ``param``,
``arm``, ``disarm``); ``logs``; ``analyses`` (``coupling``, ``montecarlo``, ``study``,
``motor-test``); ``files`` (``airframe``, ``sequence``, ``layout``); ``bench``; the
checks of options they share in :mod:`vsqp_link.cli._common`. The app, its groups and
which function each command is are all here (:data:`COMMANDS`).

Errors a user can cause end in one line on stderr and exit code 2; Ctrl-C during a
run finishes the log, prints what ran and exits 130.
"""

from __future__ import annotations

import inspect
import signal
import sys
import threading
from collections.abc import Callable
from typing import Annotated

import typer

from vsqp_link import __version__
from vsqp_link.cli import analyses, bench, files, hil, logs, mavlink, watch
from vsqp_link.cli._common import LIVE_DEFAULT, _fail
from vsqp_link.errors import VsqpLinkError

__all__ = ["COMMANDS", "app", "entry", "main"]

app = typer.Typer(
    name="vsqp-link",
    help="MAVLink HIL bridge and ground station for ANDI, INDI and LL-INDI on the VSQP.",
    pretty_exceptions_show_locals=False,
    no_args_is_help=True,
    add_completion=False,
)
_GROUPS = {
    "airframe": typer.Typer(help="Inspect airframe files.", no_args_is_help=True),
    "study": typer.Typer(help="Studies of the control laws (no log).", no_args_is_help=True),
    "sequence": typer.Typer(help="Step sequences.", no_args_is_help=True),
    "logs": typer.Typer(help="Inspect, validate and repair MCAP logs.", no_args_is_help=True),
    "param": typer.Typer(help="Flight-controller parameters over MAVLink.", no_args_is_help=True),
}
for _name, _group in _GROUPS.items():
    app.add_typer(_group, name=_name)

COMMANDS: tuple[tuple[str | None, str, Callable[..., None]], ...] = (
    # (group, or None for the app; the command's name; its function), in --help's order
    (None, "hil", hil.hil),
    (None, "watch", watch.watch),
    (None, "fc", mavlink.fc_command),
    ("param", "list", mavlink.param_list),
    ("param", "get", mavlink.param_get),
    ("param", "set", mavlink.param_set),
    ("param", "load", mavlink.param_load),
    (None, "arm", mavlink.arm_command),
    (None, "disarm", mavlink.disarm_command),
    ("study", "filtering", analyses.study_filtering),
    ("study", "saturation", analyses.study_saturation),
    (None, "coupling", analyses.coupling),
    (None, "montecarlo", analyses.montecarlo),
    (None, "motor-test", analyses.motor_test),
    (None, "bench", bench.bench),
    ("airframe", "show", files.airframe_show),
    ("sequence", "list", files.sequence_list),
    ("sequence", "check", files.sequence_check),
    ("sequence", "show", files.sequence_show),
    ("airframe", "px4-params", files.airframe_px4_params),
    (None, "layout", files.layout_command),
    ("logs", "info", logs.logs_info),
    ("logs", "check", logs.logs_check),
    ("logs", "recover", logs.logs_recover),
    ("logs", "import", logs.logs_import),
    ("logs", "analyze", logs.logs_analyze),
    ("logs", "plot", logs.logs_plot),
    ("logs", "export", logs.logs_export),
    ("logs", "identify", logs.logs_identify),
)
"""Every command: the group it is in, its name, the function that parses and prints it."""
_SETTINGS: dict[tuple[str | None, str], dict[str, object]] = {
    ("param", "set"): {"ignore_unknown_options": True}  # (a value may start with -)
}


def _help(function: Callable[..., None]) -> str:
    """``function``'s docstring as ``--help`` prints it: each paragraph one line, which
    the terminal wraps at its width (the source's line breaks would be printed as they
    are, and the terminal's wrapping then breaks each line again)."""
    paragraphs = inspect.cleandoc(function.__doc__ or "").split("\n\n")
    return "\n\n".join(" ".join(p.split()) for p in paragraphs)


for _group_name, _command, _function in COMMANDS:
    _into = app if _group_name is None else _GROUPS[_group_name]
    _settings = _SETTINGS.get((_group_name, _command))
    _into.command(_command, help=_help(_function), context_settings=_settings)(_function)


@app.callback(invoke_without_command=True)
def _root(
    version: Annotated[bool, typer.Option("--version", help="Print the version.")] = False,
) -> None:
    if version:
        print(f"vsqp-link {__version__}")
        raise typer.Exit()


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


def _live_alone(argv: list[str]) -> list[str]:
    """``--live`` without its HOST:PORT (last, or before another option) takes the
    default: the parser needs every option's value."""
    args = list(argv)
    for i, a in enumerate(args):
        if a == "--":
            break
        if a == "--live" and (i + 1 == len(args) or args[i + 1].startswith("-")):
            args.insert(i + 1, LIVE_DEFAULT)
            break
    return args


def _run(argv: list[str] | None) -> int:
    argv = _live_alone(sys.argv[1:] if argv is None else argv)
    contradiction = _contradiction(argv)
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
            _fail(exc.format_message() or _what_to_type(exc))
            return int(exc.exit_code)
        raise
    return rv if isinstance(rv, int) else 0


def _what_to_type(exc: Exception) -> str:
    """The line for a usage error the parser gave no message: a group given no command
    (``vsqp-link``, ``vsqp-link logs``), its help printed above."""
    ctx = getattr(exc, "ctx", None)
    path = getattr(ctx, "command_path", None) or "vsqp-link"
    return (
        f"no command given: type {path} COMMAND, one of those listed above "
        f"({path} COMMAND --help for its options)"
    )


def entry() -> None:
    """Console script ``vsqp-link``."""
    sys.exit(main())
