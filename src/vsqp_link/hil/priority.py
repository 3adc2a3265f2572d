"""Real-time scheduling for the loops that keep the wall clock.

A loop paced at 1 kHz keeps its ticks only if the operating system runs it when its
sleep ends. Under normal (time-shared) scheduling another process can take the core
for a few milliseconds: several ticks missed at once. ``SCHED_FIFO`` (POSIX real-time
scheduling, as ``ros2_control`` and PX4's SITL use) runs the thread ahead of every
normal one, and without the timer slack of normal threads. The loop sleeps between
ticks, so it does not starve the machine; Linux keeps 5 % of each second for normal
threads in any case (``kernel.sched_rt_runtime_us``).

A loop that falls far behind the wall (it cannot keep its rate here at all) gets
nothing from real time: :meth:`Scheduling.drop` gives the priority back early.

Waits poll before they sleep, where there is a second core: the last part of a wait
for the wall clock (:data:`CLOCK_SPIN_S`), and the first part of a wait for the
peer's answer (:data:`SPIN_S`). Waking a sleeping process takes 50 to 150 us on a
virtual machine; polling sees the time or the bytes within a microsecond or two.

It needs the right to raise priority (root, ``CAP_SYS_NICE``, or ``rtprio`` in
``/etc/security/limits.conf``); without it the loop runs at normal priority, and says
so.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import StrEnum

from vsqp_link.errors import ConfigError

__all__ = [
    "CLOCK_SPIN_S",
    "SPIN_S",
    "ClockMode",
    "Scheduling",
    "default_spin_s",
    "realtime_priority",
]


class ClockMode(StrEnum):
    """How a session's time passes: one choice for the loop and the link
    (``vsqp-link hil --realtime/--lockstep``)."""

    SIMULATED = "simulated"
    """The loop runs as fast as it can. In loopback, on the simulated clock alone; over a
    link, in lockstep: each tick waits for the flight controller's answer."""
    WALL = "wall"
    """Paced to the wall clock; over a link the flight controller answers as it can,
    and a tick without a new command flies on the last one."""


SPIN_S = 0.0005
"""How long a wait for the peer polls before it sleeps, by default [s]: longer than a
lockstep peer on the same machine takes to answer (150 to 300 us), shorter than the
wait for a peer in real time at up to 2 kHz, which then sleeps
(:meth:`vsqp_link.hil.link.Link.wait_readable`)."""

CLOCK_SPIN_S = 0.0002
"""How much of a wait for the wall clock polls, at most, instead of sleeping [s]: a
sleep on a virtual machine ends 50 to 150 us late, now and then more, and the ticks
of a real-time loop come as late (:class:`vsqp_link.hil.bridge.WallClock`)."""


def default_spin_s() -> float:
    """:data:`SPIN_S` where this process may run on two cores or more; 0 on one core,
    where polling would hold the core the peer needs to answer."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # (not Linux)
        cores = os.cpu_count() or 1
    return SPIN_S if cores >= 2 else 0.0


@dataclass
class Scheduling:
    """How the calling thread is scheduled.

    Attributes
    ----------
    priority : int
        The ``SCHED_FIFO`` priority held; 0 for normal scheduling.
    refused : str or None
        Why a requested priority could not be had (one line), or None.
    """

    priority: int = 0
    refused: str | None = None
    _restore: Callable[[], None] | None = field(default=None, repr=False, compare=False)

    def drop(self) -> None:
        """Back to the thread's scheduling from before, now. A loop that cannot keep
        the wall clock at all gains nothing from real time, and would hold a core."""
        if self._restore is not None:
            restore, self._restore = self._restore, None
            self.priority = 0
            restore()

    def describe(self) -> str:
        if self.priority:
            return f"SCHED_FIFO priority {self.priority}"
        return "normal" + (f" ({self.refused})" if self.refused else "")


@contextlib.contextmanager
def realtime_priority(priority: int) -> Iterator[Scheduling]:
    """``SCHED_FIFO`` at ``priority`` for the calling thread while the block runs.

    ``priority`` 0 asks for nothing. The thread's scheduling is restored afterwards (a
    caller that runs other work after a real-time session is not left real-time).
    """
    if priority == 0:
        yield Scheduling()
        return
    setter = getattr(os, "sched_setscheduler", None)
    if setter is None:
        yield Scheduling(refused="real-time scheduling is not available on this system")
        return
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        raise ConfigError(f"--rt-priority must be 0 (off) or {lo}..{hi}, got {priority}")
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        setter(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        yield Scheduling(
            refused=f"SCHED_FIFO priority {priority} refused ({exc.strerror}): it needs "
            "root, CAP_SYS_NICE or an rtprio limit"
        )
        return

    def restore() -> None:
        with contextlib.suppress(OSError):
            setter(0, policy, param)

    scheduling = Scheduling(priority, _restore=restore)
    try:
        yield scheduling
    finally:
        scheduling.drop()
