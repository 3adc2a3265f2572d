"""Independent pieces of one analysis on every core, with one progress count.

:func:`run` maps a module-level function over a list of pieces in worker processes and
returns the results in the pieces' order. A piece is handed its own progress callback;
what the workers count reaches the caller's ``progress`` in the calling process, so one
bar covers the whole sweep. With one worker (or one piece) the pieces run here, in
order, through the same function: the results of any number of workers are those of
one, as long as a piece's result depends on the piece alone (the analyses draw their
random values in the caller, before the split).

Workers are forked on Linux, where they find the caller's modules loaded (a spawned
worker would import them again, about a second), and spawned elsewhere. A fork copies
only the forking thread: a lock another thread of the caller's held at that moment
stays held in the worker for good. So the caller runs no other thread while it forks;
its progress bar is drawn as counts arrive (``cli._common._progress(...,
thread=False)``), not by a thread of its own. Ctrl-C stops the workers (they ignore
SIGINT themselves) and is raised here.

A piece's large result (a Monte Carlo batch's a_z over the step) is written where the
caller reads it, into a :class:`Shared` array, instead of sent back through a pipe and
joined with the others.
"""

from __future__ import annotations

import gc
import math
import mmap
import multiprocessing
import os
import signal
import sys
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from types import TracebackType
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

if TYPE_CHECKING:  # (no ForkContext on Windows)
    from multiprocessing.context import ForkContext, SpawnContext
    from multiprocessing.shared_memory import SharedMemory

__all__ = ["Shared", "available", "run", "split"]

T = TypeVar("T")
P = TypeVar("P")

Progress = Callable[[int], None]


def available() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def split(n: int, parts: int) -> list[range]:
    """``range(n)`` in ``parts`` consecutive ranges as equal as they come (none empty)."""
    parts = max(1, min(parts, n))
    bounds = [n * k // parts for k in range(parts + 1)]
    return [range(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _context() -> ForkContext | SpawnContext:
    """How workers start: forked on Linux, spawned elsewhere."""
    if sys.platform == "linux":
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


class Shared:
    """An array the caller of :func:`run` and its workers hold in the same memory.

    A piece writes its share of a large result into :attr:`array`, where the caller
    reads it: nothing of it is pickled, sent through a pipe or joined after. Forked
    workers inherit the caller's mapping (anonymous and shared); a spawned worker
    attaches to a named segment (:mod:`multiprocessing.shared_memory`) when the object
    is unpickled there. For one worker it is an ordinary array. Pass it to the pieces'
    function (``functools.partial(fn, shared)``), run inside ``with``, and take
    :meth:`result`: the array, the caller's to keep (a segment's copied out, the
    segment removed).

    Parameters
    ----------
    shape : tuple of int
        The array's shape (float64).
    workers : int
        The workers :func:`run` will be given.
    """

    array: np.ndarray

    def __init__(self, shape: tuple[int, ...], workers: int) -> None:
        self.shape = shape
        size = max(1, math.prod(shape)) * 8
        self._segment: SharedMemory | None = None  # a spawned sweep's
        self._owner = True  # the caller's: it removes the segment
        if workers <= 1:
            self.array = np.empty(shape)
        elif _context().get_start_method() == "fork":
            pages = mmap.mmap(-1, size)  # MAP_SHARED | MAP_ANONYMOUS: a fork shares them
            self.array = np.frombuffer(pages, count=math.prod(shape)).reshape(shape)
        else:
            from multiprocessing.shared_memory import SharedMemory

            self._segment = SharedMemory(create=True, size=size)
            self.array = np.ndarray(shape, buffer=self._segment.buf)

    def __reduce__(self) -> tuple[Callable[[str, tuple[int, ...]], Shared], tuple[Any, ...]]:
        """A spawned worker's copy: the same segment, attached by name."""
        if self._segment is None:
            raise TypeError("a Shared array made for one worker or forked ones is not pickled")
        return _attach, (self._segment.name, self.shape)

    def result(self) -> np.ndarray:
        """The array, the caller's from now on."""
        if self._segment is None:
            return self.array
        kept = self.array.copy()
        self._release()
        return kept

    def _release(self) -> None:
        """The segment closed (and removed, by its owner); the array goes with it."""
        segment, self._segment = self._segment, None
        if segment is None:
            return
        del self.array  # a segment does not close while an array holds its pages
        try:
            segment.close()
        except BufferError:  # a view of it kept elsewhere: its pages go with the view
            pass
        if self._owner:
            segment.unlink()  # (the name; the pages stay while a process maps them)

    def __enter__(self) -> Shared:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._release()


_attached: list[Shared] = []  # what this (spawned) worker attached to


def _attach(name: str, shape: tuple[int, ...]) -> Shared:
    """:class:`Shared` in a spawned worker: the caller's segment, which the caller
    removes (from Python 3.13 on, the resource tracker is not told of it again)."""
    from multiprocessing.shared_memory import SharedMemory

    shared = Shared.__new__(Shared)
    track = {"track": False} if sys.version_info >= (3, 13) else {}
    shared.shape, shared._owner = shape, False
    shared._segment = SharedMemory(name=name, **track)
    shared.array = np.ndarray(shape, buffer=shared._segment.buf)
    _attached.append(shared)
    return shared


def _detach() -> None:
    """The segments a spawned worker attached to, closed as it ends."""
    while _attached:
        _attached.pop()._release()


def _serve(fn: Callable[[P, Progress], T], conn: Connection) -> None:
    """A worker: the pieces it is handed, one at a time, until it is handed None;
    counts and results go back on ``conn``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the caller stops the workers
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # and ends them so, with no traceback
    _hold_signals(signal.SIG_UNBLOCK)
    try:
        while (handed := conn.recv()) is not None:
            index, piece = handed
            conn.send(("result", index, fn(piece, lambda k: conn.send(("count", k)))))
    except BaseException as exc:  # the caller raises it
        where = traceback.format_exc()
        try:
            conn.send(("error", exc, where))
        except Exception:  # an exception that does not pickle
            conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}"), where))
    finally:
        _detach()
        conn.close()


def _hold_signals(how: int) -> None:
    """Hold back (or let through) SIGINT and SIGTERM: between a fork and the worker's
    own handling of them, the caller's handlers would end the worker in a traceback
    (a Ctrl-C reaches the terminal's whole process group)."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(how, {signal.SIGINT, signal.SIGTERM})


def run(
    fn: Callable[[P, Progress], T],
    pieces: Sequence[P],
    workers: int,
    progress: Progress | None = None,
) -> list[T]:
    """``[fn(piece, count) for piece in pieces]``, on up to ``workers`` processes.

    The pieces are handed out in order, the next to the first worker done with its
    last, so a worker on a slower core (or one the host shares) takes fewer of them.
    ``fn`` must be a module-level function, the pieces and results picklable;
    ``count(k)`` adds ``k`` to the caller's ``progress``. A worker's exception is
    raised here, the others stopped.
    """
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    report: Progress = progress if progress is not None else (lambda k: None)
    if workers == 1 or len(pieces) <= 1:
        return [fn(piece, report) for piece in pieces]
    ctx = _context()
    n = min(workers, len(pieces))
    processes, links = [], []
    results: dict[int, T] = {}
    handed = 0  # pieces handed out so far

    def hand(conn: Connection) -> None:
        nonlocal handed
        if handed < len(pieces):
            conn.send((handed, pieces[handed]))
            handed += 1
        else:
            conn.send(None)  # (it ends)

    # a worker's collections leave the caller's objects (and pages) alone; objects the
    # process froze before (the command line's imports) stay frozen after, as they were
    frozen_before = gc.get_freeze_count() > 0
    gc.freeze()
    try:
        for _ in range(n):
            link, theirs = ctx.Pipe()
            process = ctx.Process(target=_serve, args=(fn, theirs), daemon=True)
            _hold_signals(signal.SIG_BLOCK)
            try:
                process.start()
            finally:
                _hold_signals(signal.SIG_UNBLOCK)  # a signal held back acts here
            theirs.close()
            processes.append(process)
            links.append(link)
            hand(link)
        while links:
            for conn in wait(links):
                assert isinstance(conn, Connection)
                try:
                    message = conn.recv()
                except EOFError:  # the worker is done (or died: its pieces are missing)
                    links.remove(conn)
                    continue
                if message[0] == "count":
                    report(message[1])
                elif message[0] == "result":
                    results[message[1]] = message[2]
                    hand(conn)
                else:
                    exc = message[1]
                    exc.add_note(f"raised in a worker process:\n{message[2]}")
                    raise exc
        for process in processes:  # each has sent all it had: it is ending
            process.join()
        missing = len(pieces) - len(results)
        if missing:
            codes = [p.exitcode for p in processes]
            raise RuntimeError(f"{missing} of {len(pieces)} pieces lost: worker exit codes {codes}")
        return [results[i] for i in range(len(pieces))]
    except BaseException:
        for process in processes:
            if process.is_alive():
                process.terminate()
        raise
    finally:
        for process in processes:
            process.join()
        if not frozen_before:
            gc.unfreeze()
