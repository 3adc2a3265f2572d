"""The bridge loop's clocks (``hil/bridge.py``): as fast as it can, or paced to the
wall, counting what it could not keep up with."""

from __future__ import annotations

import numpy as np
import pytest

from vsqp_link.cli import main


def test_wall_clock_paces_each_tick_and_counts_late_ones():
    from vsqp_link.hil.bridge import WallClock

    wall = [100.0]
    slept = []

    def sleep(s):
        slept.append(s)
        wall[0] += s

    clock = WallClock(tolerance_s=0.002, now=lambda: wall[0], sleep=sleep)
    clock.start(5.0)
    wall[0] += 0.0005  # the tick's work took 0.5 ms of a 2 ms tick
    clock.wait_until(5.002)
    assert slept == [pytest.approx(0.0015)]
    wall[0] += 0.010  # a slow tick: 10 ms for the next 2 ms
    overruns = []
    clock.on_overrun = lambda t, behind: overruns.append((t, behind))
    clock.wait_until(5.004)
    assert len(slept) == 1 and clock.late_ticks == 1
    assert overruns == []  # 8 ms behind is late, not an overrun (0.5 s)
    wall[0] += 0.6
    clock.wait_until(5.006)
    clock.wait_until(5.008)
    # told once, with how far behind: 612 ms of wall since the start against 6 ms of ticks
    assert overruns == [(5.006, pytest.approx(0.612 - 0.006))]


def test_wall_clock_polls_the_last_of_its_wait_and_sleeps_the_rest():
    from vsqp_link.hil.bridge import WallClock

    wall = [100.0]
    slept = []

    def now():  # each reading of the clock takes 10 us of wall time
        wall[0] += 1e-5
        return wall[0]

    def sleep(s):
        slept.append(s)
        wall[0] += s

    clock = WallClock(tolerance_s=0.002, now=now, sleep=sleep, spin_s=0.0002)
    clock.start(5.0)
    start = wall[0]
    wall[0] += 0.0005  # the tick's work: 0.5 ms of 2 ms
    clock.wait_until(5.002)
    # slept all but the spin, then read the clock until the tick was due, not past it
    assert slept == [pytest.approx(0.002 - 0.0005 - 1e-5 - 0.0002)]
    assert start + 0.002 <= wall[0] <= start + 0.002 + 1e-5
    slept.clear()
    wall[0] += 0.0019  # a wait shorter than the spin: polled whole, no sleep
    clock.wait_until(5.004)
    assert slept == [] and start + 0.004 <= wall[0] <= start + 0.004 + 1e-5
    assert clock.late_ticks == 0


def test_realtime_run_is_paced_by_the_wall_clock(tmp_path, monkeypatch):
    from vsqp_link.hil import bridge as bridge_module

    waits = []
    monkeypatch.setattr(bridge_module.WallClock, "wait_until", lambda self, t: waits.append(t))
    path = tmp_path / "rt.mcap"
    assert (
        main(
            [
                "hil",
                "--realtime",
                "--sequence",
                "roll-step",
                "--controller",
                "andi",
                "--out",
                str(path),
            ]
        )
        == 0
    )
    # the wall clock is anchored after the first tick, then waited on for every other
    assert len(waits) == 3.0 * 500 - 1 and waits[0] == pytest.approx(0.004)
    assert np.all(np.diff(waits) == pytest.approx(0.002))
