"""Speed of the MAVLink HIL path; part of ``vsqp-link bench`` (``--only hil``).

Figures (``--json`` keys):

- ``lockstep_ticks_per_s``: control ticks per wall second of a lockstep HIL session
  against ``vsqp-link fc`` in a second process over UDP loopback, with MCAP recording
  (raw frames included): the built-in ``yaw-step`` for each law, as ``vsqp-link hil
  --port`` runs it;
- ``pingpong_per_s``: in the same run, a bare pymavlink ping-pong between two processes
  over UDP loopback: ``HIL_SENSOR`` out, ``HIL_ACTUATOR_CONTROLS`` back, nothing else
  (the transport's and the codec's limit); ``lockstep_vs_pingpong``: their ratio, pass
  by pass (five passes of each, interleaved; every repeated figure is the median, with
  ``_min`` and ``_max`` beside it);
- ``lockstep_exchange_us_per_tick``, ``lockstep_rest_us_per_tick``: where a lockstep
  tick goes: the exchange (packing, sending, waiting for the answer while the log is
  written, decoding), and the rest of the bridge (plant, IMU, the command's records);
- ``lockstep_spin_us``: how long each end's wait polls before it sleeps (their default,
  ``--spin-us``); ``lockstep_sleeping_ticks_per_s``: the same lockstep run with both ends
  sleeping at once (``--spin-us 0``), in the same run; ``polling_pingpong_per_s``: the
  ping-pong with both ends polling as long first, and ``lockstep_vs_polling_pingpong``;
- ``realtime_p50_period_error_ms``, ``realtime_p99_period_error_ms``,
  ``realtime_missed_ticks``: real time at 1 kHz (``--rate 1000``) against ``vsqp-link
  fc`` for ``realtime_s`` seconds: the error of each tick's period against 1 ms, and
  the ticks that started a whole period late; both ends at their default real-time
  priority (``--rt-priority 10``, ``SCHED_FIFO``), as a user runs them;
  ``realtime_scheduling`` says what the bridge got; ``realtime_steal_ms``: the CPU
  time the hypervisor took from this (virtual) machine during the run, which no
  priority inside it can win back (``/proc/stat``; a noisy host shows here);
- ``normal_priority_p99_period_error_ms``, ``normal_priority_missed_ticks``: the same
  run in the same benchmark with ``--rt-priority 0`` at both ends (the baseline), and
  ``normal_priority_steal_ms``;
- ``live_client_p99_period_error_ms``, ``live_client_missed_ticks``: the real-time run
  streaming live (``--live``) to a client that reads everything (:mod:`vsqp_link.bench.live`).
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from vsqp_link.airframe import default_airframe, default_airframe_text
from vsqp_link.bench import live as views
from vsqp_link.bench.spread import spread, spreads
from vsqp_link.control import LAWS, ControllerConfig, ControllerKind, LawConfig, LawName
from vsqp_link.hil.mavlink_fc import HilSettings
from vsqp_link.hil.priority import ClockMode, default_spin_s
from vsqp_link.hil.protocol import LinkRates
from vsqp_link.hil.runs import HilOptions, Session, run_hil
from vsqp_link.logs.reader import read_topic
from vsqp_link.logs.schemas import EVENTS
from vsqp_link.plans import builtin_timeline
from vsqp_link.timeline import Step, Timeline


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _fc(port: int, *args: str) -> Iterator[None]:
    cmd = [sys.executable, "-m", "vsqp_link", "fc", "--port", f"udpin:127.0.0.1:{port}"]
    proc = subprocess.Popen([*cmd, "--idle-exit", "5", *args], stderr=subprocess.DEVNULL)
    try:
        yield
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def lockstep(spin_s: float | None = None) -> dict[str, float]:
    """The lockstep run; ``spin_s``: how long both ends poll before they sleep (None:
    their default, as a user runs them)."""
    af = default_airframe()
    configs = {k: ControllerConfig(LawConfig(kind=k)) for k in LAWS}
    port = _free_port()
    spin = () if spin_s is None else ("--spin-us", f"{spin_s * 1e6:g}")
    settings = HilSettings() if spin_s is None else HilSettings(spin_s=spin_s)
    with tempfile.TemporaryDirectory() as tmp, _fc(port, *spin):
        session = Session(
            af,
            default_airframe_text(),
            builtin_timeline("yaw-step"),
            configs,
            Path(tmp) / "lockstep.mcap",
            time_parts=True,  # (the exchange's share; its clock reads are 0.3 us of 250)
        )
        result = run_hil(session, HilOptions(f"udpout:127.0.0.1:{port}", settings=settings))
    if result.error:
        raise RuntimeError(result.error)
    t = result.timing
    ticks_per_s = t.ticks / t.total_s
    exchange = t.controller_s / t.ticks
    return {
        "lockstep_ticks_per_s": ticks_per_s,
        "lockstep_exchange_us_per_tick": exchange * 1e6,
        "lockstep_rest_us_per_tick": (t.total_s / t.ticks - exchange) * 1e6,
    }


_ECHO = textwrap.dedent(
    """
    import os, select, socket, sys, time
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import development as mavlink
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", int(sys.argv[1])))
    spin = float(sys.argv[2])
    mav = mavlink.MAVLink(None, 1, 1)
    controls = [0.4] * 4 + [0.0] * 12
    print("ready", flush=True)
    while True:
        end = time.perf_counter() + spin
        while spin > 0 and time.perf_counter() < end:
            if select.select([sock], [], [], 0.0)[0]:
                break
        data, addr = sock.recvfrom(65536)
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == "HIL_SENSOR":
                if m.time_usec == 0:
                    sys.exit(0)
                reply = mav.hil_actuator_controls_encode(m.time_usec, controls, 128, 0)
                sock.sendto(reply.pack(mav), addr)
    """
)


def pingpong(n: int = 5000, spin_s: float = 0.0) -> float:
    """Round trips per second of the two HIL messages, pymavlink only, two processes;
    ``spin_s``: how long each end polls before it sleeps (0: a blocking read)."""
    import select

    from vsqp_link.hil.protocol import mavlink

    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-c", _ECHO, str(port), str(spin_s)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    proc.stdout.readline()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    mav = mavlink.MAVLink(None, 255, 190)
    try:

        def one(t_us: int) -> None:
            msg = mav.hil_sensor_encode(
                t_us,
                0.1,
                -0.1,
                -9.8,
                0.01,
                0.01,
                0.01,
                0.2,
                0.0,
                0.4,
                1013.0,
                0.0,
                1.0,
                15.0,
                0x1FFF,
                0,
            )
            sock.send(msg.pack(mav))
            while True:
                end = time.perf_counter() + spin_s
                while spin_s > 0 and time.perf_counter() < end:
                    if select.select([sock], [], [], 0.0)[0]:
                        break
                data = sock.recv(65536)
                for m in mav.parse_buffer(data) or []:
                    if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == t_us:
                        return

        for k in range(1, 200):  # warm-up
            one(k)
        start = time.perf_counter()
        for k in range(1000, 1000 + n):
            one(k)
        elapsed = time.perf_counter() - start
        sock.send(mav.hil_sensor_encode(0, *([0.0] * 13), 0, 0).pack(mav))
    finally:
        sock.close()
        proc.wait(timeout=10)
    return n / elapsed


def steal_ms() -> float:
    """CPU time stolen from this virtual machine so far, over all cores [ms]."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            fields = f.readline().split()
    except OSError:
        return float("nan")
    return float(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0


def realtime(
    duration_s: float = 60.0, rate_hz: float = 1000.0, rt_priority: int = 10, live: bool = False
) -> dict[str, float | str]:
    """The real-time loop against `vsqp-link fc`; ``live``: streaming to a client that
    reads everything (:mod:`vsqp_link.bench.live`)."""
    af = default_airframe().with_control_rate(rate_hz)
    seq = Timeline("realtime-bench", duration_s, (Step("r_dot", 1.0, 0.2 * duration_s, 1.0),))
    kind: LawName = ControllerKind.ANDI
    configs = {kind: ControllerConfig(LawConfig(kind=kind))}
    port = _free_port()
    settings = HilSettings(rates=LinkRates(sensor_hz=rate_hz))
    fc_args = ("--rate", f"{rate_hz:g}", "--rt-priority", str(rt_priority))
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(tempfile.TemporaryDirectory())
        stack.enter_context(_fc(port, *fc_args))
        server = None
        if live:
            server = views.server(af.n_actuators)
            stack.callback(server.close)
            stack.enter_context(views.reading_client(server.port))
        session = Session(
            af,
            default_airframe_text(),
            seq,
            configs,
            Path(tmp) / "rt.mcap",
            clock_mode=ClockMode.WALL,
            rt_priority=rt_priority,
            live=server,
        )
        steal = steal_ms()
        result = run_hil(
            session, HilOptions(f"udpout:127.0.0.1:{port}", settings=settings), keep_times=True
        )
        steal = steal_ms() - steal
        _, events = read_topic(session.out, EVENTS)
        scheduling = [m["message"] for m in events if m["message"].startswith("loop scheduling")]
    if result.error:
        raise RuntimeError(result.error)
    times = np.asarray(result.tick_times_s)
    error_ms = np.abs(np.diff(times) - 1.0 / rate_hz) * 1e3
    return {
        "realtime_s": duration_s,
        "realtime_p50_period_error_ms": float(np.percentile(error_ms, 50)),
        "realtime_p99_period_error_ms": float(np.percentile(error_ms, 99)),
        "realtime_missed_ticks": float(result.late_ticks),
        "realtime_missing_commands": float(result.counters.missing),
        "realtime_late_commands": float(result.counters.late),
        "realtime_scheduling": scheduling[0].split(": ", 1)[1] if scheduling else "?",
        "realtime_steal_ms": steal,
    }


def run_all(realtime_s: float = 60.0, repeats: int = 5) -> dict[str, float | str]:
    """Every figure of this module; the lockstep and the ping-pong ``repeats`` times,
    interleaved, each the median with its least and most (the host moves a single pass
    by a third), their ratios taken pass by pass."""
    runs: list[dict[str, float]] = []
    pingpongs: list[float] = []
    polling: list[float] = []
    sleeping: list[float] = []
    spin = default_spin_s()
    for _ in range(repeats):
        runs.append(lockstep())
        pingpongs.append(pingpong())
        # the same, both ends sleeping at once; and a ping-pong that polls as they do
        sleeping.append(lockstep(spin_s=0.0)["lockstep_ticks_per_s"])
        polling.append(pingpong(spin_s=spin))
    ticks = [r["lockstep_ticks_per_s"] for r in runs]
    results: dict[str, float | str] = {
        **spreads(runs, list(runs[0])),
        **spread("pingpong_per_s", pingpongs),
        **spread("lockstep_vs_pingpong", [t / p for t, p in zip(ticks, pingpongs, strict=True)]),
        "lockstep_spin_us": spin * 1e6,
        **spread("lockstep_sleeping_ticks_per_s", sleeping),
        **spread("polling_pingpong_per_s", polling),
        **spread(
            "lockstep_vs_polling_pingpong", [t / p for t, p in zip(ticks, polling, strict=True)]
        ),
    }
    results.update(realtime(realtime_s))
    watched = realtime(realtime_s, live=True)
    results["live_client_p99_period_error_ms"] = watched["realtime_p99_period_error_ms"]
    results["live_client_missed_ticks"] = watched["realtime_missed_ticks"]
    results["live_client_steal_ms"] = watched["realtime_steal_ms"]
    baseline = realtime(realtime_s, rt_priority=0)
    results["normal_priority_p99_period_error_ms"] = baseline["realtime_p99_period_error_ms"]
    results["normal_priority_missed_ticks"] = baseline["realtime_missed_ticks"]
    results["normal_priority_steal_ms"] = baseline["realtime_steal_ms"]
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(run_all(realtime_s=10.0), indent=2))
