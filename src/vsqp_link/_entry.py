"""The ``vsqp-link`` command's first moments: a Ctrl-C (or SIGTERM) that comes while
the command line is still being loaded ends it as one during a run does, with exit
code 130 and no traceback: nothing has started, nothing is lost.

The handlers are the process's only until :func:`vsqp_link.cli.main` is called, which
handles signals itself from then on.
"""

from __future__ import annotations

import os
import signal
import sys


def _before_start(signum: int, frame: object) -> None:
    # (os.write: the signal may come in the middle of a write to sys.stderr)
    os.write(2, b"vsqp-link: interrupted before it started: nothing was run\n")
    os._exit(130)


def entry() -> None:
    """Console script ``vsqp-link`` (and ``python -m vsqp_link``)."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _before_start)
    # one BLAS thread unless the user says otherwise: nothing here is BLAS-bound, and
    # OpenBLAS reserves its buffers per thread (80 MB of address space on two cores, what
    # a `logs` command under a memory limit needs for the log)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    # the command line's imports (some 90,000 objects: modules, classes, functions) live
    # as long as the process: no collection during them, and frozen after, so that no
    # full collection walks them again, the interpreter's last one at exit included
    # (with this, `vsqp-link hil` takes 0.75 of the time it took without, `logs analyze`
    # 0.9: docs/performance.md)
    from vsqp_link._imports import imported

    main = imported("vsqp_link.cli", freeze=True).main

    try:
        # a Ctrl-C that came during the last of the import is handled when the handler
        # changes, by the new one: its KeyboardInterrupt is caught here, not left to
        # kill the interpreter (exit -2) before main() handles signals itself
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        code = main()
    except KeyboardInterrupt:
        os.write(2, b"vsqp-link: interrupted before it started: nothing was run\n")
        code = 130
    if code == 130:
        _exit_interrupted()
    sys.exit(code)


def _exit_interrupted() -> None:
    """Exit with 130 after a Ctrl-C, whatever CPython noted of it. A KeyboardInterrupt
    raised inside code run through ``eval`` of a string (the parser resolving the
    commands' annotations, say) marks the interpreter as interrupted for good, even
    when it is caught: at its exit the interpreter then kills itself with SIGINT
    (exit -2, nothing said), though the command ended as it should. The exit hooks run
    and the streams are flushed first: only the interpreter's own teardown is left out."""
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(130)
