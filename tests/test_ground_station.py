"""The vehicle a ground station sees (``hil/telemetry.py``, ``hil/relay.py``,
``hil/served.py``): standard telemetry, the small protocols, and a relay that loses
nothing it is given."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict

import numpy as np
import pytest
from helpers import LONG_HOVER
from hil_peer import fc_process, free_udp_port, link_pair, read_frames
from scipy.spatial.transform import Rotation

from vsqp_link.airframe import default_airframe, default_airframe_text
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.hil.fc_server import FlightControllerServer
from vsqp_link.hil.protocol import mavlink
from vsqp_link.hil.relay import GroundStationRelay, renumbered
from vsqp_link.hil.runs import HilOptions, Session, run_hil
from vsqp_link.hil.telemetry import DEFAULT_RATES_HZ, Mode, Telemetry, VehicleView
from vsqp_link.timeline import Step, Timeline

M = mavlink
MODES = [Mode("ANDI", 1), Mode("INDI", 2), Mode("LL-INDI", 3)]
GCS = (255, 190)


class Sent(list):
    """What a :class:`Telemetry` sent, decoded as a ground station would."""

    def __init__(self) -> None:
        super().__init__()
        self.mav = M.MAVLink(None, 1, 1)
        self.parser = M.MAVLink(None, *GCS)

    def __call__(self, msg) -> None:
        buf = bytes(msg.pack(self.mav))
        self.append(self.parser.decode(bytearray(buf)))

    def of(self, name: str) -> list:
        return [m for m in self if m.get_type() == name]


def _request(command: int, *params: float, target=(1, 1)):
    p = [*params, *[0.0] * (7 - len(params))]
    msg = M.MAVLink(None, *GCS).command_long_encode(*target, command, 0, *p)
    return M.MAVLink(None, *GCS).decode(bytearray(msg.pack(M.MAVLink(None, *GCS))))


def _decoded(msg):
    mav = M.MAVLink(None, *GCS)
    return mav.decode(bytearray(msg.pack(mav)))


def _view(t_us: int, q=(1.0, 0.0, 0.0, 0.0), pos=(0.0, 0.0, -10.0), mode=1, armed=True):
    return VehicleView(t_us, q, (0.1, -0.2, 0.3), pos, (0.5, -0.25, 0.125), armed, mode, None)


def _fly(tel: Telemetry, seconds: float, rate_hz: float = 500.0, start_us: int = 0, **kw):
    for k in range(int(seconds * rate_hz)):
        tel.update(_view(start_us + round(k * 1e6 / rate_hz), **kw))


# -- the streams ----------------------------------------------------------------------
def test_each_stream_goes_at_px4s_default_rate_on_the_vehicle_clock():
    sent = Sent()
    tel = Telemetry(sent.mav, sent, MODES)
    _fly(tel, 20.0)
    counts = Counter(m.get_type() for m in sent)
    for mid, hz in DEFAULT_RATES_HZ.items():
        name = M.mavlink_map[mid].msgname
        # 20 s of the vehicle's clock: 20 * rate messages, the first at time 0
        assert abs(counts[name] - 20 * hz) <= 1, (name, counts[name], hz)


def test_attitude_and_position_are_what_the_flight_controller_was_given():
    sent = Sent()
    tel = Telemetry(sent.mav, sent, MODES)
    rot = Rotation.from_euler("ZYX", [1.2, -0.3, 0.4])  # yaw, pitch, roll
    x, y, z, w = rot.as_quat()
    tel.update(_view(0, pos=(0.0, 0.0, -10.0)))  # home: where it was first
    tel.update(_view(2_000_000, q=(w, x, y, z), pos=(3.0, -4.0, -12.5)))
    att = sent.of("ATTITUDE")[-1]
    yaw, pitch, roll = rot.as_euler("ZYX")
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((roll, pitch, yaw), abs=1e-6)
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == pytest.approx((0.1, -0.2, 0.3))
    assert att.time_boot_ms == 2000
    q = sent.of("ATTITUDE_QUATERNION")[-1]
    assert (q.q1, q.q2, q.q3, q.q4) == pytest.approx((w, x, y, z), abs=1e-6)
    pos = sent.of("LOCAL_POSITION_NED")[-1]
    assert (pos.x, pos.y, pos.z, pos.vx) == pytest.approx((3.0, -4.0, -12.5, 0.5))
    glob = sent.of("GLOBAL_POSITION_INT")[-1]
    assert glob.relative_alt == 2500  # 2.5 m above home [mm]
    assert (glob.vx, glob.vy, glob.vz) == (50, -25, 12)  # [cm/s]
    assert glob.hdg == round(math.degrees(1.2) * 100)
    home = sent.of("HOME_POSITION")[0]
    assert (home.x, home.y, home.z) == (0.0, 0.0, -10.0)
    first = sent.of("GLOBAL_POSITION_INT")[0]
    assert (first.lat, first.lon, first.alt) == (home.latitude, home.longitude, home.altitude)
    # 3 m north and 4 m west of home: the latitude grows, the longitude shrinks
    assert glob.lat > home.latitude and glob.lon < home.longitude
    assert glob.alt - home.altitude == 2500
    state = sent.of("EXTENDED_SYS_STATE")[-1]
    assert state.landed_state == M.MAV_LANDED_STATE_IN_AIR
    battery = sent.of("BATTERY_STATUS")[0]
    assert battery.voltages[0] == 65535 and battery.battery_remaining == -1  # none simulated


def test_message_intervals_change_on_request_and_go_back_to_the_default():
    sent = Sent()
    tel = Telemetry(sent.mav, sent, MODES)
    attitude = M.MAVLINK_MSG_ID_ATTITUDE

    def count(seconds: float, start_s: float) -> int:
        before = len(sent.of("ATTITUDE"))
        _fly(tel, seconds, start_us=round(start_s * 1e6))
        return len(sent.of("ATTITUDE")) - before

    assert tel.handle(_request(M.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, 20_000), True)
    assert sent.of("COMMAND_ACK")[-1].result == M.MAV_RESULT_ACCEPTED
    assert count(4.0, 0.0) == pytest.approx(200, abs=1)  # 50 Hz
    tel.handle(_request(M.MAV_CMD_GET_MESSAGE_INTERVAL, attitude), True)
    assert sent.of("MESSAGE_INTERVAL")[-1].interval_us == 20_000
    tel.handle(_request(M.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, -1), True)
    assert count(2.0, 4.0) == 0  # off
    tel.handle(_request(M.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, 0), True)
    assert count(4.0, 6.0) == pytest.approx(4 * DEFAULT_RATES_HZ[attitude], abs=1)
    # a message this vehicle does not stream
    tel.handle(_request(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_RAW_IMU, 1e4), True)
    assert sent.of("COMMAND_ACK")[-1].result == M.MAV_RESULT_UNSUPPORTED


def test_requests_are_answered_as_a_small_autopilot_answers_them():
    sent = Sent()
    tel = Telemetry(sent.mav, sent, MODES, vehicle_uid=42)
    tel.handle(_request(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION), True)
    assert sent.of("COMMAND_ACK")[-1].result == M.MAV_RESULT_TEMPORARILY_REJECTED  # no fix yet
    tel.update(_view(0))
    sent.clear()
    tel.handle(_request(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION), True)
    version = sent.of("AUTOPILOT_VERSION")[0]
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and version.uid == 42
    tel.handle(_request(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1), True)
    assert len(sent.of("AUTOPILOT_VERSION")) == 2
    tel.handle(_request(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0), True)
    modes = sent.of("AVAILABLE_MODES")
    assert [(m.mode_index, m.number_modes, m.mode_name, m.custom_mode) for m in modes] == [
        (1, 3, "ANDI", 1),
        (2, 3, "INDI", 2),
        (3, 3, "LL-INDI", 3),
    ]
    tel.handle(_request(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 4), True)
    assert sent.of("COMMAND_ACK")[-1].result == M.MAV_RESULT_DENIED
    # the mission protocol: no mission, of any type; an upload is refused
    gcs = M.MAVLink(None, *GCS)
    for kind in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE):
        assert tel.handle(_decoded(gcs.mission_request_list_encode(1, 1, kind)), True)
        count = sent.of("MISSION_COUNT")[-1]
        assert (count.count, count.mission_type, count.target_system) == (0, kind, 255)
    tel.handle(_decoded(gcs.mission_count_encode(1, 1, 3, 0)), True)
    assert sent.of("MISSION_ACK")[-1].type == M.MAV_MISSION_UNSUPPORTED
    # MAVLink FTP: a NAK at once, the request's sequence number plus one
    request = bytearray(251)
    request[0:2], request[3] = (7).to_bytes(2, "little"), 4  # OpenFileRO
    tel.handle(_decoded(gcs.file_transfer_protocol_encode(0, 1, 1, list(request))), True)
    nak = bytes(sent.of("FILE_TRANSFER_PROTOCOL")[-1].payload)
    assert (int.from_bytes(nak[0:2], "little"), nak[3], nak[5]) == (8, 129, 4)
    # another component's business is not answered
    assert not tel.handle(_request(M.MAV_CMD_REQUEST_MESSAGE, 148, target=(1, 2)), False)
    # a mode change is told at once, and the stream of it goes on
    sent.clear()
    tel.update(_view(1000, mode=2))
    assert [m.custom_mode for m in sent.of("CURRENT_MODE")] == [2]


def test_the_flight_controller_answers_what_it_does_not_do_as_unsupported():
    bridge, fc_link = link_pair()
    fc = FlightControllerServer(fc_link, default_airframe())
    for command in (M.MAV_CMD_REQUEST_PROTOCOL_VERSION, M.MAV_CMD_NAV_TAKEOFF):
        bridge.send(bridge.mav.command_long_encode(1, 1, command, 0, 1, 0, 0, 0, 0, 0, 0))
    for m in fc_link.poll(0.5):
        fc.handle(m)
    acks = {m.command: m.result for m in bridge.poll(0.5) if m.get_type() == "COMMAND_ACK"}
    assert acks == {
        M.MAV_CMD_REQUEST_PROTOCOL_VERSION: M.MAV_RESULT_UNSUPPORTED,
        M.MAV_CMD_NAV_TAKEOFF: M.MAV_RESULT_UNSUPPORTED,
    }


# -- the relay --------------------------------------------------------------------------
class _Collect:
    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, data: bytes) -> None:
        self.data += data


def test_the_relay_numbers_each_sender_afresh_and_keeps_hil_traffic_home():
    fc = M.MAVLink(None, 1, 1)
    fc.signing.secret_key = bytes(range(32))
    fc.signing.sign_outgoing = True
    fc.signing.link_id = 0
    fc.signing.timestamp = 1
    other = M.MAVLink(None, 1, 154)
    rx = M.MAVLink(None, 0, 0)
    rx.robust_parsing = True
    rng = np.random.default_rng(3)
    collect = _Collect()
    relay = GroundStationRelay(collect)
    kept = []
    for k in range(300):
        sender = fc if k % 3 else other
        if k % 5 == 0:
            msg = sender.hil_actuator_controls_encode(k, [0.0] * 16, 0, 0)
        elif k % 7 == 0:
            msg = sender.named_value_int_encode(k, b"VSQP_RACK", k)
        else:
            msg = sender.attitude_encode(k, *rng.normal(size=6))
            kept.append((sender.srcComponent, k))
        frame = bytes(msg.pack(sender))
        sender.seq = (sender.seq + 1 + int(rng.integers(0, 3))) % 256  # gaps: HIL frames
        relay.forward(rx.decode(bytearray(frame)) if sender is other else _parse(frame))
    ground = M.MAVLink(None, 255, 190)
    got = ground.parse_buffer(bytes(collect.data)) or []
    assert [(m.get_srcComponent(), m.time_boot_ms) for m in got] == kept
    assert {m.get_type() for m in got} == {"ATTITUDE"}
    by_sender = defaultdict(list)
    for m in got:
        by_sender[m.get_srcComponent()].append(m.get_seq())
        assert not m.get_signed()
    for seqs in by_sender.values():
        assert seqs == [i % 256 for i in range(len(seqs))]


def _parse(frame: bytes):
    rx = M.MAVLink(None, 0, 0)
    rx.signing.secret_key = bytes(range(32))
    rx.signing.sign_outgoing = False
    return rx.decode(bytearray(frame))


def test_renumbered_frames_pass_another_parsers_checksum():
    mav = M.MAVLink(None, 3, 4)
    for msg in (mav.heartbeat_encode(2, 0, 0, 0, 0), mav.sys_status_encode(*[1] * 13)):
        frame = renumbered(bytes(msg.pack(mav)), 200)
        back = M.MAVLink(None, 0, 0).decode(bytearray(frame))
        assert back.get_seq() == 200 and back.get_type() == msg.get_type()


# -- through the bridge -----------------------------------------------------------------
def test_a_ground_station_on_the_bridge_sees_the_flight_controllers_telemetry(tmp_path):
    port, gcs_port = free_udp_port(), free_udp_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(0.2)
    got: list = []
    stop = threading.Event()
    parser = M.MAVLink(None, 255, 190)

    def listen() -> None:
        while not stop.is_set():
            try:
                data, _ = gcs.recvfrom(65536)
            except TimeoutError:
                continue
            got.extend(parser.parse_buffer(data) or [])

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    af = default_airframe()
    seq = Timeline("short-yaw", 4.0, (Step("r_dot", 0.5, 1.0, 1.0),))
    configs = {ControllerKind.ANDI: ControllerConfig(LawConfig(kind=ControllerKind.ANDI))}
    log = tmp_path / "g.mcap"
    session = Session(af, default_airframe_text(), seq, configs, log)
    options = HilOptions(f"udpout:127.0.0.1:{port}", gcs=f"udpout:127.0.0.1:{gcs_port}")
    try:
        with fc_process(f"udpin:127.0.0.1:{port}"):
            result = run_hil(session, options)
    finally:
        stop.set()
        thread.join()
        gcs.close()
    assert result.error is None
    names = Counter(m.get_type() for m in got)
    for mid in DEFAULT_RATES_HZ:
        assert M.mavlink_map[mid].msgname in names, names
    # HIL traffic stays on the HIL link
    assert not any(n.startswith("HIL_") for n in names)
    assert all(m.name != "VSQP_RACK" for m in got if m.get_type() == "NAMED_VALUE_INT")
    # no frame lost between the bridge and the ground station, and none counted lost
    seqs = [m.get_seq() for m in got if m.get_srcComponent() == 1]
    assert seqs == [(seqs[0] + i) % 256 for i in range(len(seqs))]
    # the attitude is the one the bridge gave the flight controller at that millisecond
    rx = M.MAVLink(None, 0, 0)
    given = {}
    sent_fixes: set[tuple[int, int, int]] = set()
    for data in read_frames(log)["to_fc"]:
        for m in rx.parse_buffer(data) or []:
            if m.get_type() == "ATTITUDE_QUATERNION":
                given[m.time_boot_ms] = (m.q1, m.q2, m.q3, m.q4)
            elif m.get_type() == "HIL_GPS":
                sent_fixes.add((m.lat, m.lon, m.alt))
    attitudes = [m for m in got if m.get_type() == "ATTITUDE"]
    assert len(attitudes) > 30
    for att in attitudes:
        w, x, y, z = given[att.time_boot_ms]
        ref = Rotation.from_quat([x, y, z, w]).as_euler("ZYX")
        assert np.degrees([att.yaw, att.pitch, att.roll] - ref) == pytest.approx([0, 0, 0], abs=0.5)
    fix = [m for m in got if m.get_type() == "GPS_RAW_INT"][-1]
    assert fix.fix_type == 3 and fix.satellites_visible == 12
    mode = [m for m in got if m.get_type() == "CURRENT_MODE"][-1]
    assert mode.custom_mode == 1  # ANDI
    # the fix it reports is one it was sent
    assert (fix.lat, fix.lon, fix.alt) in sent_fixes


# -- real ground stations ---------------------------------------------------------------


def _bridge(tmp_path, fc_port: int, gcs_url: str) -> subprocess.Popen:
    """``vsqp-link hil`` in real time to the flight controller on ``fc_port`` (or the
    loopback for 0), its ground station on ``gcs_url``; a hover it is always stopped in."""
    plan = tmp_path / "hover.toml"
    plan.write_text(LONG_HOVER)
    port = ["--port", f"udpout:127.0.0.1:{fc_port}"] if fc_port else []
    cmd = [sys.executable, "-m", "vsqp_link", "hil", "--sequence", str(plan), "-c", "andi"]
    cmd += [*port, "--gcs", gcs_url, "--realtime", "--out", str(tmp_path / "run.mcap")]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(proc: subprocess.Popen) -> str:
    """Ctrl-C, as a user ends it; what it said."""
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err


def _given_attitudes(log) -> dict[int, tuple[float, float, float, float]]:
    rx = M.MAVLink(None, 0, 0)
    given = {}
    for data in read_frames(log)["to_fc"]:
        for m in rx.parse_buffer(data) or []:
            if m.get_type() == "ATTITUDE_QUATERNION":
                given[m.time_boot_ms] = (m.q1, m.q2, m.q3, m.q4)
    return given


@pytest.mark.interop
@pytest.mark.realtime
def test_mavsdk_reads_the_flight_controller_through_the_bridge(tmp_path):
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python is not installed")
    from mavsdk.plugins.telemetry import Telemetry as MavsdkTelemetry

    port, gcs_port = free_udp_port(), free_udp_port()
    wanted = ["attitude_euler", "position", "gps_info", "battery", "landed_state", "home"]
    wanted += ["health", "flight_mode", "armed", "velocity_ned"]
    got: dict[str, list] = defaultdict(list)
    system = mavsdk.Mavsdk(
        mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    )
    system.add_any_connection(f"udpin://127.0.0.1:{gcs_port}")
    with fc_process(f"udpin:127.0.0.1:{port}", idle_exit=30.0):
        bridge = _bridge(tmp_path, port, f"udpout:127.0.0.1:{gcs_port}")
        telemetry = vehicle = None
        try:
            vehicle = system.first_autopilot(120.0)
            assert vehicle is not None, "MAVSDK found no autopilot"
            telemetry = MavsdkTelemetry(vehicle)
            for name in wanted:
                getattr(telemetry, f"subscribe_{name}")(
                    lambda value, *_, name=name: got[name].append(value)
                )

            def healthy() -> bool:
                h = got["health"][-1] if got["health"] else None
                flags = ("gyrometer_calibration", "global_position", "home_position")
                return (
                    h is not None and h.is_armable and all(getattr(h, f"is_{f}_ok") for f in flags)
                )

            deadline = time.monotonic() + 120.0
            while time.monotonic() < deadline and (
                len(got["attitude_euler"]) < 20 or any(not got[n] for n in wanted) or not healthy()
            ):
                assert bridge.poll() is None, bridge.stderr.read()
                time.sleep(0.1)
            got = defaultdict(list, {n: list(v) for n, v in got.items()})  # while it flies
        finally:
            err = _stop(bridge)
            if telemetry is not None:
                telemetry.destroy()  # what MAVSDK handed out goes before MAVSDK itself
            del vehicle
            system.destroy()
    assert bridge.returncode == 130 and "interrupted" in err, err
    assert all(got[n] for n in wanted), {n: len(got[n]) for n in wanted}
    given = _given_attitudes(tmp_path / "run.mcap")
    compared = 0
    for att in got["attitude_euler"]:
        q = given.get(att.timestamp_us // 1000)
        if q is None:
            continue
        w, x, y, z = q
        yaw, pitch, roll = np.degrees(Rotation.from_quat([x, y, z, w]).as_euler("ZYX"))
        assert abs(att.roll_deg - roll) < 0.5 and abs(att.pitch_deg - pitch) < 0.5
        assert abs((att.yaw_deg - yaw + 180) % 360 - 180) < 0.5
        compared += 1
    assert compared >= 10
    assert got["armed"][-1] is True
    home, position = got["home"][-1], got["position"][-1]
    assert abs(position.latitude_deg - home.latitude_deg) < 1e-5  # a hover over home
    assert got["gps_info"][-1].num_satellites == 12
    assert str(got["landed_state"][-1]).endswith("IN_AIR") or got["landed_state"][-1] == 2
    health = got["health"][-1]
    assert health.is_gyrometer_calibration_ok and health.is_global_position_ok
    assert health.is_home_position_ok and health.is_armable
    # MAVSDK names the modes of PX4 and ArduPilot only: ours is "unknown" to it, not
    # taken for one of theirs (docs/protocol.md, "A ground station's view")
    assert int(got["flight_mode"][-1]) == 0


@pytest.mark.interop
@pytest.mark.realtime
def test_mavproxy_counts_no_loss_finds_no_mission_and_reads_the_parameters(tmp_path):
    pytest.importorskip("MAVProxy", reason="MAVProxy is not installed")
    port, gcs_port = free_udp_port(), free_udp_port()
    cmd = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{gcs_port}"]
    cmd += ["--nowait", f"--state-basedir={tmp_path / 'mavproxy'}"]
    # pymavlink names a custom mode by vehicle type, from ArduPilot's tables unless its
    # user's map says otherwise (docs/ground-station.md): the map of this vehicle's laws
    home = tmp_path / "home"
    (home / ".pymavlink").mkdir(parents=True)
    names = {str(m.custom_mode): m.name for m in MODES}
    (home / ".pymavlink" / "custom_mode_map.json").write_text(
        json.dumps({str(M.MAV_TYPE_QUADROTOR): names})
    )
    proxy = subprocess.Popen(
        cmd,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "HOME": str(home)},
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proxy.stdout), daemon=True)
    reader.start()

    def wait_for(pattern: str, timeout: float = 120.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(lines):
                found = re.search(pattern, line)
                if found:
                    return found
            assert proxy.poll() is None, "".join(lines)
            time.sleep(0.1)
        raise AssertionError(f"MAVProxy never said {pattern!r}: {''.join(lines)}")

    def say(command: str) -> None:
        assert proxy.stdin is not None
        proxy.stdin.write(command + "\n")
        proxy.stdin.flush()

    try:
        with fc_process(f"udpin:127.0.0.1:{port}", idle_exit=30.0):
            bridge = _bridge(tmp_path, port, f"udpout:127.0.0.1:{gcs_port}")
            try:
                wait_for(r"online system 1")
                wait_for(r"Mode ANDI")  # the law flown, named
                wait_for(r"Received 6 parameters")  # by the parameter protocol (no FTP)
                say("wp list")
                wait_for(r"Requesting 0 waypoints")
                say("link")
                link = wait_for(r"link 1 OK \((\d+) packets.*?(\d+) lost, ([\d.]+)% loss")
            finally:
                err = _stop(bridge)
    finally:
        if proxy.poll() is None:
            say("exit")
            try:
                proxy.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proxy.kill()
                proxy.wait()
    assert bridge.returncode == 130 and "interrupted" in err, err  # Ctrl-C, as a user stops it
    assert int(link.group(1)) > 50 and int(link.group(2)) == 0, link.group(0)
    assert not any("FTP" in line for line in lines), "".join(lines)


@pytest.mark.realtime
def test_the_loopback_is_served_to_a_ground_station_that_may_look_but_not_fly(tmp_path):
    from vsqp_link.hil.link import open_link

    gcs_port = free_udp_port()
    station = open_link(f"udpin:127.0.0.1:{gcs_port}")
    bridge = _bridge(tmp_path, 0, f"udpout:127.0.0.1:{gcs_port}")
    got: list = []

    def until(what, timeout: float = 120.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            assert bridge.poll() is None, bridge.stderr.read()
            for m in station.poll(0.1):
                got.append(m)
                if what(m):
                    return m
        raise AssertionError(f"no answer in {timeout} s: {Counter(m.get_type() for m in got)}")

    try:
        until(lambda m: m.get_type() == "HEARTBEAT")
        mav = station.mav
        station.send(mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, *[0] * 7))
        ack = until(lambda m: m.get_type() == "COMMAND_ACK")
        assert (ack.command, ack.result) == (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_DENIED)
        request = (M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        station.send(mav.command_long_encode(1, 1, *request, *[0] * 6))
        until(lambda m: m.get_type() == "AUTOPILOT_VERSION")
        station.send(mav.param_request_list_encode(1, 1))
        until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == m.param_count - 1)
        station.send(mav.param_set_encode(1, 1, b"VSQP_LAW", 2.0, M.MAV_PARAM_TYPE_REAL32))
        kept = until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "VSQP_LAW")
        assert kept.param_value == 1.0  # the run's law holds
        until(lambda m: m.get_type() == "GPS_RAW_INT" and m.fix_type == 3)
        mode = until(lambda m: m.get_type() == "CURRENT_MODE")
        assert mode.custom_mode == 1  # ANDI
    finally:
        err = _stop(bridge)
        station.close()
    assert bridge.returncode == 130 and "interrupted" in err, err


def test_a_view_that_cannot_be_encoded_is_not_sent_and_nothing_dies():
    sent = Sent()
    tel = Telemetry(sent.mav, sent, MODES)
    nan = float("nan")
    tel.update(_view(0, q=(nan, 0.0, 0.0, 0.0), pos=(nan, 0.0, -10.0)))
    assert tel.unsent > 0 and "GLOBAL_POSITION_INT" not in {m.get_type() for m in sent}
    _fly(tel, 2.0, start_us=1_000_000)  # finite again: home is taken, all goes out
    assert {m.get_type() for m in sent} >= {"GLOBAL_POSITION_INT", "HOME_POSITION"}


def test_a_request_with_non_finite_parameters_is_denied():
    sent = Sent()
    tel = Telemetry(sent.mav, sent, MODES)
    tel.update(_view(0))
    nan = float("nan")
    for command in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_SET_MESSAGE_INTERVAL):
        assert tel.handle(_request(command, nan, nan), True)
        assert sent.of("COMMAND_ACK")[-1].result == M.MAV_RESULT_DENIED


def test_a_ground_station_gone_costs_the_run_nothing_and_is_said_once():
    from vsqp_link.errors import LinkError

    class Gone:
        def write(self, data: bytes) -> None:
            raise LinkError("cannot send on udpout:127.0.0.1:14550: Connection refused")

    said: list[str] = []
    relay = GroundStationRelay(Gone(), said.append)
    mav = M.MAVLink(None, 1, 1)
    for k in range(5):
        relay.forward(_decoded(mav.attitude_encode(k, 0, 0, 0, 0, 0, 0)))
    assert relay.unsent == 5 and relay.forwarded == 0
    assert len(said) == 1 and "the ground station is gone" in said[0]


def test_without_a_ground_station_the_flight_controllers_telemetry_is_turned_off(tmp_path):
    port = free_udp_port()
    af = default_airframe()
    seq = Timeline("short-yaw", 2.0, (Step("r_dot", 0.5, 1.0, 1.0),))
    configs = {ControllerKind.ANDI: ControllerConfig(LawConfig(kind=ControllerKind.ANDI))}
    log = tmp_path / "quiet.mcap"
    session = Session(af, default_airframe_text(), seq, configs, log)
    with fc_process(f"udpin:127.0.0.1:{port}"):
        result = run_hil(session, HilOptions(f"udpout:127.0.0.1:{port}"))
    assert result.error is None
    rx = M.MAVLink(None, 0, 0)
    heard = [m for d in read_frames(log)["from_fc"] for m in rx.parse_buffer(d) or []]
    got = Counter(m.get_type() for m in heard)
    # every tick answered; on a loaded host a slow answer makes the bridge send its tick
    # again, and the flight controller answers the repeat too (at most one per resend)
    answered = [m.time_usec for m in heard if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len(set(answered)) == 1000
    assert len(answered) - 1000 <= result.counters.resent
    streamed = {M.mavlink_map[mid].msgname for mid in DEFAULT_RATES_HZ}
    assert not streamed & set(got), got  # asked off (SET_MESSAGE_INTERVAL -1), and off
