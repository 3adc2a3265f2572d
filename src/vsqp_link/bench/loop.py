"""Speed and memory of the loopback loop with recording; run by ``vsqp-link bench``.

Figures (``--json`` keys). A figure measured in several passes is their median (what a
target is judged on), with the least and the most beside it as ``<key>_min`` and
``<key>_max`` (:func:`vsqp_link.bench.spread.spread`); a ratio is taken pass by pass.

- ``sim_x_realtime``: simulated seconds per wall second, loopback with MCAP recording
  (500 Hz control, 1 kHz plant, one core), the built-in ``yaw-step`` for each law (five
  passes); ``live_stalled_client_x_realtime`` beside it (:mod:`vsqp_link.bench.live`);
- ``tick_us_total``: the wall time of a recorded tick (the same pass);
  ``tick_us_controller``, ``tick_us_plant``, ``tick_us_recorder``: wall time per control
  tick of each part (plant: two plant steps, the truth and the IMU sample), from passes
  that time the parts as well (their seven clock reads a tick, not the loop's work, are
  left out of the whole tick's figure), ``tick_us_total_parts_timed`` their whole tick;
- ``sim_x_realtime_no_recorder``, ``recorder_share``: the same loop without a log,
  measured in the same run (five passes, interleaved), and the recorder's share of the
  loop (of a pass timing its parts);
- ``record_floor_us_per_tick``: the least a tick's records can cost: its messages
  (the tick in CDR, the pose every 10th tick in JSON) packed from their floats with
  the recorder's own packer and templates and written by its writer into a file, with
  nothing else; ``sim_x_realtime_ceiling``: the
  multiple of real time a loop that records every tick could reach if its plant and
  its laws cost nothing (one control period over the floor);
- ``numpy_op_us``: a baseline of this machine, the cost of one small numpy operation
  (the least of five, each measured beside a pass of the loop), so that figures from
  different machines can be compared as ``tick_us / numpy_op_us``;
- ``peak_rss_mb``, ``rss_growth_mb``: peak resident memory of a long hover run with
  recording (run first), and the growth of resident memory between 10 % and 100 % of
  it (flat: about 0); ``peak_rss_mb_all``: the peak over the whole benchmark.
- ``batch_vehicle_steps_per_s``: closed-loop steps (one control tick: controller and two
  plant steps) times vehicles per second, 1000 vehicles flying one batch (the Monte
  Carlo path); ``single_vehicle_steps_per_s``: the same loop with one vehicle, measured
  in the same run (five passes each, interleaved, a single vehicle's pass ten
  flights of a millisecond); ``batch_speedup``: their ratio;
- ``log_mb_per_min``: the size of the log of ``vsqp-link hil -s paper --noise`` (three
  laws, 115.5 s of flight) per simulated minute; ``paper_noise_wall_s``: that command's
  wall time, run as a user runs it, in its own process;
- ``coupling_s``: the continuous coupling analysis of the default airframe (what
  ``vsqp-link coupling`` computes), and ``coupling_discrete_s`` with ``--discrete``.
- ``analyze_10min_s``: ``vsqp-link logs analyze`` of the 10-minute log of the memory run
  (all channels at 500 Hz, a yaw step every 10 s); ``bare_read_10min_s``: iterating over
  every message of the same file with the ``mcap`` reader, no decoding (its floor);
  ``indexed_read_10min_s``: the same with the indexed read (:mod:`vsqp_link.logs.indexed`),
  every channel's messages as arrays (three passes each);
  ``record_us_per_tick``: the recorder's cost per tick in that run;
  ``analyze_1h_peak_rss_mb``: peak memory of ``analyze`` in its own process on a
  1-hour log (the 10-minute one six times over).
- ``bench_wall_s``, ``bench_steal_ms``, ``bench_steal_share``: the whole benchmark's
  wall time, the CPU time the hypervisor took from this virtual machine meanwhile
  (all cores, ``/proc/stat``), and its share of the machine's time: the state of the
  host, which moves every figure.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
import timeit
from pathlib import Path
from typing import Any

import numpy as np

from vsqp_link.airframe import default_airframe, default_airframe_text
from vsqp_link.bench import hil, live
from vsqp_link.bench.spread import spread, spreads
from vsqp_link.control import LAWS, ControllerConfig, ControllerKind, LawConfig, LawName
from vsqp_link.hil.bridge import Bridge
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.hil.runs import Session, run_loopback
from vsqp_link.logs.schemas import MARKERS, POSE, TICK
from vsqp_link.plans import builtin_timeline
from vsqp_link.timeline import Step, Timeline


def _rss_mb() -> float:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def numpy_op_us() -> float:
    a, b = np.ones((1, 4)), np.ones((1, 4))
    n = 200_000
    return min(timeit.repeat(lambda: a * b, number=n, repeat=3)) / n * 1e6


def recording_floor(ticks: int = 5000, seed: int = 0) -> dict[str, float]:
    """The recorder's floor (module docstring): one tick's messages, text and mcap only."""
    from vsqp_link.logs.recorder import McapRecorder, pose_text

    airframe = default_airframe()
    n = airframe.n_actuators
    rng = np.random.default_rng(seed)

    with tempfile.TemporaryDirectory() as tmp, McapRecorder(Path(tmp) / "f.mcap", n) as rec:
        # the recorder's private packer and writer: exactly what record() ends in
        width = (23 + 2 * n + 6) + (16 + 2 * n)  # the tick's floats: plant's, answer's
        floats = (rng.standard_normal(width) * 10.0).astype("<f4").tobytes()
        pose = (rng.standard_normal(7) * 10.0).tolist()
        t0 = time.perf_counter()
        for k in range(ticks):
            t_us = 2000 * k
            sec, usec = divmod(t_us, 1_000_000)
            rec._add(
                TICK, t_us, rec._tick(sec, usec * 1000, floats, False, True, ControllerKind.ANDI)
            )
            if k % rec.pose_every == 0:
                rec._add(POSE, t_us, pose_text(t_us, pose[:3], pose[3:]).encode())
        floor = (time.perf_counter() - t0) / ticks * 1e6
    return {
        "record_floor_us_per_tick": floor,
        "sim_x_realtime_ceiling": 1e6 / airframe.control_rate_hz / floor,
    }


def speed(with_recorder: bool, live: Any = None, parts: bool = False) -> dict[str, float]:
    """One pass of the loop; ``live``: a live view it streams to as well; ``parts``: each
    part of a tick timed too (its clock reads cost the loop: a pass of its own)."""
    airframe = default_airframe()
    seq = builtin_timeline("yaw-step")
    configs = {k: ControllerConfig(LawConfig(kind=k)) for k in LAWS}
    with tempfile.TemporaryDirectory() as tmp:
        if with_recorder:
            session = Session(
                airframe,
                default_airframe_text(),
                seq,
                configs,
                Path(tmp) / "bench.mcap",
                live=live,
                time_parts=parts,
            )
            t0 = time.perf_counter()
            result = run_loopback(session)
            wall = time.perf_counter() - t0
            timing = result.timing
        else:
            bridge = Bridge(airframe, time_parts=parts)
            fc = LoopbackFlightController(airframe, configs)
            t0 = time.perf_counter()
            start = 0
            for i, k in enumerate(configs):
                start = bridge.fly(fc, k, seq, start, i).end_us
            wall = time.perf_counter() - t0
            timing = bridge.timing
    sim_s = timing.ticks / airframe.control_rate_hz
    per = timing.per_tick_us()
    return {
        "sim_x_realtime": sim_s / wall,
        "tick_us_controller": per["controller"],
        "tick_us_plant": per["plant"],
        "tick_us_recorder": per["sinks"],
        "tick_us_total": per["total"],
    }


def long_sequence(minutes: float) -> Timeline:
    """Hover with a 0.5 s yaw step every 10 s."""
    n = int(minutes * 6)
    steps = tuple(Step("r_dot", 1.0, 5.0 + 10.0 * k, 0.5) for k in range(n))
    return Timeline("yaw-every-10s", minutes * 60.0, steps, "long run for the benchmarks")


def memory(minutes: float, progress: bool, log: Path) -> dict[str, float]:
    airframe = default_airframe()
    seq = long_sequence(minutes)
    ticks = int(round(seq.duration_s * airframe.control_rate_hz))
    samples: list[tuple[int, float]] = []
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        if done[0] % 5000 == 0:
            samples.append((done[0], _rss_mb()))
            if progress:
                print(f"\r  memory run: {done[0] / ticks:5.1%}", end="", flush=True)

    session = Session(
        airframe,
        default_airframe_text(),
        seq,
        {ControllerKind.INDI: ControllerConfig(LawConfig(kind=ControllerKind.INDI))},
        log,
        time_parts=True,  # (for the recorder's cost a tick)
    )
    result = run_loopback(session, progress=tick)
    if progress:
        print()
    early = [r for n, r in samples if n >= 0.1 * ticks]
    growth = (samples[-1][1] - early[0]) if early else float("nan")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {
        "peak_rss_mb": peak,
        "rss_growth_mb": growth,
        "memory_run_minutes": minutes,
        "record_us_per_tick": result.timing.per_tick_us()["sinks"],
    }


def analyze_speed(log: Path, repeats: int = 3) -> dict[str, float]:
    """``analyze`` of the 10-minute log, the mcap reader's bare read of every message,
    and the indexed read's (:mod:`vsqp_link.logs.indexed`), ``repeats`` times each,
    interleaved."""
    from mcap.reader import make_reader

    from vsqp_link.logs.analyze import analyze_log
    from vsqp_link.logs.reader import open_indexed

    bare, indexed, analyze = [], [], []
    n = 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        with open(log, "rb") as f:
            n = sum(1 for _ in make_reader(f).iter_messages())
        bare.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        with open_indexed(log) as opened:
            got = sum(
                len(b.times)
                for channel, _ in opened.channels().values()
                for b in opened.batches(channel)
            )
        indexed.append(time.perf_counter() - t0)
        assert got == n, (got, n)
        t0 = time.perf_counter()
        analyze_log(log)
        analyze.append(time.perf_counter() - t0)
    return {
        **spread("analyze_10min_s", analyze),
        **spread("bare_read_10min_s", bare),
        **spread("indexed_read_10min_s", indexed),
        **spread("analyze_over_bare_read", [a / b for a, b in zip(analyze, bare, strict=True)]),
        "log_messages_10min": float(n),
    }


def hour_log(src: Path, dst: Path, copies: int = 6) -> None:
    """``copies`` runs of ``src`` one after another in one file (runs renumbered)."""
    import json

    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    span = summary.statistics.message_end_time + 2_000_000
    with open(dst, "wb") as out:
        w = Writer(out)
        w.start()
        schemas = {
            sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()
        }
        channels = {
            cid: w.register_channel(c.topic, c.message_encoding, schemas[c.schema_id])
            for cid, c in summary.channels.items()
        }
        markers = {cid for cid, c in summary.channels.items() if c.topic == MARKERS}
        for copy in range(copies):
            with open(src, "rb") as f:
                for _, channel, m in make_reader(f).iter_messages():
                    data = m.data
                    if channel.id in markers:
                        body = json.loads(data)
                        body["run_index"] += 1000 * copy
                        data = json.dumps(body).encode()
                    t = m.log_time + copy * span
                    w.add_message(channels[channel.id], t, data, t)
        w.finish()


def analyze_hour_memory(log: Path) -> dict[str, float]:
    import subprocess
    import sys

    code = "import sys; from vsqp_link.logs.analyze import analyze_log; analyze_log(sys.argv[1])"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, str(log)], check=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return {"analyze_1h_peak_rss_mb": peak, "analyze_1h_s": wall}


def batch_throughput(n: int = 1000, repeats: int = 5, single_flights: int = 10) -> dict[str, float]:
    """The batch of ``n`` and the single vehicle, ``repeats`` passes each, interleaved
    (medians, with the least and most); a single vehicle's pass is ``single_flights``
    flights one after the other (each timed, the best kept): its flight takes a
    millisecond, and the first after a batch of ``n`` finds every cache holding the
    batch's arrays."""
    airframe = default_airframe()
    seq = Timeline("yaw", 0.4, (Step("r_dot", 1.0, 0.1, 0.3),))
    cfg: dict[LawName, ControllerConfig] = {
        ControllerKind.ANDI: ControllerConfig(LawConfig(kind=ControllerKind.ANDI))
    }
    rates: dict[int, list[float]] = {1: [], n: []}
    # warm up: the first run pays for imports and the filter design
    Bridge(airframe).fly(LoopbackFlightController(airframe, cfg), ControllerKind.ANDI, seq)
    for _ in range(repeats):  # interleaved
        for batch in (1, n):
            best = 0.0  # of a pass: a single flight lasts a millisecond, a batch's longer
            for _ in range(single_flights if batch == 1 else 1):
                bridge = Bridge(airframe, batch=batch)
                fc = LoopbackFlightController(airframe, cfg)
                t0 = time.perf_counter()
                bridge.fly(fc, ControllerKind.ANDI, seq)
                wall = time.perf_counter() - t0
                best = max(best, bridge.timing.ticks * batch / wall)
            rates[batch].append(best)
    return {
        **spread("batch_vehicle_steps_per_s", rates[n]),
        **spread("single_vehicle_steps_per_s", rates[1]),
        **spread("batch_speedup", [b / s for b, s in zip(rates[n], rates[1], strict=True)]),
        "batch_n": float(n),
    }


_HALF = """
import sys, time
from vsqp_link.airframe import default_airframe
from vsqp_link.studies import monte_carlo
airframe = default_airframe()
monte_carlo(airframe, ["e2"], n=100)
print("ready", flush=True)
sys.stdin.readline()
t0 = time.perf_counter()
monte_carlo(airframe, ["e2"], 0.25, int(sys.argv[1]), seed=0, workers=1)
print(time.perf_counter() - t0, flush=True)
"""


def _two_process_ceiling(n: int) -> float:
    """What two processes gain on this machine: each flies ``n / 2`` realisations on
    one worker, alone and then both at once (started together); ``2 t_alone /
    t_together``. The workers' speedup can be no better (the host's cores, caches and
    memory are shared)."""
    import subprocess
    import sys

    def started() -> subprocess.Popen[str]:
        proc = subprocess.Popen(
            [sys.executable, "-c", _HALF, str(n // 2)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert proc.stdout is not None
        proc.stdout.readline()  # warmed up
        return proc

    def timed(procs: list[subprocess.Popen[str]]) -> float:
        for proc in procs:
            assert proc.stdin is not None
            proc.stdin.write("go\n")
            proc.stdin.flush()
        out = [float(proc.communicate(timeout=300)[0]) for proc in procs]
        return max(out)

    alone = timed([started()])
    together = timed([started(), started()])
    return 2 * alone / together


def montecarlo_workers(n: int = 10_000, repeats: int = 5) -> dict[str, float]:
    """``n`` Monte Carlo realisations on one worker and on every core, ``repeats``
    passes interleaved (the analysis alone, in this process: a command adds its
    interpreter's start). ``montecarlo_workers_identical`` is 1 if every pass gave the
    same figures and envelope as the first. ``montecarlo_two_process_ceiling``: what
    two processes of this work gain on this machine at most
    (:func:`_two_process_ceiling`), measured after each pass, so that
    ``montecarlo_speedup_of_ceiling`` (a pass's speedup over the ceiling beside it)
    says what the workers lose that the host does not take."""
    from vsqp_link.studies import monte_carlo
    from vsqp_link.workers import available

    airframe = default_airframe()
    cores = available()
    monte_carlo(airframe, ["e2"], n=100)  # warm up: the filter design, first allocations
    times: dict[int, list[float]] = {1: [], cores: []}
    ceiling: list[float] = []
    first = None
    same = True
    for _ in range(repeats):
        for workers in (1, cores):
            t0 = time.perf_counter()
            run = monte_carlo(airframe, ["e2"], 0.25, n, seed=0, workers=workers)
            times[workers].append(time.perf_counter() - t0)
            if first is None:
                first = run
            same = (
                same and run.summary == first.summary and np.array_equal(run.andi_az, first.andi_az)
            )
        ceiling.append(_two_process_ceiling(n))
    speedup = [a / b for a, b in zip(times[1], times[cores], strict=True)]
    return {
        **spread("montecarlo_two_process_ceiling", ceiling),
        **spread(f"montecarlo_{n // 1000}k_1_worker_s", times[1]),
        **spread(f"montecarlo_{n // 1000}k_workers_s", times[cores]),
        **spread("montecarlo_workers_speedup", speedup),
        **spread(
            "montecarlo_speedup_of_ceiling",
            [s / c for s, c in zip(speedup, ceiling, strict=True)],
        ),
        "montecarlo_workers": float(cores),
        "montecarlo_workers_identical": float(same),
    }


def paper_log() -> dict[str, float]:
    """``vsqp-link hil -s paper --noise`` as a user runs it (its own process): the wall
    time, and the log's size per simulated minute."""
    import subprocess
    import sys

    from mcap.reader import make_reader

    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "paper.mcap"
        args = ["hil", "-s", "paper", "--noise", "--out", str(log), "--json"]
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "vsqp_link", *args], check=True, capture_output=True)
        wall = time.perf_counter() - t0
        with open(log, "rb") as f:  # the runs follow each other on one clock
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        stats = summary.statistics
        simulated_s = (stats.message_end_time - stats.message_start_time) * 1e-9
        size = log.stat().st_size
    return {
        "paper_noise_wall_s": wall,
        "log_mb_per_min": size / 1e6 / (simulated_s / 60.0),
    }


def first_hil(repeats: int = 3) -> dict[str, float]:
    """``vsqp-link hil`` as a user first runs it, in a process of its own (the default
    run: yaw-step, three laws, the log): its wall time, the median of ``repeats``; and,
    from ``-X importtime`` of one more run, how long the imports took, scipy's among
    them (``first_hil_scipy_import_s``: none, since the filters are designed without
    importing ``scipy.signal``), beside what ``import scipy.signal`` takes in a process
    of its own (``scipy_signal_import_s``, what that saves)."""
    import subprocess
    import sys

    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "vsqp_link", "hil", "--out", str(Path(tmp) / "a.mcap")]
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
        done = subprocess.run(
            [sys.executable, "-X", "importtime", *cmd[1:]], check=True, capture_output=True
        )
        alone = subprocess.run(
            [sys.executable, "-X", "importtime", "-c", "import scipy.signal"],
            check=True,
            capture_output=True,
        )
    top, scipy = _imports(done.stderr)
    return {
        **spread("first_hil_s", walls),
        "first_hil_imports_s": top,
        "first_hil_scipy_import_s": scipy,
        "scipy_signal_import_s": _imports(alone.stderr)[1],
    }


def _imports(importtime: bytes) -> tuple[float, float]:
    """From ``-X importtime``'s lines: the time of every import [s], and of scipy's."""
    import re

    top, scipy = 0.0, 0.0
    ancestors: list[tuple[int, str]] = []  # (level, name), read from the last line back
    for line in reversed(importtime.decode(errors="replace").splitlines()):
        match = re.match(r"import time:\s+\d+ \|\s+(\d+) \|( +)(\S+)", line)
        if match is None:
            continue
        seconds, level, name = int(match.group(1)) * 1e-6, len(match.group(2)) // 2, match.group(3)
        while ancestors and ancestors[-1][0] >= level:
            ancestors.pop()
        parent = ancestors[-1][1] if ancestors else None
        ancestors.append((level, name))
        if parent is None:
            top += seconds
        if name.split(".")[0] == "scipy" and (parent is None or parent.split(".")[0] != "scipy"):
            scipy += seconds
    return top, scipy


def coupling_time() -> dict[str, float]:
    from vsqp_link.analysis.coupling import coupling_report

    airframe = default_airframe()
    out = {}
    for key, discrete in (("coupling_s", False), ("coupling_discrete_s", True)):
        t0 = time.perf_counter()
        coupling_report(airframe, discrete=discrete)
        out[key] = time.perf_counter() - t0
    return out


def run_all(
    minutes: float = 10.0,
    progress: bool = True,
    only: str | None = None,
    realtime_s: float = 60.0,
) -> dict[str, Any]:
    """Every figure; ``only``: ``loop`` (this module's) or ``hil`` (``vsqp_link.bench.hil``'s).

    ``kernel`` names what ran compiled (the import fails in one line if it was not
    built), ``kernel_parts`` which parts of a tick that is.
    """
    from vsqp_link.kernels import KERNELS, load

    for name in KERNELS:  # a missing kernel is said in one line, before any figure
        load(name)
    steal0, wall0 = hil.steal_ms(), time.perf_counter()
    results: dict[str, Any] = {
        "kernel": "compiled",
        "kernel_parts": "plant step and truth (four vehicles a vector), IMU and navigation "
        "sample, limits' extremes, control tick (outer loops, pipeline, law, pinv/WLS "
        "allocation, actuator model), step observer, wire rounding, tick message packing; "
        "an in-process tick's sample, wire, law and plant steps in one call (hil/_crossing)",
    }
    if only in (None, "loop"):
        results.update(_loop(minutes, progress))
    if only in (None, "hil"):
        results.update(hil.run_all(realtime_s=realtime_s))
    results["peak_rss_mb_all"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    # how busy the host was: every figure moves with it
    wall = time.perf_counter() - wall0
    results["bench_wall_s"] = wall
    results["bench_steal_ms"] = hil.steal_ms() - steal0
    results["bench_steal_share"] = results["bench_steal_ms"] / (wall * 1e3 * (os.cpu_count() or 1))
    return results


def _with_and_without_live(repeats: int = 5) -> dict[str, float]:
    """``speed(with_recorder=True)`` ``repeats`` times, interleaved with the same loop
    streaming to a stalled live client (:mod:`vsqp_link.bench.live`), with the loop
    without a recorder, and with the loop timing its parts: each figure the median of
    its passes, with their least and most (:func:`~vsqp_link.bench.spread.spread`). The
    whole tick comes from the passes that do not time its parts, the parts from those
    that do: their clock reads are not a tick's work."""

    alone: list[dict[str, float]] = []
    parted: list[dict[str, float]] = []
    watched: list[float] = []
    bare: list[float] = []
    ops: list[float] = []
    server = live.server(default_airframe().n_actuators)
    try:
        with live.stalled_client(server.port):
            server.wait_for_subscriber(5.0)
            for _ in range(repeats):
                # the baseline beside each pass: the tick in numpy operations is a ratio
                # of two figures the host moves
                ops.append(numpy_op_us())
                alone.append(speed(with_recorder=True))
                parted.append(speed(with_recorder=True, parts=True))
                watched.append(speed(with_recorder=True, live=server)["sim_x_realtime"])
                bare.append(speed(with_recorder=False)["sim_x_realtime"])
            stats = server.close()
    finally:
        server.close()
    parts = ("tick_us_controller", "tick_us_plant", "tick_us_recorder")
    ratios = [w / a["sim_x_realtime"] for w, a in zip(watched, alone, strict=True)]
    per_op = [a["tick_us_total"] / op for a, op in zip(alone, ops, strict=True)]
    return {
        **spreads(alone, ("sim_x_realtime", "tick_us_total")),
        **spreads(parted, parts),
        **spread("tick_us_total_parts_timed", [p["tick_us_total"] for p in parted]),
        **spread("recorder_share", [p["tick_us_recorder"] / p["tick_us_total"] for p in parted]),
        **spread("numpy_op_us", ops),
        **spread("tick_total_in_numpy_ops", per_op),
        **spread("sim_x_realtime_no_recorder", bare),
        **spread("live_stalled_client_x_realtime", watched),
        **spread("live_stalled_vs_none", ratios),
        "live_stalled_dropped": float(stats.dropped),
    }


def _loop(minutes: float, progress: bool) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "long.mcap"
        # the memory run goes first, so that its peak is the loop's, not the batch's
        results: dict[str, float] = memory(minutes, progress, log)
        results.update(analyze_speed(log))
        hour = Path(tmp) / "hour.mcap"
        hour_log(log, hour, copies=max(1, round(60 / minutes)))
        results.update(analyze_hour_memory(hour))
    # the batch's figures before the live view's passes: a process that has streamed to
    # a stalled client runs vector code about a third slower from then on (the batch's
    # kernels, numpy's own; the loop's passes move by a few percent), measured on this
    # machine and not explained
    results.update(batch_throughput())
    results.update(montecarlo_workers())
    results.update(_with_and_without_live())
    results.update(recording_floor())
    results.update(paper_log())
    results.update(first_hil())
    results.update(coupling_time())
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(run_all(minutes=1.0), indent=2))
