"""``vsqp-link watch`` and ``vsqp-link logs import`` (``hil/watch.py``,
``logs/telemetry.py``): a ground station that records what a vehicle says."""

from __future__ import annotations

import base64
import json
import math
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import tracemalloc
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from helpers import LONG_HOVER, wait_for_messages
from hil_peer import fc_process, free_udp_port
from pymavlink.dialects.v20 import all as pymavlink_all

from vsqp_link.hil.watch import MAX_VEHICLES, STATUS_LINES, Watcher
from vsqp_link.logs.integrity import check
from vsqp_link.logs.reader import open_log
from vsqp_link.logs.telemetry import TelemetryRecorder, import_tlog, read_tlog

INTEROP = Path(__file__).parent / "interop"
FOXGLOVE = shutil.which("node") is not None and (INTEROP / "node_modules" / "@mcap").is_dir()
D = pymavlink_all


class Process(subprocess.Popen):
    """A command whose stderr and stdout lines are read as they come."""

    def __init__(self, cmd: list[str], **kw) -> None:
        super().__init__(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
        self.lines: list[str] = []
        self.out: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(self.stderr), daemon=True).start()
        threading.Thread(target=lambda: self.out.extend(self.stdout), daemon=True).start()

    def wait_for(self, pattern: str, timeout: float = 120.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines) + list(self.out):
                found = re.search(pattern, line)
                if found:
                    return found
            if self.poll() is not None:
                time.sleep(0.5)  # (its last lines)
                break
            time.sleep(0.05)
        raise AssertionError(f"never said {pattern!r}: {''.join(self.lines + self.out)}")

    def interrupt(self, timeout: float = 60.0) -> int:
        self.send_signal(signal.SIGINT)
        try:
            return self.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            return self.wait()


def _vsqp(*args: str, **kw) -> Process:
    return Process([sys.executable, "-m", "vsqp_link", *args], **kw)


def _bridge(tmp_path: Path, fc_port: int, gcs_port: int) -> Process:
    plan = tmp_path / "hover.toml"
    plan.write_text(LONG_HOVER)
    return _vsqp(
        "hil",
        "--sequence",
        str(plan),
        "-c",
        "andi",
        "--port",
        f"udpout:127.0.0.1:{fc_port}",
        "--gcs",
        f"udpout:127.0.0.1:{gcs_port}",
        "--realtime",
        "--out",
        str(tmp_path / "run.mcap"),
    )


def _expected_body(msg) -> dict:
    """pymavlink's own decoding of a frame, as the JSON channel should hold it."""
    body = {
        "system_id": msg.get_srcSystem(),
        "component_id": msg.get_srcComponent(),
        "sequence": msg.get_seq(),
    }
    for key, value in msg.to_dict().items():
        if key == "mavpackettype":
            continue
        if isinstance(value, float) and not math.isfinite(value):
            value = None
        elif isinstance(value, list):
            value = [None if isinstance(v, float) and not math.isfinite(v) else v for v in value]
        body[key] = value
    return body


def _read(path: Path) -> dict[str, list[tuple[int, dict]]]:
    out: dict[str, list[tuple[int, dict]]] = {}
    with open_log(path) as reader:
        for _, channel, message, body in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, body))
    return out


def _assert_channels_match_frames(log: dict[str, list[tuple[int, dict]]]) -> set[str]:
    """Every frame's decoding by pymavlink is in the channel of its message, at its
    time; return the message names seen."""
    parser = D.MAVLink(None, 0, 0)
    decoded: dict[str, list[tuple[int, dict]]] = {}
    names = set()
    for t, frame in log["/mavlink/frames"]:
        raw = base64.b64decode(frame["data"])
        msg = parser.decode(bytearray(raw))
        assert msg.get_msgId() == frame["msgid"] and msg.get_type() == frame["name"]
        names.add(msg.get_type())
        decoded.setdefault(msg.get_type(), []).append((t, _expected_body(msg)))
    assert {t.removeprefix("/mavlink/") for t in log} - {"frames"} == names
    for name, expected in decoded.items():
        assert log[f"/mavlink/{name}"] == expected, name
    return names


def _schemas(path: Path) -> dict[str, bytes]:
    with open_log(path) as reader:
        summary = reader.get_summary()
    assert summary is not None
    return {c.topic: summary.schemas[c.schema_id].data for c in summary.channels.values()}


# -- against vsqp-link fc ---------------------------------------------------------------
@pytest.mark.realtime
def test_watch_records_every_message_the_vehicle_sent_and_ends_on_ctrl_c(tmp_path):
    fc_port, gcs_port = free_udp_port(), free_udp_port()
    log = tmp_path / "watch.mcap"
    with fc_process(f"udpin:127.0.0.1:{fc_port}", idle_exit=30.0):
        watch = _vsqp("watch", "--port", f"udpin:127.0.0.1:{gcs_port}", "--out", str(log))
        watch.wait_for(r"listening on")
        bridge = _bridge(tmp_path, fc_port, gcs_port)
        try:
            watch.wait_for(r"showing vehicle 1:1")
            wait_for_messages(log, watch, 400)
            code = watch.interrupt()
        finally:
            bridge.interrupt()
    assert code == 0, "".join(watch.lines)
    summary = "".join(watch.out)
    assert re.search(r"vehicle: 1:1 +GENERIC quadrotor +mode ANDI +ARMED", summary), summary
    assert re.search(r"watched [\d.]+ s: [\d,]+ frames, vehicle 1:1, 0 of its frames lost", summary)
    report = check(log)
    assert report.valid, report.problems
    names = _assert_channels_match_frames(_read(log))
    for wanted in ("HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS", "CURRENT_MODE"):
        assert wanted in names
    if FOXGLOVE:  # Foxglove's own reader opens it, CRCs checked
        found = json.loads(
            subprocess.run(
                ["node", str(INTEROP / "read_mcap.mjs"), str(log)],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
        )
        assert found["counts"]["/mavlink/frames"] == len(_read(log)["/mavlink/frames"])
        assert found["schemas"]["/mavlink/ATTITUDE"] == "mavlink.ATTITUDE"
    # the other readers of the project take it
    from vsqp_link.cli import main

    assert main(["logs", "info", str(log)]) == 0
    assert main(["logs", "export", str(log), "-o", str(tmp_path / "csv")]) == 0
    assert (tmp_path / "csv").is_dir()


# -- hostile input ----------------------------------------------------------------------
def _frames(rng: np.random.Generator, n: int, systems: int) -> list[bytes]:
    out = []
    senders = [D.MAVLink(None, s, 1) for s in range(1, systems + 1)]
    for k in range(n):
        mav = senders[0] if k % 4 else senders[int(rng.integers(0, systems))]
        if k % 100 == 0:
            mav = senders[0]  # the vehicle first heard, heard again and again
        if k % 50 == 0:
            msg = mav.heartbeat_encode(2, D.MAV_AUTOPILOT_PX4, 0x81, 0x30000, 4)
        elif k % 97 == 0:
            msg = mav.statustext_encode(6, f"line {k}".encode())
        else:
            msg = mav.attitude_encode(k, *rng.normal(size=6))
        out.append(bytes(msg.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
        if k % 13 == 0:
            out.append(rng.bytes(int(rng.integers(1, 40))))  # garbage between frames
    return out


def test_the_watcher_keeps_bounded_state_whatever_comes(tmp_path):
    a, b = socket.socketpair()
    from hil_peer import SocketTransport

    from vsqp_link.hil.link import Link

    link = Link(SocketTransport(b), "pair:watch", 255, 190, dialect=D, keep_unknown=True)
    rng = np.random.default_rng(7)
    with TelemetryRecorder(tmp_path / "w.mcap") as rec:
        watcher = Watcher(link, rec)
        peaks = []
        for _round in range(2):
            tracemalloc.start()
            for _ in range(10):
                a.sendall(b"".join(_frames(rng, 2000, 200)))
                while watcher.poll(0.05):
                    pass
            peaks.append(tracemalloc.get_traced_memory()[1])
            tracemalloc.stop()
    assert len(watcher.vehicles) == MAX_VEHICLES and watcher.untracked > 0
    shown = watcher.shown()
    assert shown is not None and (shown.system, shown.component) == (1, 1)
    assert len(shown.said) == STATUS_LINES
    assert len(shown.last) <= 3  # one message per type
    assert link.stats.crc_errors > 0
    # the second 20,000 frames need no more memory than the first
    assert peaks[1] < 1.5 * peaks[0], peaks
    a.close()
    link.close()
    assert check(tmp_path / "w.mcap").valid


@pytest.mark.realtime
def test_watch_through_a_flood_of_garbage_and_strangers_then_silence(tmp_path):
    port = free_udp_port()
    log = tmp_path / "flood.mcap"
    watch = _vsqp("watch", "--port", f"udpin:127.0.0.1:{port}", "--out", str(log))
    watch.wait_for(r"listening on")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng = np.random.default_rng(11)
    frames = _frames(rng, 30_000, 40)
    sent = 0
    start = time.monotonic()
    # 10,000 frames a second for three seconds, a datagram of 20 each 2 ms
    for i in range(0, len(frames), 20):
        sock.sendto(b"".join(frames[i : i + 20]), ("127.0.0.1", port))
        sent += 1
        delay = start + sent * 0.002 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    sock.close()
    watch.wait_for(r"showing vehicle 1:1")
    wait_for_messages(log, watch, 1000)
    watch.wait_for(r"vehicle 1:1 lost: nothing heard for \d+ s")  # it went silent
    code = watch.interrupt()  # and the user ends it
    assert code == 0, "".join(watch.lines)
    summary = "".join(watch.out)
    assert re.search(r"LOST: nothing heard for \d+ s", summary), summary
    assert re.search(r"from senders beyond the first 16", summary), summary
    assert "also heard" in summary
    assert check(log).valid


# -- tlogs --------------------------------------------------------------------------------
def test_a_tlog_imports_frame_by_frame_and_a_cut_one_to_its_last_whole_frame(tmp_path):
    mav = D.MAVLink(None, 1, 1)
    rng = np.random.default_rng(5)
    stamps = 1_700_000_000_000_000 + np.cumsum(rng.integers(1, 20_000, size=200))
    data = bytearray()
    for k, t in enumerate(stamps):
        msg = (
            mav.attitude_encode(k, *rng.normal(size=6))
            if k % 10
            else mav.heartbeat_encode(2, 12, 0, 0, 4)
        )
        data += int(t).to_bytes(8, "big") + bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    path = tmp_path / "flight.tlog"
    path.write_bytes(bytes(data))
    got = list(read_tlog(path))
    assert [t for t, _ in got] == [int(t) * 1000 for t in stamps]
    assert import_tlog(path, tmp_path / "flight.mcap") == 200
    log = _read(tmp_path / "flight.mcap")
    assert len(log["/mavlink/ATTITUDE"]) == 180 and len(log["/mavlink/HEARTBEAT"]) == 20
    _assert_channels_match_frames(log)
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(bytes(data[:-5]))
    assert len(list(read_tlog(cut))) == 199
    from vsqp_link.cli import main

    bad = tmp_path / "not.tlog"
    bad.write_bytes(b"this is not a telemetry log at all")
    assert main(["logs", "import", str(bad), "-o", str(tmp_path / "x.mcap")]) == 2
    assert (
        main(["logs", "import", str(tmp_path / "flight.mcap"), "-o", str(tmp_path / "y.mcap")]) == 2
    )


@pytest.mark.interop
@pytest.mark.realtime
def test_mavproxys_tlog_imports_to_what_watch_records_of_the_same_link(tmp_path):
    pytest.importorskip("MAVProxy", reason="MAVProxy is not installed")
    fc_port, gcs_port, watch_port = free_udp_port(), free_udp_port(), free_udp_port()
    watched = tmp_path / "watch.mcap"
    state = tmp_path / "mavproxy"
    proxy = Process(
        [
            sys.executable,
            "-m",
            "MAVProxy.mavproxy",
            f"--master=udpin:127.0.0.1:{gcs_port}",
            f"--out=udpout:127.0.0.1:{watch_port}",
            "--nowait",
            f"--state-basedir={state}",
        ],
        stdin=subprocess.PIPE,
        cwd=tmp_path,
    )
    watch = _vsqp("watch", "--port", f"udpin:127.0.0.1:{watch_port}", "--out", str(watched))
    try:
        watch.wait_for(r"listening on")
        with fc_process(f"udpin:127.0.0.1:{fc_port}", idle_exit=30.0):
            bridge = _bridge(tmp_path, fc_port, gcs_port)
            try:
                proxy.wait_for(r"online system 1")
                watch.wait_for(r"showing vehicle 1:1")
                wait_for_messages(watched, watch, 400)
            finally:
                bridge.interrupt()
    finally:
        assert watch.interrupt() == 0
        # MAVProxy's own way out: its telemetry log written whole
        assert proxy.stdin is not None
        proxy.stdin.write("exit\n")
        proxy.stdin.flush()
        try:
            proxy.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proxy.interrupt()
    tlog = state / "mav.tlog"
    assert tlog.exists(), "".join(proxy.out)
    imported = tmp_path / "tlog.mcap"
    assert import_tlog(tlog, imported) > 0
    a, b = _read(watched), _read(imported)
    _assert_channels_match_frames(a)
    _assert_channels_match_frames(b)
    # a frame both saw is the same message on the same channel, decoded the same
    by_frame = {f["data"] for _, f in b["/mavlink/frames"]}
    common = [f for _, f in a["/mavlink/frames"] if f["data"] in by_frame and f["system_id"] == 1]
    from_vehicle = [f for _, f in a["/mavlink/frames"] if f["system_id"] == 1]
    # MAVProxy's log and watch's overlap (MAVProxy keeps its last second or so to
    # itself when it exits); where they overlap, a frame is on the same channel,
    # decoded the same (each log's channels are pymavlink's decoding of its frames)
    assert len(common) > 100, (len(common), len(from_vehicle))
    steady = Counter(f["name"] for f in from_vehicle)
    in_tlog = {f["name"] for _, f in b["/mavlink/frames"] if f["system_id"] == 1}
    assert {n for n, k in steady.items() if k >= 3} <= in_tlog
    sa, sb = _schemas(watched), _schemas(imported)
    for topic in set(sa) & set(sb):
        assert sa[topic] == sb[topic], topic


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
@pytest.mark.skipif(
    not (INTEROP / "node_modules" / "@foxglove" / "ws-protocol").is_dir(),
    reason="@foxglove/ws-protocol is not installed (npm install --prefix tests/interop)",
)
@pytest.mark.interop
@pytest.mark.realtime
def test_watch_live_streams_what_it_records_to_foxgloves_client(tmp_path):
    fc_port, gcs_port = free_udp_port(), free_udp_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        live_port = s.getsockname()[1]
    log = tmp_path / "watch.mcap"
    topics = "/mavlink/ATTITUDE,/mavlink/HEARTBEAT"
    client = subprocess.Popen(
        ["node", str(INTEROP / "live_client.mjs"), f"ws://127.0.0.1:{live_port}", topics, "120"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    watch = _vsqp(
        "watch",
        "--port",
        f"udpin:127.0.0.1:{gcs_port}",
        "--out",
        str(log),
        "--live",
        f"127.0.0.1:{live_port}",
    )
    with fc_process(f"udpin:127.0.0.1:{fc_port}", idle_exit=30.0):
        watch.wait_for(r"listening on")
        bridge = _bridge(tmp_path, fc_port, gcs_port)
        try:
            watch.wait_for(r"showing vehicle 1:1")
            wait_for_messages(log, watch, 400)
            assert watch.interrupt() == 0, "".join(watch.lines)
        finally:
            bridge.interrupt()
    out, err = client.communicate(timeout=60)
    assert client.returncode == 0, err
    live = json.loads(out)
    advertised = {c["topic"]: c for c in live["channels"]}
    assert advertised["/mavlink/ATTITUDE"]["schemaName"] == "mavlink.ATTITUDE"
    logged = {}
    for t, body in _read(log)["/mavlink/ATTITUDE"]:
        logged.setdefault(t, []).append(body)
    streamed = [m for m in live["messages"] if m["topic"] == "/mavlink/ATTITUDE"]
    assert len(streamed) >= 20
    for m in streamed:  # each as recorded, at its log time (JSON: 0.0 comes as 0)
        assert m["body"] in logged[int(m["log_time_ns"])]
    assert any(m["topic"] == "/mavlink/HEARTBEAT" for m in live["messages"])
