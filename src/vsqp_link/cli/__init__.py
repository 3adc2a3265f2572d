"""The ``vsqp-link`` command line: parse, call, print.

One module per command group, all on the one ``app`` of :mod:`vsqp_link.cli._common`
(with the checks of options they share): ``hil``; ``watch``; ``mavlink`` (``fc``, ``param``,
``arm``, ``disarm``); ``logs``; ``analyses`` (``coupling``, ``montecarlo``, ``study``,
``motor-test``); ``files`` (``airframe``, ``sequence``); ``bench``.

Errors a user can cause end in one line on stderr and exit code 2; Ctrl-C during a
run finishes the log, prints what ran and exits 130.
"""

from __future__ import annotations

import signal
import sys
import threading
from typing import Annotated

import typer

from vsqp_link import __version__
from vsqp_link.cli._common import LIVE_DEFAULT, _fail, app

# isort: off
# the command groups, imported for their commands, in the order the help lists them
from vsqp_link.cli import hil, watch, mavlink, analyses, bench, files, logs  # noqa: F401

# isort: on
from vsqp_link.errors import VsqpLinkError

__all__ = ["app", "entry", "main"]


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
