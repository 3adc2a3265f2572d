"""Real-time priority of the loop (``hil/priority.py``): had or refused, given back."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest

from vsqp_link.airframe import default_airframe, default_airframe_text
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.hil.bridge import WholeTickSink
from vsqp_link.hil.priority import ClockMode, realtime_priority
from vsqp_link.hil.runs import Session, run_loopback
from vsqp_link.logs.reader import read_topic
from vsqp_link.timeline import Timeline


def _scheduling_in_thread(priority):
    """Inside and after ``realtime_priority`` in a thread of its own (a thread's own
    scheduling: the test's thread is never made real-time)."""
    seen = {}

    def body():
        with realtime_priority(priority) as got:
            seen["got"], seen["held"] = got, got.priority
            seen["inside"] = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        seen["after"] = os.sched_getscheduler(0), got.priority

    t = threading.Thread(target=body)
    t.start()
    t.join()
    return seen


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no POSIX scheduling here")
def test_realtime_priority_is_had_or_refused_and_always_given_back():
    seen = _scheduling_in_thread(12)
    got = seen["got"]
    if got.refused is None:
        assert seen["held"] == 12 and seen["inside"] == (os.SCHED_FIFO, 12)
    else:
        assert seen["held"] == 0 and "refused" in got.refused
        assert seen["inside"][0] == os.SCHED_OTHER
    assert seen["after"] == (os.SCHED_OTHER, 0)
    assert _scheduling_in_thread(0)["inside"] == (os.SCHED_OTHER, 0)


class _SlowSink(WholeTickSink):
    """A sink that makes every tick 5 ms long (the period is 2 ms), and notes the
    thread's scheduling at each tick."""

    def __init__(self):
        self.policies = []

    def record(self, *args):
        self.policies.append(os.sched_getscheduler(0))
        time.sleep(0.005)


@pytest.mark.realtime
@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no POSIX scheduling here")
def test_a_real_time_loop_that_cannot_keep_up_gives_its_priority_back(tmp_path):
    af = default_airframe()
    kind = ControllerKind.ANDI
    seq = Timeline("slow", 1.0, ())
    session = Session(
        af,
        default_airframe_text(),
        seq,
        {kind: ControllerConfig(LawConfig(kind=kind))},
        tmp_path / "slow.mcap",
        clock_mode=ClockMode.WALL,
    )
    sink, warnings, done = _SlowSink(), [], {}

    def fly():  # in a thread of its own: the test's thread is never made real-time
        done["result"] = run_loopback(session, extra_sinks=[sink], warn=warnings.append)

    t = threading.Thread(target=fly)
    t.start()
    t.join()
    assert done["result"].error is None
    _, events = read_topic(session.out, "/vsqp/events")
    texts = [e["message"] for e in events]
    if any("refused" in x for x in texts):
        pytest.skip("real-time priority is not permitted here")
    assert sink.policies[0] == os.SCHED_FIFO and sink.policies[-1] == os.SCHED_OTHER
    # each tick at least 5 ms for a 2 ms period: at least 3 ms behind per tick, so 0.5 s
    # behind (the drop) within 167 ticks of the 500; not at the first late tick (that
    # would take ticks of 50 ms, even on a loaded machine)
    dropped = sink.policies.index(os.SCHED_OTHER)
    assert 10 <= dropped <= 168
    (warning,) = [w for w in warnings if "priority dropped" in w]
    assert "behind the wall clock" in warning
    assert sum("real-time priority dropped" in x for x in texts) == 1


@pytest.mark.skipif(not hasattr(os, "getuid") or os.getuid() != 0, reason="needs root to drop root")
def test_realtime_priority_without_the_right_to_it_is_refused_in_one_line():
    # a process that gives up root (and its capabilities) and any rtprio limit asks for
    # real time
    code = (
        "import json, os, resource\n"
        "from vsqp_link.hil.priority import realtime_priority\n"
        "resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))\n"
        "os.setuid(65534)\n"
        "with realtime_priority(10) as s:\n"
        "    print(json.dumps([s.priority, s.refused, os.sched_getscheduler(0)]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    priority, refused, policy = json.loads(proc.stdout)
    assert priority == 0 and policy == os.SCHED_OTHER
    assert refused.startswith("SCHED_FIFO priority 10 refused") and "\n" not in refused
