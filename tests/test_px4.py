"""The bridge as PX4's simulator, against stand-ins written from PX4 v1.16's source
(``tests/px4_peer.py``: SITL's simulator link over TCP, HITL over a serial cable)."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hil_peer import PtyCable, free_tcp_port, link_pair
from px4_peer import Px4HitlPeer, Px4SitlPeer

from vsqp_link.airframe import GRAVITY_M_S2, default_airframe
from vsqp_link.cli import main
from vsqp_link.hil.mavlink_fc import HilSettings, MavlinkFlightController
from vsqp_link.hil.protocol import mavlink
from vsqp_link.logs.reader import read_topic
from vsqp_link.plant import Plant, PlantConfig
from vsqp_link.plant.sensors import MAG_NED_GAUSS

IDLE = [0.1] * 4 + [0.0] * 12
"""Armed controls of the stand-ins: motors at 10 %, far below the thrust of hover."""


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _truth(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[bool]]:
    _, msgs = read_topic(path, "/vsqp/truth")
    pos = np.array([m["position_ned_m"] for m in msgs])
    vel = np.array([m["velocity_ned_m_s"] for m in msgs])
    att = np.array([[m["attitude"][k] for k in "wxyz"] for m in msgs])
    return pos, vel, att, [m["on_ground"] for m in msgs]


@pytest.mark.slow
def test_px4_sitl_lockstep_flies_60_s_over_tcp_with_no_stall(tmp_path, capsys):
    port = free_tcp_port()
    # its rate loop capped at 100 Hz: at 250 Hz it runs on every third gyro sample
    peer = Px4SitlPeer(port, gyro_rate_max_hz=100.0, armed_controls=IDLE, arm_at_s=2.0)
    peer.start()
    log = tmp_path / "px4.mcap"
    try:
        code, out, err = run_cli(
            capsys, "hil", "--port", f"tcpin:127.0.0.1:{port}", "--duration", "60", "--json",
            "--out", str(log),
        )  # fmt: skip
    finally:
        rep = peer.stop()
    assert code == 0, err
    doc = json.loads(out)
    link = doc["link"]
    assert doc["flight_controller"] == "px4" and doc["results"] == []
    # PX4's rules: no time 0, none that fails to increase, no command on this link
    assert rep.zero_time == 0 and rep.non_increasing == 0 and rep.commands_ignored == 0
    assert rep.sensors_accepted == 60 * 250 and not any(rep.stale.values())
    # it answered only when its loop ran; every answer was flown, none waited for in vain
    assert 0.25 < rep.answers / rep.sensors_accepted < 0.5
    assert set(rep.answer_times_us) <= set(rep.sensor_times_us)
    # (an answer that came after a later one was waited for, on a slow or loaded
    # machine, is replaced by the later one: every answer is flown or superseded)
    assert link["answers"] + link["superseded"] == rep.answers and link["unmatched"] == 0
    assert link["failsafes"] == 0 and link["resent"] == 0
    locked_ticks = (rep.sensor_times_us[-1] - link["locked_at_us"]) // 4000 + 1
    # each locked step flew an answer (its own, or a late one of an earlier step) or none
    assert link["answers"] + link["unanswered"] == locked_ticks
    assert link["locked_at_us"] <= 200_000  # the lock within 0.2 s of simulated time
    # HIL_STATE_QUATERNION at the 200 Hz it asked for; HIL_GPS stamped in UTC
    states = np.diff(rep.state_times_us[len(rep.state_times_us) // 10 :])
    assert np.mean(states) == pytest.approx(5000, rel=0.01)
    assert abs(rep.last_gps_time_usec * 1e-6 - time.time()) < 300
    # armed by the first sensor step past 2 s of its clock, flown from its next answer at
    # most one rate-loop run (10 ms) and a sensor step (4 ms) later; at idle, the vehicle
    # sat still on the ground throughout
    assert 58 - 0.014 <= doc["armed_s"] <= 58
    pos, vel, att, on_ground = _truth(log)
    assert np.all(pos == 0) and np.all(vel == 0) and all(on_ground)
    np.testing.assert_array_equal(att, np.tile([1.0, 0.0, 0.0, 0.0], (len(att), 1)))


@pytest.mark.realtime
def test_px4_hitl_real_time_flies_60_s_over_a_serial_cable(tmp_path, capsys):
    cable = PtyCable(baud=921600)
    peer = Px4HitlPeer(cable.b, rate_hz=250.0)  # on its own clock, from the bridge's call
    peer.start()
    log = tmp_path / "hitl.mcap"
    try:
        code, out, err = run_cli(
            capsys, "hil", "--port", cable.a, "--realtime", "--yes", "--duration", "60",
            "--json", "--out", str(log),
        )  # fmt: skip
    finally:
        rep = peer.stop()
        cable.close()
    assert code == 0, err
    link = json.loads(out)["link"]
    assert rep.zero_time == 0 and rep.non_increasing == 0 and not any(rep.stale.values())
    assert rep.sensors_accepted == 60 * 250
    assert link["failsafes"] == 0 and link["failsafe_ticks"] == 0
    # each answer flown or replaced by a newer one before a tick came, but those it sent
    # before the bridge heard its first 1 Hz HEARTBEAT (up to 250: they are not for the
    # run) and a few in flight when the run ended
    assert 0 <= rep.answers - (link["answers"] + link["superseded"]) <= 250 + 5
    # two 250 Hz clocks beat: a tick finds no new answer, one, or two; most find one
    assert link["missing"] < 0.25 * 60 * 250
    _, events = read_topic(log, "/vsqp/events")
    assert any("ready" in e["message"] for e in events)  # what PX4 said is in the log


def test_px4_stayed_disarmed_is_said_not_measured(tmp_path, capsys):
    port = free_tcp_port()
    peer = Px4SitlPeer(port)
    peer.start()
    try:
        code, out, err = run_cli(
            capsys, "hil", "--port", f"tcpin:127.0.0.1:{port}", "--duration", "2",
            "--out", str(tmp_path / "disarmed.mcap"),
        )  # fmt: skip
    finally:
        peer.stop()
    assert code == 0, err
    assert "px4: the flight controller stayed disarmed through the run (2.0 s)" in out
    assert "PX4 link:" in out and "0 failsafes" in out


def test_a_served_run_s_default_log_is_named_after_what_flew(tmp_path, capsys, monkeypatch):
    """Without --sequence and --out, PX4 served as its simulator: the log is named after
    the run its metadata records (px4), not after our laws' default sequence."""
    from mcap.reader import make_reader

    monkeypatch.chdir(tmp_path)
    port = free_tcp_port()
    peer = Px4SitlPeer(port)
    peer.start()
    try:
        code, _, err = run_cli(
            capsys, "hil", "--port", f"tcpin:127.0.0.1:{port}", "--duration", "1"
        )
    finally:
        peer.stop()
    assert code == 0, err
    (log,) = (tmp_path / "logs").iterdir()
    with open(log, "rb") as f:
        run = next(m for m in make_reader(f).iter_metadata() if m.name == "run").metadata
    assert run["sequence"] == "px4"
    assert log.name.startswith(f"{run['sequence']}-") and log.suffix == ".mcap"
    assert "yaw-step" not in log.name


def test_a_sequence_of_steps_is_refused_with_px4_in_one_line(tmp_path, capsys):
    port = free_tcp_port()
    peer = Px4SitlPeer(port)
    peer.start()
    out = tmp_path / "steps.mcap"
    try:
        code, _, err = run_cli(
            capsys, "hil", "--port", f"tcpin:127.0.0.1:{port}", "-s", "yaw-step",
            "--out", str(out),
        )  # fmt: skip
    finally:
        peer.stop()
    assert code == 2 and err.count("\n") == 1 and "PX4 flies its own controllers" in err
    assert not out.exists()


def test_statustext_reaches_the_user_and_the_log():
    bridge_link, fc_link = link_pair()
    warnings: list[str] = []
    events: list[str] = []

    class Log:
        def event(self, time_us: int, message: str, level: int = 2) -> None:
            events.append(message)

    fc = MavlinkFlightController(
        bridge_link, default_airframe(), HilSettings(), Log(), warn=warnings.append
    )  # type: ignore[arg-type]
    said = "Preflight Fail: No valid data from Accel 0"
    fc_link.send(fc_link.mav.statustext_encode(mavlink.MAV_SEVERITY_CRITICAL, said.encode()))
    fc_link.send(fc_link.mav.statustext_encode(mavlink.MAV_SEVERITY_INFO, b"[ekf2] aligned"))
    deadline = time.monotonic() + 2
    while len(events) < 2 and time.monotonic() < deadline:
        fc._receive(0.05)
    assert warnings == [f"flight controller: {said}"]  # only from "notice" up
    assert events == [f"flight controller: {said}", "flight controller: [ekf2] aligned"]


def test_the_field_at_home_is_the_world_magnetic_model_px4_uses():
    # PX4 v1.16 (WMM-2020 at 2024.4, its 10-degree table interpolated at 51.9906 N,
    # 4.3768 E): declination 2.25 deg, inclination 66.96 deg, 0.4935 gauss
    north, east, down = MAG_NED_GAUSS
    assert math.degrees(math.atan2(east, north)) == pytest.approx(2.25, abs=0.05)
    assert math.degrees(math.atan2(down, math.hypot(north, east))) == pytest.approx(66.96, abs=0.05)
    assert np.linalg.norm(MAG_NED_GAUSS) == pytest.approx(0.4935, rel=0.005)


def test_at_rest_the_accelerometer_reads_gravity_up():
    """The ground holds the vehicle: the specific force is -g along body z."""
    plant = Plant(default_airframe(), PlantConfig(initial_altitude_m=0.0))
    state = plant.initial_state()
    f = plant.truth(state).specific_force_m_s2[0]
    np.testing.assert_allclose(f, [0.0, 0.0, -GRAVITY_M_S2])


def test_a_px4_that_never_answers_is_described_not_taken_for_absent(tmp_path, capsys):
    """Heard (a PX4 HEARTBEAT and a STATUSTEXT) but silent: the error says what it is."""
    import socket

    port = free_tcp_port()
    said = "Preflight Fail: No valid data from Accel 0"

    def silent_px4() -> None:
        mav = mavlink.MAVLink(None, 1, 1)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                sock = socket.create_connection(("127.0.0.1", port), timeout=1)
                break
            except OSError:
                time.sleep(0.01)
        else:
            return
        with sock:
            sock.sendall(mav.heartbeat_encode(0, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(mav))
            sock.sendall(mav.statustext_encode(2, said.encode()).pack(mav))
            sock.settimeout(0.2)
            end = time.monotonic() + 5
            while time.monotonic() < end:  # reads the steps, answers none
                try:
                    if not sock.recv(65536):
                        return
                except OSError:
                    pass

    thread = threading.Thread(target=silent_px4, daemon=True)
    thread.start()
    code, _, err = run_cli(
        capsys, "hil", "--port", f"tcpin:127.0.0.1:{port}", "--connect-timeout", "1",
        "--out", str(tmp_path / "silent.mcap"),
    )  # fmt: skip
    thread.join(timeout=10)
    last = err.splitlines()[-1]
    assert code == 2 and "sent no HIL_ACTUATOR_CONTROLS" in last
    assert "autopilot PX4, disarmed" in last and said in last
    assert f"flight controller: {said}" in err  # and it reached the user as it came
