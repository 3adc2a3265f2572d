"""The live view (``--live``): the log's channels over the Foxglove WebSocket protocol.

Read by Foxglove's own client library (npm ``@foxglove/ws-protocol``) with Foxglove's
own decoders, and held against the log read by the ``mcap`` library; a client that never
reads loses messages (counted), never a tick.
"""

from __future__ import annotations

import json
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import TICK_RESOLUTION
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from vsqp_link.airframe import default_airframe, default_airframe_text
from vsqp_link.bench.live import stalled_client
from vsqp_link.cli import _live_alone, main
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.hil.runs import Session, run_loopback
from vsqp_link.logs.live import LiveServer, parse_address
from vsqp_link.logs.recorder import channel_descriptions
from vsqp_link.plans import builtin_timeline

INTEROP = Path(__file__).parent / "interop"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _log(path: Path) -> tuple[dict[str, tuple], list[tuple[str, int, bytes]]]:
    """The log's channels (topic -> encoding, schema name, schema encoding, schema text)
    and its messages (topic, log time [ns], bytes), read with the mcap library."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        channels = {}
        for c in summary.channels.values():
            s = summary.schemas[c.schema_id]
            channels[c.topic] = (c.message_encoding, s.name, s.encoding, s.data.decode())
        messages = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages()]
    return channels, messages


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
@pytest.mark.skipif(
    not (INTEROP / "node_modules" / "@foxglove" / "ws-protocol").is_dir(),
    reason="@foxglove/ws-protocol is not installed (npm install --prefix tests/interop)",
)
@pytest.mark.realtime
@pytest.mark.interop
def test_foxglove_s_client_sees_the_log_s_channels_and_its_values_live(tmp_path):
    port = _free_port()
    topics = "/vsqp/tick,/vsqp/markers,/vsqp/events"
    client = subprocess.Popen(
        ["node", str(INTEROP / "live_client.mjs"), f"ws://127.0.0.1:{port}", topics, "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    log = tmp_path / "live.mcap"
    run = subprocess.run(
        [sys.executable, "-m", "vsqp_link", "hil", "-s", "yaw-step", "-c", "andi", "--realtime"]
        + ["--live", f"127.0.0.1:{port}", "--live-wait", "30", "--json", "--out", str(log)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    out, err = client.communicate(timeout=60)
    assert client.returncode == 0, err
    live = json.loads(out)
    summary = json.loads(run.stdout)["live"]
    # a client slower than the loop (a loaded host) is sent fewer ticks, and told so;
    # never fewer markers or events
    dropped = {t: c["dropped"] for t, c in summary["channels"].items()}
    assert summary["clients"] == 1 and summary["dropped"] == dropped.get("/vsqp/tick", 0)

    # the advertised channels are the log's (those of its channels this run wrote to),
    # with the log's schemas
    channels, messages = _log(log)
    advertised = {
        c["topic"]: (c["encoding"], c["schemaName"], c["schemaEncoding"], c["schema"])
        for c in live["channels"]
    }
    assert {topic: advertised[topic] for topic in channels} == channels
    assert set(advertised) == {c[0] for c in channel_descriptions(4)}

    # every tick, at the recorded times and rate, with the log's values
    ticks = [m for m in live["messages"] if m["topic"] == "/vsqp/tick"]
    logged = [(t, d) for topic, t, d in messages if topic == "/vsqp/tick"]
    times = [t for t, _ in logged]
    got_times = [int(m["log_time_ns"]) for m in ticks]
    position = {t: i for i, t in enumerate(times)}
    # the ticks that reached the client are the log's, in its order; with those dropped,
    # every one
    assert [position[t] for t in got_times] == sorted(position[t] for t in got_times)
    assert len(ticks) + dropped.get("/vsqp/tick", 0) == len(logged)
    assert {b - a for a, b in zip(times, times[1:], strict=False)} == {2_000_000}  # 500 Hz
    span_s = (ticks[-1]["arrival_ms"] - ticks[0]["arrival_ms"]) / 1e3
    flown = position[got_times[-1]] - position[got_times[0]]  # (ticks between them)
    assert flown / span_s == pytest.approx(500.0, rel=0.2)  # as paced, live
    schema_id = next(i for i, s in _schemas(log).items() if s.name == "vsqp_link/msg/Tick")
    decode = DecoderFactory().decoder_for("cdr", _schemas(log)[schema_id])
    assert decode is not None
    for m in ticks[::97]:
        want = decode(logged[position[int(m["log_time_ns"])]][1])
        got = m["body"]
        assert got["truth"]["position_ned_m"] == list(want.truth.position_ned_m)
        assert got["truth"]["attitude"]["w"] == want.truth.attitude.w
        assert got["truth"]["angular_accel_rad_s2"] == list(want.truth.angular_accel_rad_s2)
        assert got["actuators"]["command_pprz"] == list(want.actuators.command_pprz)
        assert got["actuators"]["measured_pprz"] == list(want.actuators.measured_pprz)
        assert got["law"] == want.law == "andi" and got["armed"] is want.armed

    # the markers (steps) and events stream too
    markers = [m["body"] for m in live["messages"] if m["topic"] == "/vsqp/markers"]
    logged_markers = [json.loads(d) for topic, _, d in messages if topic == "/vsqp/markers"]
    assert markers == logged_markers
    assert {m["kind"] for m in markers} >= {"run_start", "step_start", "step_end", "run_end"}
    events = [m["body"]["message"] for m in live["messages"] if m["topic"] == "/vsqp/events"]
    assert any("loopback session" in e for e in events)


def _count_ticks(port: int, seen: list[int]) -> None:
    """Subscribe to ``/vsqp/tick`` (retrying until the server is up); count its
    messages until the server closes the connection."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    for _ in range(1000):
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1"])  # type: ignore[list-item]
            break
        except OSError:
            time.sleep(0.02)
    with ws:
        ws.recv(timeout=10)
        channels = json.loads(ws.recv(timeout=10))["channels"]
        tick = next(c["id"] for c in channels if c["topic"] == "/vsqp/tick")
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": tick}]}))
        n = 0
        try:
            for message in ws:
                n += isinstance(message, bytes)
        except ConnectionClosed:
            pass
    seen.append(n)


def _schemas(path: Path) -> dict:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return summary.schemas


def _session(out: Path, server: LiveServer | None) -> Session:
    configs = {k: ControllerConfig(LawConfig(kind=k)) for k in ControllerKind}
    return Session(
        default_airframe(),
        default_airframe_text(),
        builtin_timeline("yaw-step"),
        configs,
        out,
        live=server,
    )


def test_a_client_that_never_reads_loses_messages_not_ticks(tmp_path):
    """The run's results and log are those of a run without a client; every message
    published is counted as sent or dropped, and some were dropped."""
    alone = run_loopback(_session(tmp_path / "alone.mcap", None))
    server = LiveServer(channel_descriptions(4), "127.0.0.1", 0, backlog=64).start()
    try:
        with stalled_client(server.port):
            assert server.wait_for_subscriber(5.0)
            watched = run_loopback(_session(tmp_path / "watched.mcap", server))
            stats = server.close()
    finally:
        server.close()
    assert [s.as_json() for o in watched.outcomes for s in o.steps] == [
        s.as_json() for o in alone.outcomes for s in o.steps
    ]
    _, alone_messages = _log(tmp_path / "alone.mcap")
    _, watched_messages = _log(tmp_path / "watched.mcap")
    assert watched_messages == alone_messages
    assert stats.clients == 1
    assert stats.sent + stats.dropped == len(watched_messages)
    assert stats.dropped > len(watched_messages) // 2  # the socket and 64 queued, no more


def test_a_taken_port_is_one_line_and_nothing_flies(tmp_path, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        log = tmp_path / "x.mcap"
        assert main(["hil", "--live", f"127.0.0.1:{port}", "--out", str(log)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"cannot serve the live view on 127.0.0.1:{port}: the port is in use" in err
    assert not log.exists()


@pytest.mark.parametrize(
    ("argv", "want"),
    [
        (["hil", "--live"], ["hil", "--live", "127.0.0.1:8765"]),
        (["hil", "--live", "-s", "hover"], ["hil", "--live", "127.0.0.1:8765", "-s", "hover"]),
        (["hil", "--live", "0.0.0.0:9000"], ["hil", "--live", "0.0.0.0:9000"]),
        (["hil", "--", "--live"], ["hil", "--", "--live"]),
    ],
)
def test_live_alone_listens_on_the_default_address(argv, want):
    assert _live_alone(argv) == want


@pytest.mark.parametrize("bad", ["localhost:http", "127.0.0.1:0", "127.0.0.1:70000", ":"])
def test_a_bad_live_address_is_one_line(bad, tmp_path, capsys):
    assert main(["hil", "--live", bad, "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--live" in err
    assert not (tmp_path / "x.mcap").exists()


def test_parse_address():
    assert parse_address("127.0.0.1:8765") == ("127.0.0.1", 8765)
    assert parse_address("9000") == ("127.0.0.1", 9000)
    assert parse_address("[::1]:9000") == ("::1", 9000)


_PATH = re.compile(r'^(/[\w/]+)(?:\{(\w+)=="([^"]*)"\})?((?:\.\w+|\[\d+\])*)$')


def _resolve(message: object, rest: str) -> object:
    """Walk ``.field`` and ``[index]`` steps into a decoded message (attributes of a
    ROS 2 message, keys of a JSON object)."""
    for name, index in re.findall(r"\.(\w+)|\[(\d+)\]", rest):
        if name:
            message = message[name] if isinstance(message, dict) else getattr(message, name)
        else:
            message = message[int(index)]  # type: ignore[index]
    return message


def test_every_panel_of_the_layout_reads_a_topic_and_field_a_log_has(tmp_path, capsys):
    """`vsqp-link layout`: each message path resolves, in a recorded log decoded by
    the mcap library (ros2msg with mcap-ros2-support, JSON), to a number (or the
    marker's kind); each filter matches messages of the log."""
    log = tmp_path / "three.mcap"
    assert main(["hil", "-s", "yaw-step", "--out", str(log)]) == 0
    assert main(["layout", "-o", str(tmp_path / "layout.json")]) == 0
    doc = json.loads((tmp_path / "layout.json").read_text())
    from vsqp_link.logs.layout import message_paths

    decoders = DecoderFactory()
    found: dict[str, list[object]] = {}
    schemas: dict[str, str] = {}
    with open(log, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            schemas[channel.topic] = schema.name
            if channel.message_encoding == "json":
                body: object = json.loads(message.data)
            else:
                decode = decoders.decoder_for(channel.message_encoding, schema)
                assert decode is not None
                body = decode(message.data)
            if len(found.setdefault(channel.topic, [])) < 5000:
                found[channel.topic].append(body)
    paths = message_paths(doc)
    assert len(paths) > 20
    for path in paths:
        match = _PATH.match(path)
        assert match, path
        topic, field, value, rest = match.groups()
        assert topic in found, f"{path}: no {topic} in the log"
        messages = found[topic]
        if field is not None:
            messages = [m for m in messages if getattr(m, field) == value]
            assert messages, f"{path}: no message of the log with {field} == {value!r}"
        if rest:
            leaf = _resolve(messages[0], rest)
            assert isinstance(leaf, (int, float, str)) and not isinstance(leaf, bool), path
    assert schemas["/vsqp/pose"] == "foxglove.PoseInFrame"
    assert schemas["/vsqp/events"] == "foxglove.Log"
    capsys.readouterr()


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
@pytest.mark.skipif(
    not (INTEROP / "node_modules" / "@foxglove" / "ws-protocol").is_dir(),
    reason="@foxglove/ws-protocol is not installed (npm install --prefix tests/interop)",
)
@pytest.mark.interop
def test_fc_live_streams_what_the_flight_controller_received_and_answered(tmp_path):
    """`vsqp-link fc --live`: a tick message per sensor packet (the IMU sample as it
    came, the commands it answered, its law's internals) and its events."""
    port, mav_port = _free_port(), _free_port()
    client = subprocess.Popen(
        ["node", str(INTEROP / "live_client.mjs"), f"ws://127.0.0.1:{port}"]
        + ["/vsqp/tick,/vsqp/events,/vsqp/pose", "60"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    fc = subprocess.Popen(
        [sys.executable, "-m", "vsqp_link", "fc", "--port", f"udpin:127.0.0.1:{mav_port}"]
        + ["--idle-exit", "2", "--live", f"127.0.0.1:{port}"],
        stderr=subprocess.PIPE,
        text=True,
    )
    log = tmp_path / "hil.mcap"
    # the bridge's own live view, in a HIL session, read by a client of this process
    bridge_port = _free_port()
    seen: list[int] = []
    reader = threading.Thread(target=_count_ticks, args=(bridge_port, seen), daemon=True)
    reader.start()
    run = subprocess.run(
        [sys.executable, "-m", "vsqp_link", "hil", "--port", f"udpout:127.0.0.1:{mav_port}"]
        + ["-s", "yaw-step", "-c", "andi", "--json", "--out", str(log)]
        + ["--live", f"127.0.0.1:{bridge_port}", "--live-wait", "30"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    reader.join(30)
    bridge_live = json.loads(run.stdout)["live"]
    # every tick of the HIL session, or told it was dropped (a slow client, on a loaded
    # host)
    tick_drops = bridge_live["channels"].get("/vsqp/tick", {}).get("dropped", 0)
    assert bridge_live["clients"] == 1 and bridge_live["dropped"] == tick_drops
    assert len(seen) == 1 and seen[0] + tick_drops == 2000
    _, fc_err = fc.communicate(timeout=30)
    out, err = client.communicate(timeout=30)
    assert client.returncode == 0, err
    # a client slower than the loop (a loaded host) is sent fewer ticks and poses, and
    # told so; never fewer markers or events
    assert "1 client, " in fc_err, fc_err
    dropped = {"/vsqp/tick": 0, "/vsqp/pose": 0}
    if "none lost" not in fc_err:
        assert "every marker and event delivered" in fc_err, fc_err
        by_channel = re.search(r"by channel: ([^)]*)\)", fc_err)
        assert by_channel is not None, fc_err
        for item in by_channel.group(1).split(", "):
            topic, n = item.rsplit(" ", 1)
            assert topic in dropped, fc_err
            dropped[topic] = int(n.replace(",", ""))
    answered = re.search(r"answered (\d+) sensor packets", fc_err)
    assert answered is not None, fc_err
    live = json.loads(out)
    ticks = [m for m in live["messages"] if m["topic"] == "/vsqp/tick"]
    # a tick published per packet answered (one sent again is answered, not published)
    assert len(ticks) + dropped["/vsqp/tick"] == int(answered.group(1)) == 2000
    schemas = _schemas(log)
    decode = DecoderFactory().decoder_for(
        "cdr", next(s for s in schemas.values() if s.name == "vsqp_link/msg/Tick")
    )
    assert decode is not None
    _, messages = _log(log)
    logged = {t: decode(d) for topic, t, d in messages if topic == "/vsqp/tick"}
    armed = [m for m in ticks if m["body"]["armed"]]
    # every tick the bridge flew that the client was sent (the first may precede arming)
    assert len(armed) >= 1990 - dropped["/vsqp/tick"]
    for m in armed:
        want = logged[int(m["log_time_ns"])]
        body = m["body"]
        assert body["imu"]["accel_m_s2"] == list(want.imu.accel_m_s2)  # float32, as sent
        assert body["imu"]["gyro_rad_s"] == list(want.imu.gyro_rad_s)
        # the flight controller's double, and the float32 the bridge received, each
        # rounded to the tick's resolution: the same, or one step apart
        step = 2.0 ** TICK_RESOLUTION["actuators.command_pprz"]
        assert body["actuators"]["command_pprz"] == pytest.approx(
            list(want.actuators.command_pprz), rel=0, abs=step
        )
        assert body["law"] == "andi" and None not in body["controller"]["y_used"]
        assert body["truth"]["specific_force_m_s2"] == [None] * 3  # not known there
    events = [m["body"]["message"] for m in live["messages"] if m["topic"] == "/vsqp/events"]
    assert "law andi selected" in events and "armed" in events
    # the pose at 50 Hz for the 3D panel, where the state says the vehicle is
    poses = [m for m in live["messages"] if m["topic"] == "/vsqp/pose"]
    published = len(ticks) + dropped["/vsqp/tick"]
    assert len(poses) + dropped["/vsqp/pose"] == pytest.approx(published / 10, abs=2)
    for m in poses[::20]:
        want = logged[int(m["log_time_ns"])]
        position = m["body"]["pose"]["position"]
        got = [position["x"], position["y"], position["z"]]
        # the state the flight controller received, and the log's tick, rounded
        step = 2.0 ** TICK_RESOLUTION["truth.position_ned_m"]
        assert got == pytest.approx(list(want.truth.position_ned_m), rel=1e-6, abs=step)
        step = 2.0 ** TICK_RESOLUTION["truth.attitude"]
        w = m["body"]["pose"]["orientation"]["w"]
        assert w == pytest.approx(want.truth.attitude.w, rel=1e-6, abs=step)


class _SlowClient(threading.Thread):
    """A WebSocket client on 127.0.0.1 that subscribes to every channel and reads one
    message a millisecond or slower, through a small receive buffer, until the server
    closes the connection: a view slower than the loop. ``received``: (topic, log time
    [ns], bytes) of each message, in the order they came."""

    def __init__(self, port: int, pause_s: float = 0.001) -> None:
        super().__init__(daemon=True)
        self.port, self.pause_s = port, pause_s
        self.received: list[tuple[str, int, bytes]] = []
        self.subscribed = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        import struct

        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        try:
            sock = socket.create_connection(("127.0.0.1", self.port), timeout=10)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8192)
            with connect(
                f"ws://127.0.0.1:{self.port}",
                sock=sock,
                subprotocols=["foxglove.websocket.v1"],  # type: ignore[list-item]
                max_queue=4,
            ) as ws:
                ws.recv(timeout=10)  # serverInfo
                channels = json.loads(ws.recv(timeout=10))["channels"]
                topic = {c["id"]: c["topic"] for c in channels}
                subs = [{"id": 100 + c["id"], "channelId": c["id"]} for c in channels]
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                self.subscribed.set()
                try:
                    for message in ws:
                        if isinstance(message, bytes):
                            op, sid, log_time = struct.unpack_from("<BIQ", message)
                            assert op == 1
                            self.received.append((topic[sid - 100], log_time, message[13:]))
                        time.sleep(self.pause_s)
                except ConnectionClosed:
                    pass
        except BaseException as exc:  # (seen by the test)
            self.error = exc
            self.subscribed.set()


def test_a_slow_client_gets_every_marker_and_event_and_each_channel_at_the_kept_rate(tmp_path):
    """`paper` (126 markers, 127 events in the issue's run) as fast as the loop goes, to
    a client far slower: it is sent every marker and event the log holds, in order (the
    log read with the mcap library), every channel at KEEP_RATE_HZ of log time or more
    where the log has it, and the rest thinned; the drops are counted per channel."""
    from vsqp_link.logs.live import KEEP_RATE_HZ, KEPT_TOPICS
    from vsqp_link.plans import resolve_plan

    af = default_airframe()
    plan = resolve_plan("paper", af)
    kinds = plan.kinds(None)
    runs = plan.runs(kinds)
    server = LiveServer(channel_descriptions(4), "127.0.0.1", 0).start()
    client = _SlowClient(server.port)
    try:
        client.start()
        assert client.subscribed.wait(30) and client.error is None
        assert server.wait_for_subscriber(30)
        session = Session(
            af,
            default_airframe_text(),
            runs[0][1],
            {k: ControllerConfig(LawConfig(kind=k)) for k in kinds},
            tmp_path / "paper.mcap",
            runs=runs,
            live=server,
        )
        run_loopback(session)
        stats = server.close()
    finally:
        server.close()
    client.join(60)
    assert not client.is_alive() and client.error is None
    _, logged = _log(tmp_path / "paper.mcap")
    by_topic: dict[str, list[tuple[int, bytes]]] = {}
    for topic, t, data in logged:
        by_topic.setdefault(topic, []).append((t, data))
    got: dict[str, list[tuple[int, bytes]]] = {}
    for topic, t, data in client.received:
        got.setdefault(topic, []).append((t, data))
    # the markers and events: every one, in the log's order
    assert len(by_topic["/vsqp/markers"]) > 100 and len(by_topic["/vsqp/events"]) > 100
    for topic in KEPT_TOPICS & set(by_topic):
        assert got[topic] == by_topic[topic], topic
    # the loop outran the client: the tick stream was thinned, and counted so
    assert stats.dropped_by_topic["/vsqp/tick"] > len(by_topic["/vsqp/tick"]) // 2
    assert stats.dropped == sum(stats.dropped_by_topic.values())
    period_ns = 1e9 / KEEP_RATE_HZ
    for topic, messages in by_topic.items():
        received = got.get(topic, [])
        # what it was sent, it received; the rest is counted as dropped
        assert stats.sent_by_topic[topic] == len(received), topic
        assert stats.sent_by_topic[topic] + stats.dropped_by_topic[topic] == len(messages)
        # a subsequence of the log's messages of the channel, in their order
        it = iter(messages)
        assert all(m in it for m in received), topic
        # at the stated rate or more: no gap longer than its period and the channel's own
        times = [t for t, _ in messages]
        own_gap = max((b - a for a, b in zip(times, times[1:], strict=False)), default=0)
        seen = [times[0], *(t for t, _ in received), times[-1]]
        gaps = [b - a for a, b in zip(seen, seen[1:], strict=False)]
        assert max(gaps) <= period_ns + own_gap, topic
    text = stats.describe()
    assert "by channel: /vsqp/tick" in text and "every marker and event delivered" in text


def test_a_client_too_far_behind_on_the_kept_messages_is_disconnected_not_thinned(tmp_path):
    server = LiveServer(channel_descriptions(4), "127.0.0.1", 0, kept_limit=4096).start()
    try:
        with stalled_client(server.port):
            assert server.wait_for_subscriber(5.0)
            run_loopback(_session(tmp_path / "x.mcap", server))
            stats = server.close()
    finally:
        server.close()
    _, messages = _log(tmp_path / "x.mcap")
    assert stats.cut_off == 1 and stats.clients == 1
    assert stats.sent + stats.dropped <= len(messages)
    assert stats.as_json()["cut_off"] == 1
    assert "1 disconnected, too far behind on the markers and events" in stats.describe()
