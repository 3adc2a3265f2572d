"""Files a user has: a vsqp-link log as the `mcap` library writes it in every layout it
offers (unchunked, chunked, each compression, with and without summary, with foreign
channels beside), damaged in the ways files are (a zeroed header, a duplicated or
swapped chunk), and every `logs` command on them.

What the commands find is held to an independent walk of the same file with the `mcap`
library (its non-seeking reader, which reads the records in order and needs no index).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import functools
import io
import json
import operator
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers import FOXGLOVE, foxglove_counts
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, IndexType, Writer

from vsqp_link.airframe import default_airframe
from vsqp_link.cli import main
from vsqp_link.control import ControllerKind
from vsqp_link.hil.bridge import Bridge
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.logs.analyze import analyze_log
from vsqp_link.logs.integrity import check, recover
from vsqp_link.logs.recorder import McapRecorder
from vsqp_link.plans import builtin_timeline


@pytest.fixture(scope="module")
def ours(tmp_path_factory):
    """A log of two laws' yaw step, by vsqp-link's recorder, in chunks of 16 KB."""
    path = tmp_path_factory.mktemp("layouts") / "ours.mcap"
    af = default_airframe()
    seq = builtin_timeline("yaw-step")
    with McapRecorder(path, af.n_actuators, chunk_size=16 * 1024) as rec:
        bridge = Bridge(af, sinks=[rec])
        start = 0  # the runs follow each other on one clock, as a session flies them
        for i, kind in enumerate((ControllerKind.INDI, ControllerKind.ANDI)):
            outcome = bridge.fly(LoopbackFlightController(af), kind, seq, start, i)
            start = outcome.end_us
    return path


def _run(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def _records(path: Path):
    """Every message of ``path`` as (topic, log time, data), in file order, read by the
    mcap library's non-seeking reader (no index, no summary needed)."""
    with open(path, "rb") as f:
        return [
            (c.topic, m.log_time, m.data)
            for _, c, m in NonSeekingReader(f, validate_crcs=True).iter_messages()
        ]


def _rewrite(
    src: Path,
    dst: Path,
    foreign: bool,
    shuffled: bool = False,
    bodies: list[dict] | None = None,
    **options,
) -> None:
    """``src`` copied record by record by the mcap library's own writer, with its
    ``options`` (and, with ``foreign``, three channels vsqp-link does not decode). With
    ``shuffled``, the messages are written out of time order (each pair of blocks of 97
    swapped), so that chunks overlap in time and hold their messages out of order. With
    ``bodies``, a JSON channel ``/other/json`` of those messages, spread over the log."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        writer = Writer(g, **options)
        writer.start("", "another tool")
        schemas = {
            s.id: writer.register_schema(s.name, s.encoding, s.data)
            for s in summary.schemas.values()
        }
        channels = {
            c.id: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id])
            for c in summary.channels.values()
        }
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, dict(m.metadata))
        extra = []
        if foreign:
            proto = writer.register_schema("pkg.Thing", "protobuf", b"\x0a\x00")
            ros = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
            extra = [
                (writer.register_channel("/other/proto", "protobuf", proto), b"\x08\x01"),
                (
                    writer.register_channel("/other/string", "cdr", ros),
                    b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00",
                ),
                (writer.register_channel("/other/flat", "flatbuffer", 0), b"\x00" * 8),
            ]
        found = list(reader.iter_messages(log_time_order=False))
        if bodies:
            own = writer.register_channel("/other/json", "json", 0)
            every = max(1, len(found) // len(bodies))
            extra += [(own, json.dumps(b).encode()) for b in bodies]
        if shuffled:
            blocks = [found[k : k + 97] for k in range(0, len(found), 97)]
            for k in range(0, len(blocks) - 1, 2):
                blocks[k], blocks[k + 1] = blocks[k + 1], blocks[k][::-1]
            found = [x for b in blocks for x in b]
        for n, (_, c, m) in enumerate(found):
            writer.add_message(channels[c.id], m.log_time, m.data, m.publish_time)
            if foreign and n % 50 == 0:
                for channel, data in extra[:3]:
                    writer.add_message(channel, m.log_time, data, m.log_time)
            if bodies and n % every == 0 and n // every < len(bodies):
                channel, data = extra[-len(bodies) + n // every]
                writer.add_message(channel, m.log_time, data, m.log_time)
        writer.finish()


LAYOUTS = {
    "unchunked": {"use_chunking": False},
    "chunked-none": {"compression": CompressionType.NONE, "chunk_size": 8192},
    "chunked-lz4": {"compression": CompressionType.LZ4, "chunk_size": 8192},
    "chunked-zstd": {"compression": CompressionType.ZSTD},
    "chunk-index-only": {"index_types": IndexType.CHUNK, "chunk_size": 8192},
    "out-of-order": {"shuffled": True, "chunk_size": 8192},
    "no-summary-index": {
        "index_types": IndexType.NONE,
        "use_statistics": False,
        "use_summary_offsets": False,
        "repeat_channels": False,
        "repeat_schemas": False,
    },
}


@pytest.mark.parametrize("foreign", [False, True], ids=["ours", "with-foreign"])
@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_every_layout_the_mcap_library_writes_is_read(ours, tmp_path, layout, foreign):
    path = tmp_path / f"{layout}.mcap"
    _rewrite(ours, path, foreign, **LAYOUTS[layout])
    expected = _records(path)
    counts: dict[str, int] = {}
    for topic, _, _ in expected:
        counts[topic] = counts.get(topic, 0) + 1

    code, out, err = _run("logs", "check", str(path))
    assert code == 0, err + out
    report = check(path)
    assert report.recoverable_messages == len(expected)

    code, out, err = _run("logs", "info", str(path), "--json")
    assert code == 0, err
    info = json.loads(out)
    assert {c["topic"]: c["messages"] for c in info["channels"]} == counts
    assert info["messages"] == len(expected)
    markers = [m for m in info["markers"] if m["kind"] == "step_start"]
    assert len(markers) == 2

    saved = tmp_path / "saved.mcap"
    code, out, err = _run("logs", "recover", str(path), "-o", str(saved))
    assert code == 0, err
    assert sorted(_records(saved)) == sorted(expected)

    code, out, err = _run("logs", "export", str(path), "-o", str(tmp_path / "csv"))
    assert code == 0, err
    for topic, n in counts.items():
        target = tmp_path / "csv" / (topic.strip("/").replace("/", "_") + ".csv")
        if topic.startswith("/other/"):
            assert not target.exists() and "skipped" in out
            continue
        with open(target, newline="") as f:
            assert sum(1 for _ in csv.reader(f)) - 1 == n

    # the figures of the same messages are the same, however the file lays them out
    stats = analyze_log(path)
    assert {s.controller for s in stats} == {"indi", "andi"}
    np.testing.assert_equal(
        [dataclasses.asdict(x) for x in stats],
        [dataclasses.asdict(x) for x in original_figures(ours)],
    )


@functools.cache
def original_figures(path: Path):
    return analyze_log(path)


FOREIGN_TICK = (
    b"builtin_interfaces/Time stamp\nfloat32 x\n"
    + b"=" * 80
    + b"\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
"""Another tool's message on ``/vsqp/tick``: a stamp and one float."""


def test_a_foreign_tick_channel_is_refused_in_one_line(tmp_path):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as g:
        writer = Writer(g)
        writer.start("", "another tool")
        schema = writer.register_schema(
            "x/msg/Tick",
            "ros2msg",
            FOREIGN_TICK,
        )
        tick = writer.register_channel("/vsqp/tick", "cdr", schema)
        marks = writer.register_channel("/vsqp/markers", "json", 0)
        for i in range(10):
            writer.add_message(tick, i, b"\x00\x01\x00\x00" + bytes(12), i)
        writer.add_message(marks, 3, json.dumps({"kind": "step_start"}).encode(), 3)
        writer.finish()
    for command in ("analyze", "plot"):
        args = ["logs", command, str(path)] + (
            ["-o", str(tmp_path / "png")] if command == "plot" else []
        )
        code, _, err = _run(*args)
        assert code == 2 and err.count("\n") == 1, err
        assert "not vsqp-link's" in err


def _chunks(path: Path) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record, from the summary's chunk indexes (mcap)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


def test_recover_finds_the_chunks_behind_a_zeroed_header(ours, tmp_path):
    """The first 4 KB zeroed (magic, header, the first chunk's start): every chunk
    after them is found by its structure, and its messages kept."""
    original = ours.read_bytes()
    data = bytearray(original)
    data[:4096] = bytes(4096)
    path = tmp_path / "zeroed.mcap"
    path.write_bytes(bytes(data))
    intact = [(o, n) for o, n in _chunks(ours) if o >= 4096]
    expected = [m for o, n in intact for m in _chunk_messages(original[o : o + n])]
    saved = tmp_path / "saved.mcap"
    code, out, err = _run("logs", "recover", str(path), "-o", str(saved))
    assert code == 0, err
    assert "unreadable bytes" in out
    got = {(t, d) for _, t, d in _records(saved)}
    assert set(expected) <= got and len(expected) > 0
    assert check(saved).valid


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    what=st.sampled_from(["duplicate", "swap", "remove"]),
    pick=st.integers(0, 10_000),
)
def test_recover_keeps_each_intact_chunk_once(ours, tmp_path, what, pick):
    """A chunk duplicated, two swapped or one removed (the summary then lies about
    them): `recover` keeps each chunk's messages once, counted against the mcap
    library's reading of the chunk records themselves."""
    data = ours.read_bytes()
    chunks = _chunks(ours)
    i = pick % len(chunks)
    j = (i + 1 + pick // len(chunks)) % len(chunks)
    pieces = [data[o : o + n] for o, n in chunks]
    start, end = chunks[0][0], chunks[-1][0] + chunks[-1][1]
    # chunks follow each other with their message indexes between: take each with them
    spans = [
        (o, (chunks[k + 1][0] if k + 1 < len(chunks) else end)) for k, (o, _) in enumerate(chunks)
    ]
    blocks = [data[a:b] for a, b in spans]
    if what == "duplicate":
        blocks.insert(i + 1, blocks[i])
    elif what == "swap" and i != j:
        blocks[i], blocks[j] = blocks[j], blocks[i]
    elif what == "remove":
        del blocks[i]
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(data[:start] + b"".join(blocks) + data[end:])
    kept = pieces if what != "remove" else pieces[:i] + pieces[i + 1 :]
    expected = []
    for piece in kept:
        expected += _chunk_messages(piece)
    saved = tmp_path / "saved.mcap"
    recover(damaged, saved)
    got = sorted((t, d) for _, t, d in _records(saved))
    assert got == sorted(expected)
    assert check(saved).valid
    if FOXGLOVE:  # and Foxglove's own indexed reader agrees, CRCs validated
        counts = foxglove_counts(saved)
        assert counts is not None and sum(counts.values()) == len(expected)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    what=st.sampled_from(["zero", "insert"]),
    at=st.integers(0, 2**32),
    pages=st.integers(1, 3),
    garbage=st.binary(min_size=1, max_size=6000),
)
def test_recover_keeps_exactly_the_chunks_damage_leaves_intact(
    ours, tmp_path, what, at, pages, garbage
):
    """Pages of 4 KB zeroed anywhere (the header, a chunk, the summary), or garbage
    inserted anywhere: `recover` keeps the messages of every chunk the damage leaves
    whole, each once, and none of a chunk it touched (counted with the mcap library's
    own chunk reader on the original file)."""
    data = ours.read_bytes()
    chunks = _chunks(ours)
    if what == "zero":
        lo = (at % (len(data) // 4096 + 1)) * 4096
        hi = min(lo + pages * 4096, len(data))
        damaged = data[:lo] + bytes(hi - lo) + data[hi:]
        intact = [(o, n) for o, n in chunks if o + n <= lo or o >= hi]
    else:
        lo = hi = at % (len(data) + 1)
        damaged = data[:lo] + garbage + data[lo:]
        intact = [(o, n) for o, n in chunks if o + n <= lo or o >= lo]
    path = tmp_path / "damaged.mcap"
    path.write_bytes(damaged)
    expected = [m for o, n in intact for m in _chunk_messages(data[o : o + n])]
    saved = tmp_path / "saved.mcap"
    recover(path, saved)
    got = sorted((t, d) for _, t, d in _records(saved))
    assert got == sorted(expected)
    assert check(saved).valid
    if FOXGLOVE:
        counts = foxglove_counts(saved)
        assert counts is not None and sum(counts.values()) == len(expected)


def _chunk_messages(record: bytes) -> list[tuple[int, bytes]]:
    """The messages of one chunk record, by the mcap library's own chunk reader."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    chunk = Chunk.read(ReadDataStream(io.BytesIO(record[9:])))
    return [
        (r.log_time, r.data)
        for r in breakup_chunk(chunk, validate_crc=True)
        if isinstance(r, Message)
    ]


def test_export_puts_every_value_on_its_own_row(ours, tmp_path):
    """A marker's optional fields (`ticks` on step_end only): every row has every
    column, a value only on the rows whose message holds it, in CSV and npz alike,
    checked against the markers read with the mcap library."""
    with open(ours, "rb") as f:
        markers = [
            (m.log_time, json.loads(m.data))
            for _, _, m in make_reader(f).iter_messages(topics=["/vsqp/markers"])
        ]
    code, _, err = _run(
        "logs", "export", str(ours), "-o", str(tmp_path / "csv"), "--channels", "/vsqp/markers"
    )
    assert code == 0, err
    with open(tmp_path / "csv" / "vsqp_markers.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(markers)
    code, _, err = _run(
        "logs",
        "export",
        str(ours),
        "-o",
        str(tmp_path / "m.npz"),
        "--format",
        "npz",
        "--channels",
        "/vsqp/markers",
    )
    assert code == 0, err
    arrays = np.load(tmp_path / "m.npz")
    assert all(len(arrays[k]) == len(markers) for k in arrays.files)
    for k, ((t, body), row) in enumerate(zip(markers, rows, strict=True)):
        assert int(row["log_time_ns"]) == t == arrays["/vsqp/markers/log_time_ns"][k]
        assert row["kind"] == body["kind"] == arrays["/vsqp/markers/kind"][k]
        ticks = body.get("ticks")
        assert row["ticks"] == ("" if ticks is None else str(ticks))
        if ticks is None:
            assert np.isnan(arrays["/vsqp/markers/ticks"][k])
        else:
            assert arrays["/vsqp/markers/ticks"][k] == ticks


def _flat(value, prefix=""):
    """A decoded message's leaves as ``(column, value)``, named as `logs export` names
    them (``a.b``, ``c[2]``): of a JSON body (dicts and lists), or of a ROS 2 message as
    the mcap library's own decoder gives it (its fields in the schema's order, the stamp
    ``timestamp.sec``/``timestamp.nsec`` as the JSON logs name it)."""
    fields = getattr(type(value), "__slots__", None)
    if isinstance(value, dict) or fields is not None:
        items = (
            value.items() if isinstance(value, dict) else [(f, getattr(value, f)) for f in fields]
        )
        for k, v in items:
            key = f"{prefix}.{k}" if prefix else k
            yield from _flat(v, "timestamp.nsec" if key == "timestamp.nanosec" else key)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            yield from _flat(v, f"{prefix}[{i}]")
    else:
        yield prefix, value


_LEAF = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=8),
)
_BODY = st.dictionaries(
    st.sampled_from(["kind", "n", "x", "note"]),
    st.one_of(
        _LEAF,
        st.lists(_LEAF, max_size=3),
        st.dictionaries(st.sampled_from(["a", "b"]), _LEAF, max_size=2),
    ),
    max_size=4,
)


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(bodies=st.lists(_BODY, min_size=1, max_size=12))
@example(bodies=[{"n": 2**70}, {"n": 1}])  # (an int that no int64 holds: text)
@example(bodies=[{"n": True}, {"n": 2}, {"x": [1.5, None]}])
def test_every_exported_column_equals_an_independent_read_of_the_log(ours, tmp_path, bodies):
    """Every channel (the CDR tick, the JSON ones, and one of arbitrary messages whose
    fields come and go, of any type), in CSV and npz: each column of each row is what
    the mcap library reads of that message (its ROS 2 decoder for CDR, ``json`` for
    JSON), a field a message lacks empty (CSV) or NaN / "" (npz), the columns the
    union of the fields in the order they first come."""
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    path = tmp_path / "extra.mcap"
    _rewrite(ours, path, False, bodies=bodies)
    expected: dict[str, list[tuple[int, dict]]] = {}
    with open(path, "rb") as f:
        ros2: dict[int, object] = {}
        for schema, channel, m in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                body = json.loads(m.data)
            else:
                if channel.id not in ros2:
                    ros2[channel.id] = Ros2Decoders().decoder_for("cdr", schema)
                body = ros2[channel.id](m.data)
            row = {"log_time_ns": m.log_time, **dict(_flat(body))}
            expected.setdefault(channel.topic, []).append((m.log_time, row))
    for topic in expected:  # the log's order (time, then file order)
        expected[topic].sort(key=lambda x: x[0])
    code, _, err = _run("logs", "export", str(path), "-o", str(tmp_path / "csv"))
    assert code == 0, err
    code, _, err = _run(
        "logs", "export", str(path), "-o", str(tmp_path / "a.npz"), "--format", "npz"
    )
    assert code == 0, err
    arrays = np.load(tmp_path / "a.npz")
    for topic, found in expected.items():
        rows = [r for _, r in found]
        columns = list(dict.fromkeys(k for r in rows for k in r))
        with open(
            tmp_path / "csv" / (topic.strip("/").replace("/", "_") + ".csv"), newline=""
        ) as f:
            table = list(csv.reader(f))
        assert table[0] == columns, topic
        assert len(table) - 1 == len(rows), topic
        for line, row in zip(table[1:], rows, strict=True):
            assert line == ["" if row.get(c) is None else str(row[c]) for c in columns]
        for c in columns:
            got = arrays[f"{topic}/{c}"]
            assert len(got) == len(rows), (topic, c)
            values = [r.get(c) for r in rows]
            if got.dtype.kind == "U":
                assert got.tolist() == ["" if v is None else str(v) for v in values]
            else:
                want = np.array([np.nan if v is None else float(v) for v in values])
                np.testing.assert_array_equal(got.astype(float), want, err_msg=f"{topic} {c}")


_REPEATED = """
name = "repeated-yaw"
description = "The yaw step, {n} times per law."
repetitions = {n}
lead = "0.5 s"
rest = "0.5 s"

[[segments]]
kind = "step"
axis = "r_dot"
amplitude = "1 rad/s^2"
duration = "0.5 s"
"""


def _peak_rss_kb(args: list[str], cwd: Path) -> tuple[int, int]:
    """Exit code and peak RSS [KB] of ``vsqp-link ARGS`` under a 500 MB address-space
    limit (what the kernel reports of the child: ``wait4``'s rusage)."""
    import os
    import resource
    import sys

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (500 * 2**20, 500 * 2**20))

    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "vsqp_link", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=limit,
    )
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_maxrss


@pytest.mark.slow
def test_every_command_reads_in_memory_that_does_not_grow_with_the_log(tmp_path):
    """Two logs of the same steps, one four times the other: each `logs` command ends
    well under a 500 MB address-space limit, and takes about the same memory for both
    (well under what the larger file's bytes would take, were it held)."""
    sizes = {}
    for n in (100, 400):
        plan = tmp_path / f"plan{n}.toml"
        plan.write_text(_REPEATED.format(n=n))
        log = tmp_path / f"log{n}.mcap"
        code, _, err = _run("hil", "-s", str(plan), "--out", str(log), "--json")
        assert code == 0, err
        sizes[n] = log.stat().st_size
    assert sizes[400] > 3.5 * sizes[100]
    growth = sizes[400] - sizes[100]
    for command in (
        ["check", "{log}"],
        ["info", "{log}", "--json"],
        ["recover", "{log}", "-o", "{log}.saved.mcap"],
        ["analyze", "{log}", "--json"],
        ["export", "{log}", "-o", "{log}.npz", "--format", "npz"],
    ):
        peaks = []
        for n in (100, 400):
            args = ["logs", *(a.format(log=tmp_path / f"log{n}.mcap") for a in command)]
            code, peak = _peak_rss_kb(args, tmp_path)
            assert code == 0, command
            peaks.append(peak * 1024)
        # a quarter of what holding the larger file's extra bytes once would take
        assert peaks[1] - peaks[0] < growth / 4, (command, peaks, growth)


def test_export_of_a_topic_with_two_channels_takes_the_first(tmp_path):
    """Another tool's log may give a topic two channels: export writes the first one's
    messages (the lower channel id), not a KeyError."""
    path = tmp_path / "two.mcap"
    with open(path, "wb") as g:
        writer = Writer(g)
        writer.start("", "another tool")
        first = writer.register_channel("/x", "json", 0)
        second = writer.register_channel("/x", "json", 0)
        for i in range(3):
            writer.add_message(first, i, json.dumps({"n": i}).encode(), i)
            writer.add_message(second, i, json.dumps({"m": i}).encode(), i)
        writer.finish()
    code, _, err = _run("logs", "export", str(path), "-o", str(tmp_path / "csv"))
    assert code == 0, err
    with open(tmp_path / "csv" / "x.csv", newline="") as f:
        assert list(csv.reader(f)) == [["log_time_ns", "n"], ["0", "0"], ["1", "1"], ["2", "2"]]


def test_the_tick_is_described_once_and_its_writers_take_their_arrays_from_it():
    """``TICK_ARRAYS`` (logs/cdr.py) is the tick: the schema's Tick message and its
    groups are written from it, in its order, with its comments (read back here from the
    schema text, line by line); what the recorder and a flight controller take each
    array from exists on real parts, of the size the schema gives; a flight controller
    knows what it is sent and what it answers, not the plant's own; a set of arrays
    that leaves one out, gives one twice or is not in the schema is refused."""
    from vsqp_link.logs.cdr import TICK_ARRAYS, CdrLayout, TickParts, definition, tick_array
    from vsqp_link.logs.schemas import CDR_TOPICS, TICK
    from vsqp_link.plant import Imu, ImuConfig, Plant, PlantConfig
    from vsqp_link.signals import ActuatorCommand

    n = 4
    text = definition(CDR_TOPICS[TICK], n)
    layout = CdrLayout(text)
    paths = tuple(a.path for a in TICK_ARRAYS)
    assert layout.row_order(paths) == paths  # the table's order is the schema's

    # the schema's text: each array declared, with its comment, in its group's message
    blocks = dict(
        (b.splitlines()[0].removeprefix("MSG: "), b) for b in text.split("=" * 80 + "\n")[1:]
    )
    tick = text.split("=" * 80)[0]
    for a in TICK_ARRAYS:
        line = f"{a.type.replace('{n}', str(n))} {a.name}  # {a.comment}"
        if a.group:
            group_type = re.search(rf"^(\S+) {a.group}  #", tick, re.M).group(1)
            assert line in blocks[group_type].splitlines(), a.path
        else:
            assert line in tick.splitlines(), a.path
    groups = [a.group for a in TICK_ARRAYS if a.group]
    assert groups == sorted(groups, key=groups.index)  # each group's arrays side by side
    declared = re.findall(r"^\S+ (\w+)  #", tick, re.M)
    assert declared == ["timestamp", *dict.fromkeys(a.group or a.name for a in TICK_ARRAYS)] + [
        "on_ground",
        "armed",
        "law",
    ]

    # the parts the recorder and a flight controller take the arrays from, made for real
    af = default_airframe()
    plant = Plant(af, PlantConfig())
    state = plant.hover_state()
    truth = plant.truth(state)
    sent = Imu(ImuConfig(seed=1)).sample(state, truth, 0)
    command = ActuatorCommand(0, af.u_min[None, :].copy())
    internals = np.zeros((1, layout.slices[tick_array("internals").path][1]))
    parts = TickParts(state, truth, sent, command, state.motors_pprz, internals)
    fc_parts = TickParts(None, None, sent, command, None, internals)
    for a in TICK_ARRAYS:
        size = layout.slices[a.path][1]
        assert np.asarray(operator.attrgetter(a.logged)(parts)).size == size, a.path
        if a.known is not None:
            assert np.asarray(operator.attrgetter(a.known)(fc_parts)).size == size, a.path
    assert {a.path for a in TICK_ARRAYS if a.known is None} == {
        "truth.rates_rad_s",
        "truth.specific_force_m_s2",
        "truth.angular_accel_rad_s2",
        "truth.motors_pprz",
        "actuators.measured_pprz",
    }
    for bad, why in (
        ({*paths} - {"imu.gyro_rad_s"}, "starts at float"),
        ({*paths} - {"controller"}, "floats of the message"),
        ({*paths, "imu.gyro"}, "not fields of the message"),
        ({*paths, "truth.attitude.w"}, "starts at float"),
    ):
        with pytest.raises(ValueError, match=why):
            layout.row_order(bad)
