"""Logs you can trust: truncation, recovery, crash safety, and an independent reader."""

from __future__ import annotations

import io
import json
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import LONG_HOVER, TICK_RESOLUTION, logged, wait_for_messages
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import MessageIndex
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from vsqp_link.airframe import default_airframe, default_airframe_text
from vsqp_link.cli import main
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.hil.runs import Session, run_loopback
from vsqp_link.logs.export import flatten
from vsqp_link.logs.integrity import check, recover, scan
from vsqp_link.logs.reader import (
    _json_elements,
    open_indexed,
    open_log,
    read_markers,
    read_metadata,
    read_topic,
    read_warnings,
)
from vsqp_link.logs.recorder import LogLevel, McapRecorder
from vsqp_link.logs.schemas import FORMAT_1_PARTS
from vsqp_link.plans import builtin_timeline

INTEROP = Path(__file__).parent / "interop"
DATA = Path(__file__).parent / "data"


def _session(path, sequence="yaw-step", kinds=(ControllerKind.ANDI,)):
    af = default_airframe()
    return Session(
        af,
        default_airframe_text(),
        builtin_timeline(sequence),
        {k: ControllerConfig(LawConfig(kind=k)) for k in kinds},
        Path(path),
    )


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """A finished log with many small chunks, so that cuts fall between and inside them."""
    path = tmp_path_factory.mktemp("logs") / "small.mcap"
    import vsqp_link.hil.runs as runs

    original = runs.McapRecorder

    def small_chunks(*args, **kwargs):
        kwargs["chunk_size"] = 32 * 1024
        return original(*args, **kwargs)

    runs.McapRecorder = small_chunks  # type: ignore[misc]
    try:
        run_loopback(_session(path, kinds=(ControllerKind.ANDI, ControllerKind.INDI)))
    finally:
        runs.McapRecorder = original  # type: ignore[misc]
    return path


def _chunks_from_the_writers_index(path):
    """(chunk end offset, messages in it) from the summary's chunk and message indexes."""
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    out = []
    for ci in summary.chunk_indexes:
        end = ci.chunk_start_offset + ci.chunk_length
        block = io.BytesIO(data[end : end + ci.message_index_length])
        n = 0
        try:
            for r in StreamReader(block, skip_magic=True).records:
                if isinstance(r, MessageIndex):
                    n += len(r.records)
        except EndOfFile:  # a block of records ends without a footer
            pass
        out.append((end, n))
    return out


def test_a_finished_log_checks_valid(small_log):
    report = check(small_log)
    assert report.valid and not report.truncated and report.complete_chunks > 10
    assert report.recoverable_messages == report.summary_messages


def test_cuts_at_random_offsets_are_reported_and_recover_every_complete_chunk(small_log, tmp_path):
    data = small_log.read_bytes()
    chunks = _chunks_from_the_writers_index(small_log)
    with open(small_log, "rb") as f:
        original = [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]
    rng = np.random.default_rng(99)
    offsets = sorted(rng.integers(200, len(data) - 100, size=40))
    for cut in offsets:
        cut_path = tmp_path / "cut.mcap"
        cut_path.write_bytes(data[:cut])
        report = check(cut_path)
        assert report.truncated and not report.valid
        expected = sum(n for end, n in chunks if end <= cut)
        out = tmp_path / "fixed.mcap"
        saved = recover(cut_path, out).saved
        assert saved == expected == report.recoverable_messages
        assert check(out).valid
        with open(out, "rb") as f:
            got = [
                (c.topic, m.log_time, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)
            ]
        assert got == original[:expected]  # the same messages, in the same order


def test_chunks_reach_the_disk_at_least_once_a_second(tmp_path):
    wall = [0.0]
    path = tmp_path / "live.mcap"
    af = default_airframe()
    from vsqp_link.hil.bridge import Bridge, WholeTickSink
    from vsqp_link.hil.loopback import LoopbackFlightController

    with McapRecorder(path, 4, now=lambda: wall[0], chunk_size=64 * 1024 * 1024) as rec:
        written_at = []  # (fake wall time, messages recorded so far)

        class Clocked(WholeTickSink):
            def record(self, *args):
                wall[0] += 0.01  # each tick takes 10 ms of wall time
                written_at.append((wall[0], rec.messages))
                if len(written_at) % 50 == 0:
                    # what a SIGKILL now would leave: the bytes on disk
                    kept = scan(path).message_count
                    older = [n for t, n in written_at if t <= wall[0] - 1.0]
                    assert kept >= (older[-1] if older else 0)

        bridge = Bridge(af, sinks=[rec, Clocked()])
        bridge.fly(LoopbackFlightController(af), ControllerKind.ANDI, builtin_timeline("yaw-step"))


def _file_size_limit(limit):
    """A child's files cannot grow past ``limit`` bytes: its writes fail as on a full
    disk (``EFBIG``), whoever makes them (the recorder writes from Rust)."""

    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_a_full_disk_ends_the_run_cleanly_and_keeps_what_was_written(tmp_path):
    path = tmp_path / "full.mcap"
    args = ["hil", "--sequence", "yaw-step", "--controller", "andi", "--out", str(path)]
    done = subprocess.run(
        [sys.executable, "-m", "vsqp_link", *args],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_file_size_limit(70_000),  # half the log
    )
    assert done.returncode != 0
    lines = done.stderr.strip().splitlines()
    assert "File too large" in lines[-1] and "logs recover" in lines[-1]
    assert "Traceback" not in done.stderr
    report = check(path)
    assert report.truncated and report.recoverable_messages > 500
    assert recover(path, tmp_path / "saved.mcap").saved == report.recoverable_messages


def _start_hil(path):
    # in real time, as a HIL run that gets killed flies, and long enough that the signal
    # lands while it flies however slow the machine is (it is always stopped by one)
    plan = path.with_suffix(".toml")
    plan.write_text(LONG_HOVER)
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "vsqp_link",
            "hil",
            "--sequence",
            str(plan),
            "--controller",
            "andi",
            "--realtime",
            "--out",
            str(path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_data(proc, path, messages=500, timeout=120.0):
    wait_for_messages(path, proc, messages, timeout)


@pytest.mark.realtime
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "Ctrl-C"])
def test_a_stop_signal_finishes_the_log(tmp_path, signum):
    path = tmp_path / "term.mcap"
    proc = _start_hil(path)
    _wait_for_data(proc, path)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err
    assert check(path).valid
    with open(path, "rb") as f:
        markers = [
            json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/vsqp/markers"])
        ]
    assert markers[-1]["kind"] == "run_end" and markers[-1]["note"] == "interrupted"
    # the log says what stopped the run
    _, events = read_topic(path, "/vsqp/events")
    said = [e["message"] for e in events if e["message"].startswith("interrupted by")]
    assert said == [
        f"interrupted by {'the user (Ctrl-C)' if signum == signal.SIGINT else 'Terminated'}"
    ]


@pytest.mark.realtime
def test_sigkill_leaves_a_recoverable_log(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = _start_hil(path)
    _wait_for_data(proc, path)
    proc.kill()
    proc.communicate(timeout=60)
    report = check(path)
    assert report.truncated and report.recoverable_messages > 500
    assert main(["logs", "recover", str(path), "-o", str(tmp_path / "r.mcap")]) == 0
    assert check(tmp_path / "r.mcap").valid


def test_logs_info_lists_the_warnings_and_errors_of_a_run(tmp_path, capsys):
    path = tmp_path / "events.mcap"
    with McapRecorder(path, 4) as rec:
        rec.event(1_000, "armed", LogLevel.INFO)
        rec.event(2_500_000, "flight controller silent for 0.50 s", LogLevel.WARNING)
        rec.event(3_000_000, "sequence aborted (roll 31 deg)", LogLevel.ERROR)
        rec.event(4_000_000, "debug detail", LogLevel.DEBUG)
    assert main(["logs", "info", str(path), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)["warnings"]
    assert got == [
        {"time_s": 2.5, "level": "warning", "message": "flight controller silent for 0.50 s"},
        {"time_s": 3.0, "level": "error", "message": "sequence aborted (roll 31 deg)"},
    ]
    assert main(["logs", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "warnings and errors" in text and "sequence aborted (roll 31 deg)" in text
    assert "armed" not in text and "debug detail" not in text
    # the recorder keeps them in a metadata record too, which a reader finds without
    # reading the whole file: the same list
    assert read_metadata(path)["warnings"]["count"] == "2"
    assert read_warnings(path) == got


def test_warnings_of_a_log_without_their_record_are_read_from_its_events(tmp_path):
    # a log recovered after a crash has no record: the events are the source
    path = tmp_path / "bare.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("foxglove.Log", "jsonschema", b"{}")
        channel = writer.register_channel("/vsqp/events", "json", schema)
        for t_ns, level, text in ((1_000_000, 2, "fine"), (2_000_000, 4, "motors cut")):
            body = {"timestamp": {"sec": 0, "nsec": t_ns}, "level": level, "message": text}
            writer.add_message(channel, t_ns, json.dumps(body).encode(), t_ns)
        writer.finish()
    assert "warnings" not in read_metadata(path)
    assert read_warnings(path) == [{"time_s": 0.002, "level": "error", "message": "motors cut"}]


def test_logs_commands_and_exit_codes(small_log, tmp_path, capsys):
    assert main(["logs", "check", str(small_log)]) == 0
    assert "valid" in capsys.readouterr().out
    assert main(["logs", "info", str(small_log), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["valid"] and data["duration_s"] == pytest.approx(8.0)
    kinds = [m["kind"] for m in data["markers"]]
    assert kinds == ["run_start", "step_start", "step_end", "run_end"] * 2
    assert {"airframe", "controllers", "run"} <= set(data["metadata"])
    assert data["warnings"] == []  # a clean loopback run
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(small_log.read_bytes()[:100_000])
    assert main(["logs", "check", str(cut)]) == 1
    assert "truncated" in capsys.readouterr().out
    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("hello")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert main(["logs", "check", str(not_mcap)]) == 1
    capsys.readouterr()
    for argv in (
        ["logs", "info", str(not_mcap)],
        ["logs", "info", str(empty)],
        ["logs", "recover", str(empty), "-o", str(tmp_path / "x.mcap")],
        ["logs", "info", str(tmp_path / "missing.mcap")],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("vsqp-link: error:")


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
@pytest.mark.skipif(
    not (INTEROP / "node_modules" / "@mcap" / "core").is_dir(),
    reason="@mcap/core is not installed (npm install --prefix tests/interop)",
)
@pytest.mark.interop
@pytest.mark.parametrize("which", ["small", "recovered", "full-run"])
def test_mcap_core_reads_our_logs_with_crc_validation(which, small_log, tmp_path):
    if which == "small":
        path = small_log
    elif which == "recovered":
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(small_log.read_bytes()[:200_000])
        path = tmp_path / "recovered.mcap"
        recover(cut, path)
    else:
        path = tmp_path / "run.mcap"
        assert main(["hil", "--out", str(path), "--json"]) == 0
    result = subprocess.run(
        ["node", str(INTEROP / "read_mcap.mjs"), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    theirs = json.loads(result.stdout)
    with open(path, "rb") as f:
        ours = {}
        for _, c, _ in make_reader(f).iter_messages():
            ours[c.topic] = ours.get(c.topic, 0) + 1
    assert theirs["counts"] == ours
    assert theirs["statistics"] == sum(ours.values())
    assert theirs["schemas"]["/vsqp/events"] == "foxglove.Log"


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
@pytest.mark.skipif(
    not (INTEROP / "node_modules" / "@foxglove" / "rosmsg2-serialization").is_dir(),
    reason="@foxglove/rosmsg2-serialization is not installed (npm install --prefix tests/interop)",
)
@pytest.mark.interop
def test_foxglove_decoders_read_the_binary_channels_as_flown(tmp_path):
    """Foxglove's own ROS 2 decoders read the CDR channels, and find exactly the values
    of the run (kept at full precision in memory, beside the log)."""
    from vsqp_link.hil.trace import Trace

    af = default_airframe()
    kind = ControllerKind.INDI
    path = tmp_path / "cdr.mcap"
    session = Session(
        af,
        default_airframe_text(),
        builtin_timeline("yaw-step"),
        {kind: ControllerConfig(LawConfig(kind=kind))},
        path,
    )
    trace = Trace()
    run_loopback(session, extra_sinks=[trace])
    every = 50
    result = subprocess.run(
        ["node", str(INTEROP / "decode_cdr.mjs"), str(path), str(every)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    theirs = json.loads(result.stdout)
    ticks = theirs["/vsqp/tick"]
    assert len(ticks) == -(-len(trace.columns["time_s"]) // every)

    def f32(name, k, field):  # what the log holds of the run's value
        return logged(trace.array(name)[k, 0], field)

    for i, tick in enumerate(ticks):
        k = i * every
        body = tick["body"]
        assert int(tick["log_time_ns"]) == round(trace.array("time_s")[k] * 1e9)
        assert body["timestamp"]["sec"] * 10**9 + body["timestamp"]["nanosec"] == int(
            tick["log_time_ns"]
        )
        truth = body["truth"]
        assert truth["position_ned_m"] == f32("position", k, "truth.position_ned_m")
        q = truth["attitude"]
        assert [q["w"], q["x"], q["y"], q["z"]] == f32("attitude", k, "truth.attitude")
        assert truth["motors_pprz"] == f32("motors", k, "truth.motors_pprz")
        outputs = trace.array("outputs")[k, 0]
        assert truth["specific_force_m_s2"][2] == logged(outputs[0], "truth.specific_force_m_s2")[0]
        assert truth["angular_accel_rad_s2"] == logged(outputs[1:], "truth.angular_accel_rad_s2")
        assert body["actuators"]["command_pprz"] == f32("command", k, "actuators.command_pprz")
        assert body["controller"]["y_desired"] == f32("y_desired", k, "controller.y_desired")
        assert body["law"] == "indi" and body["armed"] is True


def test_the_markers_index_holds_every_marker_of_the_channel(small_log, tmp_path):
    with open_log(small_log) as reader:
        indexed = read_markers(reader)
        channel = [
            (m.log_time, json.loads(m.data))
            for _, _, m in reader.iter_messages(topics=["/vsqp/markers"])
        ]
    assert len(indexed) > 4 and indexed == channel
    with open_indexed(small_log) as log:  # the record decoded as it is read
        assert list(log.markers()) == channel
    # a log without the index (recovered after a crash) reads the channel instead
    saved = tmp_path / "saved.mcap"
    data = small_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 9 // 10])
    recover(cut, saved)
    with open_log(saved) as reader:
        assert "markers" not in {m.name for m in reader.iter_metadata()}
        found = read_markers(reader)
    assert found and found == [m for m in channel if m[0] <= found[-1][0]]


_JSON_VALUE = st.one_of(st.text(), st.floats(allow_nan=False), st.integers(), st.none())


@settings(max_examples=80, deadline=None)
@given(
    elements=st.lists(
        st.one_of(
            st.tuples(st.integers(0, 2**63 - 1), st.dictionaries(st.text(max_size=6), _JSON_VALUE)),
            _JSON_VALUE,  # (an element that is a number may be cut at a block's end)
        ),
        max_size=30,
    ),
    block=st.integers(1, 64),
    spaced=st.booleans(),
)
def test_the_markers_record_decodes_block_by_block_as_json_does_whole(elements, block, spaced):
    """Elements, numbers and multi-byte characters cut at every block boundary: the
    streamed decoding gives what ``json.loads`` gives of the whole text."""
    text = json.dumps(elements, indent=1 if spaced else None).encode()
    stream = io.BytesIO(text)
    got = list(_json_elements(stream.read, len(text), block))
    assert got == json.loads(text)


def test_a_log_of_format_1_reads_as_the_same_flight_in_format_2(tmp_path, capsys):
    """``data/format1-roll-step.mcap`` was written by vsqp-link before the tick message
    (four float64 channels a tick); the same flight recorded now (one float32 tick)
    reads the same by the old channels' names, and analyses the same."""
    old = DATA / "format1-roll-step.mcap"
    new = tmp_path / "new.mcap"
    seq = str(DATA / "short-roll-step.toml")
    assert main(["hil", "-s", seq, "-c", "indi", "--noise", "--out", str(new), "--json"]) == 0
    capsys.readouterr()
    assert "log_format" not in read_metadata(old)["run"]
    assert read_metadata(new)["run"]["log_format"] == "2"
    for topic in FORMAT_1_PARTS:
        t_old, old_msgs = read_topic(old, topic)
        t_new, new_msgs = read_topic(new, topic)
        assert len(t_old) == 325 and np.array_equal(t_old, t_new), topic
        for a, b in zip(old_msgs, new_msgs, strict=True):
            fields_a, fields_b = dict(flatten(a)), dict(flatten(b))
            assert fields_a.keys() == fields_b.keys(), topic
            part = topic.rsplit("/", 1)[1]  # truth, imu, actuators, controller
            for key, value in fields_a.items():
                if isinstance(value, float):  # the new log: the old double, as a tick keeps it
                    field = f"{part}.{key.split('[')[0].split('.')[0]}"
                    if field == "truth.outputs":  # a_z, p_dot, q_dot, r_dot
                        force = key == "outputs.a_z"
                        field = (
                            f"truth.{'specific_force_m_s2' if force else 'angular_accel_rad_s2'}"
                        )
                    assert logged(value, field) == [fields_b[key]], (topic, key)
                else:
                    assert value == fields_b[key], (topic, key)
    for log in (old, new):  # every reader of the logs takes the old format
        for args in (["info"], ["check"], ["export", "-o", str(tmp_path / log.stem)]):
            assert main(["logs", args[0], str(log), *args[1:]]) == 0, args
    capsys.readouterr()
    figures = []
    for log in (old, new):
        assert main(["logs", "analyze", str(log), "--json"]) == 0
        figures.append(json.loads(capsys.readouterr().out)["steps"][0])
    assert figures[0].keys() == figures[1].keys()
    for key in ("rise_time_s", "peak_az_mean", "settling_time_s", "overshoot"):
        # a_z near 9.8 m/s^2 moves by up to a float32 step (1e-6) of a 5e-3 peak
        assert figures[1][key] == pytest.approx(figures[0][key], rel=1e-3, abs=1e-9), key


def _tick_layout(rounded=True):
    from vsqp_link.logs.cdr import CdrLayout, definition

    text = definition("vsqp_link/msg/Tick", 4, rounded)
    return text, CdrLayout(text)


def test_the_ticks_schema_states_each_fields_resolution_as_the_docs_table_gives():
    import re

    text, layout = _tick_layout()
    fields = [k for k in layout.slices if k.count(".") == 1 and "attitude." not in k]
    assert sorted(fields) == sorted(TICK_RESOLUTION)  # every float field is in the table
    for field, k in TICK_RESOLUTION.items():
        leaf = field.split(".")[1]
        if leaf == "attitude":  # a quaternion: its four fields say it
            lines = [f"float32 {c}  " for c in "wxyz"]
        else:
            lines = [f" {leaf}  "]
        for start in lines:
            (line,) = [x for x in text.splitlines() if start in x and x.startswith("float32")]
            stated = re.findall(r"\(rounded to 2\^(-?\d+)", line)
            assert stated == ([] if k is None else [str(k)]), line
    plain, _ = _tick_layout(rounded=False)
    assert "rounded" not in plain and len(plain.splitlines()) == len(text.splitlines())


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("rounded", [True, False])
def test_a_tick_keeps_each_value_to_its_fields_resolution_ties_to_even(compiled, rounded):
    """Random values of every magnitude a field takes, ties of its resolution, and values
    that are not finite, packed by the recorder's packer (compiled, or numpy for arrays
    it does not take); the message holds Python's rounding of each, then float32's."""
    from vsqp_link.logs.recorder import TickPacker

    _, layout = _tick_layout(rounded)
    packer = TickPacker(layout)
    rng = np.random.default_rng(7)
    n = layout.n_floats
    for trial in range(200):
        x = rng.normal(0.0, 10.0 ** rng.uniform(-4, 3.8), n)
        if trial % 4 == 1:  # ties: odd multiples of half the resolution
            for field, k in TICK_RESOLUTION.items():
                a, m = layout.slices[field]
                if k is not None:
                    x[a : a + m] = (rng.integers(-4000, 4000, m) + 0.5) * 2.0**k
        if trial % 4 == 2:
            x[rng.integers(0, n, 3)] = [np.nan, np.inf, -np.inf]
        row = x.reshape(1, n)
        if not compiled:  # a view the compiled packer refuses (not C-contiguous)
            row = np.repeat(row, 2, axis=1)[:, ::2]
            assert not row.flags.c_contiguous
        data = packer.pack(1_234_567, (row,), False, True, "andi")
        got = layout.floats(data)
        assert layout.decode(data)["law"] == "andi"
        for field in TICK_RESOLUTION:
            a, m = layout.slices[field]
            want = logged(x[a : a + m], field, rounded)
            np.testing.assert_array_equal(got[a : a + m], want, err_msg=field)


def test_a_rounded_log_analyses_as_the_exact_one_and_motor_tests_are_exact(tmp_path, capsys):
    """What ``logs analyze`` prints of a log of rounded ticks is what it prints of the
    same flight kept exact (``--exact-log``): roll-step, whose a_z peaks of 0.017 m/s^2
    gave a ratio to INDI one digit off when a_z was rounded to 2^-18. A motor test keeps
    its values exact (identification reads their change tick by tick)."""
    tables = []
    for extra in ([], ["--exact-log"]):
        log = tmp_path / f"roll{len(extra)}.mcap"
        assert main(["hil", "-s", "roll-step", "--out", str(log), *extra]) == 0
        capsys.readouterr()
        assert main(["logs", "analyze", str(log)]) == 0
        tables.append(capsys.readouterr().out.split("\n", 1)[1])  # (past the file's name)
        with open_log(log) as reader:
            schema = next(s for s in reader.get_summary().schemas.values() if "Tick" in s.name)
        assert ("rounded to" in schema.data.decode()) == (not extra)
        assert _tick_rounded(log, capsys) == (not extra)
    assert tables[0] == tables[1] and "roll-step" in tables[0]
    bench = tmp_path / "bench.mcap"
    assert main(["motor-test", "--out", str(bench)]) == 0
    capsys.readouterr()
    assert _tick_rounded(bench, capsys) is False


def _tick_rounded(log, capsys):
    """What ``logs info`` says of the tick's values: rounded, or kept whole."""
    assert main(["logs", "info", str(log), "--json"]) == 0
    (tick,) = [c for c in json.loads(capsys.readouterr().out)["channels"] if "tick" in c["topic"]]
    assert main(["logs", "info", str(log)]) == 0
    said = "/vsqp/tick: each value rounded" in capsys.readouterr().out
    assert said == tick["rounded"]
    return tick["rounded"]


def test_the_compiled_pose_message_is_the_text_pythons_formatting_writes():
    """The recorder formats ``/vsqp/pose`` with C's snprintf; Python's ``%`` formatting
    of the same template gives the same text for any value, tiny, huge, signed zero,
    and the non-finite ones (null)."""
    from vsqp_link.logs.recorder import McapRecorder, pose_text
    from vsqp_link.plant import PlantState

    rng = np.random.default_rng(11)
    values = rng.standard_normal(7000) * 10.0 ** rng.integers(-12, 13, 7000)
    specials = [0.0, -0.0, 1e-5, 9.9999995e-5, 1234567.5, np.nan, -np.nan, np.inf, -np.inf]
    values[: len(specials) * 7 : 7] = specials
    recorder = McapRecorder("unused.mcap", 4)  # (not entered: no file is written)
    for k, v in enumerate(values.reshape(-1, 7)):
        state = PlantState(v[None, :3].copy(), None, v[None, 3:].copy(), None, None, None, None)
        t_us = 1_000_003 * k
        expected = pose_text(t_us, v[:3].tolist(), v[3:].tolist()).encode()
        assert recorder._pose(t_us, state) == expected
        json.loads(expected)  # (and it is JSON)
