"""A peer that lies: every value from the link is checked before it is used
(``hil/protocol.py`` ``frame_problem``); ``vsqp-link fc`` drops a bad or stale frame,
counts it, and flies on its last good inputs, never poisoned by one frame."""

from __future__ import annotations

import json
import math
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import LONG_HOVER, wait_for_messages
from hil_peer import PtyCable, fc_process, free_tcp_port, free_udp_port, link_pair
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vsqp_link.airframe import default_airframe
from vsqp_link.control import ControllerKind
from vsqp_link.hil.fc_server import FlightControllerServer
from vsqp_link.hil.protocol import REFERENCE_NAME, law_mode, mavlink
from vsqp_link.logs.integrity import check
from vsqp_link.logs.reader import read_topic

M = mavlink
INTEROP = Path(__file__).parent / "interop"
FOXGLOVE = shutil.which("node") is not None and (INTEROP / "node_modules" / "@mcap").is_dir()
HOSTILE = [math.nan, math.inf, -math.inf, 1e30, -1e30]


class Peer:
    """The bridge's end of a link to an in-process ``FlightControllerServer``."""

    def __init__(self) -> None:
        self.bridge, fc_link = link_pair()
        self.warnings: list[str] = []
        self.fc = FlightControllerServer(fc_link, default_airframe(), warn=self.warnings.append)
        self.mav = self.bridge.mav
        self.t_us = 0
        self.answers: list = []
        self.send(self.command(M.MAV_CMD_DO_SET_MODE, 1, law_mode(ControllerKind.ANDI)))
        self.send(self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))

    def command(self, command: int, *params: float):
        p = [*params, *[0.0] * (7 - len(params))]
        return self.mav.command_long_encode(1, 1, command, 0, *p)

    def send(self, *msgs) -> list:
        """Frames to the flight controller, handled there; its replies."""
        for m in msgs:
            self.bridge.send(m)
        for m in self.fc.link.poll(0.2):
            self.fc.handle(m)
        got = self.bridge.poll(0.2)
        self.answers += [m for m in got if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        return got

    def tick_frames(self, **bad):
        """One tick's state and sensor packet (hover at 10 m), fields replaced by ``bad``."""
        self.t_us += 2000
        ms = self.t_us // 1000
        q = self.mav.attitude_quaternion_encode(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        pos = self.mav.local_position_ned_encode(ms, 0.0, 0.0, -10.0, 0.0, 0.0, 0.0)
        sensor = self.mav.hil_sensor_encode(
            self.t_us,
            0.0,
            0.0,
            -9.81,
            0.0,
            0.0,
            0.0,
            0.2,
            0.0,
            0.4,
            1012.0,
            0.0,
            10.0,
            20.0,
            0x1FFF,
            0,
        )
        for m in (q, pos, sensor):
            for field, value in bad.get(m.get_type(), {}).items():
                if isinstance(getattr(m, field), list):
                    getattr(m, field)[0] = value
                else:
                    setattr(m, field, value)
        return [q, pos, sensor]

    def tick(self, **bad) -> None:
        self.send(*self.tick_frames(**bad))

    def reference(self, t_us: int, values, mask: float = 1.0):
        data = [*values, mask, *[0.0] * 6, *[0.0] * 47]
        return self.mav.debug_float_array_encode(t_us, REFERENCE_NAME.encode(), 1, data)


def _finite(answers) -> bool:
    return all(math.isfinite(c) for a in answers for c in a.controls)


def test_one_bad_frame_of_each_kind_is_dropped_and_the_flight_controller_flies_on():
    peer = Peer()
    for _ in range(5):
        peer.tick()
    good = len(peer.answers)
    assert good == 5 and _finite(peer.answers)
    cases = [
        {"HIL_SENSOR": {"xacc": math.nan}},
        {"HIL_SENSOR": {"zgyro": math.inf}},
        {"HIL_SENSOR": {"abs_pressure": -1e30}},
        {"ATTITUDE_QUATERNION": {"q1": math.nan}},
        {"ATTITUDE_QUATERNION": {"q2": 3.0}},  # not a unit quaternion
        {"LOCAL_POSITION_NED": {"z": math.inf}},
        {"LOCAL_POSITION_NED": {"vx": 1e30}},
    ]
    for bad in cases:
        peer.tick(**bad)
    for value in HOSTILE:
        peer.send(peer.reference(peer.t_us, [value, 0.0, 0.0, 0.0]))
        peer.send(peer.reference(peer.t_us, [0.0, 0.0, 0.0, 0.0], mask=value))
        peer.send(peer.command(M.MAV_CMD_DO_SET_MODE, 1, value))
    for _ in range(20):
        peer.tick()
    assert _finite(peer.answers)
    # a tick whose sensor packet was bad is not answered; one whose state was bad is
    # not either (no state of its tick); the rest are
    assert len(peer.answers) == good + 20
    dropped = peer.fc.dropped
    assert dropped["HIL_SENSOR"] == 3 and dropped["ATTITUDE_QUATERNION"] == 2
    assert dropped["LOCAL_POSITION_NED"] == 2
    assert dropped["DEBUG_FLOAT_ARRAY"] == 2 * len(HOSTILE)
    assert dropped["COMMAND_LONG"] == len(HOSTILE)
    # each kind said once
    assert len([w for w in peer.warnings if w.startswith("dropped a bad HIL_SENSOR")]) == 1
    assert peer.fc.params.kind == ControllerKind.ANDI  # no mode taken from a NaN


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(["HIL_SENSOR", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"]),
    index=st.integers(0, 12),
    value=st.sampled_from(HOSTILE),
)
def test_any_float_field_of_any_frame_the_fc_reads_can_be_hostile(kind, index, value):
    peer = Peer()
    peer.tick()
    frames = peer.tick_frames()
    msg = next(m for m in frames if m.get_type() == kind)
    lengths = dict(zip(msg.ordered_fieldnames, msg.array_lengths, strict=True))
    floats = [
        f
        for f, t in zip(msg.fieldnames, msg.fieldtypes, strict=True)
        if t == "float" and not lengths.get(f)
    ]
    field = floats[index % len(floats)]
    peer.send(*peer.tick_frames(**{kind: {field: value}}))
    for _ in range(3):
        peer.tick()
    assert _finite(peer.answers) and len(peer.answers) >= 4
    # out of range or not finite: dropped, or harmless where the field is not read
    assert sum(peer.fc.dropped.values()) <= 1


def test_a_late_copy_of_an_older_reference_does_not_take_the_place_of_the_newer():
    peer = Peer()
    old = peer.reference(2000, [0.0, 0.0, 0.0, 1.0])
    new = peer.reference(4000, [0.0, 0.0, 0.0, 2.0])
    acks = [m for m in peer.send(old, new) if m.get_type() == "NAMED_VALUE_INT"]
    assert len(acks) == 2
    late = [m for m in peer.send(old) if m.get_type() == "NAMED_VALUE_INT"]
    assert late == []  # not acknowledged: it is not held
    assert peer.fc.reference.values[3] == 2.0 and peer.fc.stale["DEBUG_FLOAT_ARRAY"] == 1
    # the same reference again is acknowledged again (a lost acknowledgement)
    assert [m.get_type() for m in peer.send(new)] == ["NAMED_VALUE_INT"]


def test_a_parameter_the_laws_cannot_take_is_refused_with_the_old_value_echoed():
    peer = Peer()
    got = peer.send(peer.mav.param_set_encode(1, 1, b"VSQP_CUTOFF", 300.0, 9))
    error = next(m for m in got if m.get_type() == "PARAM_ERROR")
    assert error.error == M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
    value = next(m for m in got if m.get_type() == "PARAM_VALUE")
    assert value.param_value == pytest.approx(20.0)  # kept
    for _ in range(3):
        peer.tick()
    assert len(peer.answers) == 3 and _finite(peer.answers)  # the laws still build
    got = peer.send(peer.mav.param_set_encode(1, 1, b"VSQP_CUTOFF", math.nan, 9))
    assert not [m for m in got if m.get_type() == "PARAM_VALUE"]  # dropped: not finite
    assert np.isclose(peer.fc.params.values["VSQP_CUTOFF"], 20.0)


# -- a flight controller that goes away -------------------------------------------------


@pytest.mark.realtime
@pytest.mark.parametrize("transport", ["udp", "tcp", "pty"])
def test_a_flight_controller_that_dies_mid_run_ends_it_with_what_was_flown(tmp_path, transport):
    plan = tmp_path / "hover.toml"
    plan.write_text(LONG_HOVER)
    log = tmp_path / "run.mcap"
    cable = None
    if transport == "udp":
        port = free_udp_port()
        fc_url, bridge_url = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    elif transport == "tcp":
        port = free_tcp_port()
        fc_url, bridge_url = f"tcp:127.0.0.1:{port}", f"tcpin:127.0.0.1:{port}"
    else:
        cable = PtyCable()
        fc_url, bridge_url = cable.a, cable.b
    cmd = [sys.executable, "-m", "vsqp_link", "hil", "--sequence", str(plan), "-c", "andi"]
    cmd += ["--port", bridge_url, "--realtime", "--json", "--out", str(log), "--yes"]
    bridge = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with fc_process(fc_url, idle_exit=60.0) as fc:
            wait_for_messages(log, bridge, 2000)
            fc.kill()  # mid-flight, as a crash does
            fc.wait()
            if cable is not None:
                cable.close()  # and the device with it (an unplugged cable)
            out, err = bridge.communicate(timeout=120)
    finally:
        if bridge.poll() is None:
            bridge.kill()
            bridge.communicate()
        if cable is not None:
            cable.close()
    assert bridge.returncode == 4, err
    lines = [line for line in err.splitlines() if line.startswith("vsqp-link: error:")]
    assert len(lines) == 1 and ("went silent" in lines[0] or "went away" in lines[0]), err
    assert "Traceback" not in err
    doc = json.loads(out)
    (run,) = doc["runs"]
    assert run["ended"] == "lost" and doc["lost"] in lines[0]
    report = check(log)
    assert report.valid, report.problems
    if FOXGLOVE:  # Foxglove's own reader finds it whole, CRCs checked
        subprocess.run(
            ["node", str(INTEROP / "read_mcap.mjs"), str(log)], check=True, capture_output=True
        )
    # the armed time it reports is the armed time the log's ticks show
    _, ticks = read_topic(log, "/vsqp/tick")
    armed = sum(1 for t in ticks if t["armed"]) / default_airframe().control_rate_hz
    assert run["armed_s"] == pytest.approx(armed, abs=0.1)
    assert doc["armed_s"] == pytest.approx(armed, abs=0.1) and armed > 0  # it flew, armed


@pytest.mark.realtime
def test_ctrl_c_at_any_moment_of_the_first_second_ends_in_130(tmp_path):
    log = str(tmp_path / "ctrl-c.mcap")
    rng = np.random.default_rng(20)
    # from the first line of vsqp-link's own code on: the moments count from when the
    # interpreter says it has imported vsqp-link's entry (-X importtime, on stderr), not
    # from the process's start, which a loaded machine makes as long as it likes
    moments = np.sort(rng.uniform(0.0, 0.9, size=20))
    for moment in moments:
        proc = subprocess.Popen(
            [sys.executable, "-X", "importtime", "-m", "vsqp_link", "hil", "-s", "hover"]
            + ["--realtime", "--out", log],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert proc.stderr is not None
        for line in proc.stderr:
            if line.rstrip().endswith("vsqp_link._entry"):
                break
        time.sleep(moment)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, (moment, proc.returncode, err[-2000:])
        assert "Traceback" not in err, (moment, err[-2000:])


# -- plans and airframes checked in full before anything connects ------------------------
def _airframe_with(text: str, tmp_path):
    from vsqp_link.airframe import default_airframe_text

    path = tmp_path / "af.toml"
    path.write_text(default_airframe_text() + text)
    return path


def _many_motors(n: int) -> str:
    # motors with no channel, around a ring: their index is their channel
    out = []
    for i in range(n):
        a = 2 * math.pi * i / n
        out.append(
            f"""
[[motors]]
name = "extra{i}"
position_m = [{0.3 * math.cos(a):.4f}, {0.3 * math.sin(a):.4f}, 0.0]
yaw_sign = {1 if i % 2 else -1}
thrust_n_per_pprz = 1e-4
yaw_torque_nm_per_pprz = 1e-6
prop_inertia_nm_per_pprz_s = 1e-7
corner_frequency_rad_s = 30.0
"""
        )
    return "".join(out)


def test_airframes_and_plans_beyond_the_wire_are_refused_in_one_line_at_once(capsys, tmp_path):
    from vsqp_link.cli import main

    seventeen = _airframe_with(_many_motors(13), tmp_path)  # 4 + 13 motors
    fast = tmp_path / "fast.toml"
    from vsqp_link.airframe import default_airframe_text

    fast.write_text(
        default_airframe_text().replace(
            "corner_frequency_rad_s = 22.0", "corner_frequency_rad_s = 1e9", 1
        )
    )
    huge = tmp_path / "huge.toml"
    huge.write_text(
        'name = "huge"\ndescription = "x"\nlead = "0 s"\nrest = "0 s"\n\n[[segments]]\n'
        'kind = "step"\naxis = "yaw"\namplitude = "1e41 deg"\nduration = "1 s"\n'
    )
    saturating = tmp_path / "saturating.toml"
    saturating.write_text(
        'name = "sat"\ndescription = "x"\nlead = "0 s"\nrest = "0 s"\n\n[[segments]]\n'
        'kind = "step"\naxis = "a_z"\namplitude = "1e300 m/s^2"\nduration = "1 s"\n'
        "saturate = true\n"
    )
    nowhere = ["--port", "udpout:127.0.0.1:9", "--connect-timeout", "30"]
    cases = [
        (["airframe", "show", str(seventeen)], "at most 16 motors"),
        (["hil", "--airframe", str(seventeen), *nowhere], "at most 16 motors"),
        (["airframe", "show", str(fast)], "beyond any motor's"),
        (["sequence", "check", str(huge)], "beyond any test's range"),
        (["hil", "-s", str(huge), *nowhere], "beyond any test's range"),
        (["sequence", "check", str(saturating)], "beyond any test's range"),
        (["hil", "-s", str(saturating)], "beyond any test's range"),
    ]
    for argv, said in cases:
        code = main(argv)
        err = capsys.readouterr().err
        # the plan's or the airframe's own line: refused before any wait for a peer
        # (which would end in "no answer from the flight controller")
        assert code == 2 and said in err and err.count("\n") == 1, (argv, err)


_CHANGING = {
    "ramp": '[[segments]]\nkind = "ramp"\naxis = "r_dot"\namplitude = "1 rad/s^2"\n'
    'duration = "1.5 s"\n',
    "chirp": '[[segments]]\nkind = "chirp"\naxis = "p_dot"\namplitude = "0.5 rad/s^2"\n'
    'duration = "1.5 s"\nf0 = "0.5 Hz"\nf1 = "5 Hz"\n',
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["ramp", "chirp"])
def test_lockstep_through_duplication_and_reordering_equals_loopback(tmp_path, capsys, kind):
    """A reference that changes every tick, through a link that sends 10 % of its
    datagrams twice, the copy late: the same commands as in loopback, bit for bit."""
    from helpers import commands, run_cli
    from hil_peer import DuplicatingUdpProxy

    plan = tmp_path / f"{kind}.toml"
    plan.write_text(
        f'name = "{kind}"\ndescription = "changes every tick"\nlead = "0.5 s"\n'
        f'rest = "0.5 s"\n\n{_CHANGING[kind]}'
    )
    loop_log, hil_log = tmp_path / "loop.mcap", tmp_path / "hil.mcap"
    args = ["-s", str(plan), "-c", "andi", "--json"]
    code, _, err = run_cli(capsys, "hil", *args, "--out", str(loop_log))
    assert code == 0, err
    port = free_udp_port()
    proxy = DuplicatingUdpProxy(port, 0.1, seed=3)
    try:
        with fc_process(f"udpin:127.0.0.1:{port}"):
            code, out, err = run_cli(
                capsys,
                "hil",
                *args,
                "--port",
                f"udpout:127.0.0.1:{proxy.port}",
                "--out",
                str(hil_log),
            )
    finally:
        proxy.close()
    assert code == 0, err
    assert proxy.duplicated > 100
    a, b = commands(loop_log), commands(hil_log)
    assert a.shape == b.shape
    np.testing.assert_array_equal(b, a)
    assert json.loads(out)["link"]["stale"] > 0  # the copies were seen, and not flown


def _fly_measured(cmd: list[str]) -> tuple[int, str, str, int]:
    """Run ``cmd``; its exit code, output, errors and peak resident memory [kB] (its
    own, as the kernel counted it when it ended: ``wait4``)."""
    import os
    import threading

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got: dict[str, str] = {}
    readers = [
        threading.Thread(target=lambda: got.update(out=proc.stdout.read())),
        threading.Thread(target=lambda: got.update(err=proc.stderr.read())),
    ]
    for r in readers:
        r.start()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    for r in readers:
        r.join()
    return proc.returncode, got["out"], got["err"], int(usage.ru_maxrss)


@pytest.mark.realtime
def test_a_lying_flooding_flight_controller_never_poisons_the_bridge_or_its_log(tmp_path):
    af = default_airframe()
    plan = tmp_path / "hover.toml"
    plan.write_text(LONG_HOVER.replace('"600 s"', '"6 s"'))
    base = [sys.executable, "-m", "vsqp_link", "hil", "-s", str(plan), "-c", "andi"]
    base += ["--realtime", "--json"]
    # the hostile one
    port = free_udp_port()
    here = Path(__file__).parent
    fc = subprocess.Popen(
        [sys.executable, str(here / "hostile_fc.py"), f"udpin:127.0.0.1:{port}", "7"],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert fc.stderr is not None and "serving" in fc.stderr.readline()
        log = tmp_path / "hostile.mcap"
        code, out, err, hostile_kb = _fly_measured(
            [*base, "--port", f"udpout:127.0.0.1:{port}", "--out", str(log)]
        )
    finally:
        fc.terminate()
        fc.wait(timeout=10)
    assert "Traceback" not in err, err
    assert code == 0, err
    # a clean run against vsqp-link fc, for the memory it takes
    port = free_udp_port()
    with fc_process(f"udpin:127.0.0.1:{port}"):
        clean_code, _, clean_err, clean_kb = _fly_measured(
            [*base, "--port", f"udpout:127.0.0.1:{port}", "--out", str(tmp_path / "clean.mcap")]
        )
    assert clean_code == 0, clean_err
    assert hostile_kb < clean_kb + 10_000, (hostile_kb, clean_kb)
    link = json.loads(out)["link"]
    # the counts name what happened
    assert link["rejected_controls"] > 0 and link["clamped_controls"] > 0
    assert link["foreign"] > 0 and link["crc_errors"] > 0
    assert link["stale"] + link["future"] > 0
    # a flood of text is said five lines a second
    assert err.count("flight controller: flooding") <= 5 * 10
    # only finite ticks in the log
    report = check(log)
    assert report.valid, report.problems
    _, ticks = read_topic(log, "/vsqp/tick")
    assert len(ticks) >= 6 * af.control_rate_hz * 0.9
    for t in ticks:
        for part in ("truth", "actuators"):
            for values in t[part].values():
                flat = values if isinstance(values, list) else [values]
                flat = [v for x in flat for v in (x.values() if isinstance(x, dict) else [x])]
                assert all(math.isfinite(v) for v in flat if isinstance(v, float)), (part, t)


@pytest.mark.realtime
def test_vsqp_link_fc_survives_a_flood_of_lies_and_then_flies_a_clean_run(tmp_path, capsys):
    from helpers import run_cli

    port = free_udp_port()
    rng = np.random.default_rng(9)
    mav = M.MAVLink(None, 255, 190)

    def lie() -> bytes:
        k = int(rng.integers(0, 7))
        v = float(rng.choice(HOSTILE))
        t = int(rng.integers(0, 2**40))
        if k == 0:
            m = mav.hil_sensor_encode(t, v, 0, -9.8, 0, v, 0, 0, 0, 0, 1000, 0, v, 20, 0x1FFF, 0)
        elif k == 1:
            m = mav.debug_float_array_encode(t, REFERENCE_NAME.encode(), 1, [v] * 58)
        elif k == 2:
            m = mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, v, 0, 0, 0, 0, 0)
        elif k == 3:
            m = mav.param_set_encode(1, 1, b"VSQP_CUTOFF", v, 9)
        elif k == 4:
            m = mav.attitude_quaternion_encode(t // 1000 & 0xFFFFFFFF, v, v, 0, 0, 0, 0, v)
        elif k == 5:
            return bytes(rng.integers(0, 256, int(rng.integers(1, 80)), dtype=np.uint8))
        else:
            frame = bytes(mav.local_position_ned_encode(1, v, 0, 0, 0, 0, 0).pack(mav))
            return frame[: int(rng.integers(1, len(frame)))]
        buf = bytes(m.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        return buf

    with fc_process(f"udpin:127.0.0.1:{port}") as fc:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        start = time.monotonic()
        sent = 0
        while sent < 30_000:  # 10,000 frames a second, 20 a datagram
            sock.sendto(b"".join(lie() for _ in range(20)), ("127.0.0.1", port))
            sent += 20
            delay = start + sent / 10_000 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        sock.close()
        code, out, err = run_cli(
            capsys,
            "hil",
            "--port",
            f"udpout:127.0.0.1:{port}",
            "--json",
            "--out",
            str(tmp_path / "after.mcap"),
        )
        assert fc.poll() is None  # alive
    assert code == 0, err
    said = fc.said()
    assert "Traceback" not in said, said
    assert "dropped a bad" in said  # what it refused, said once a kind
    assert json.loads(out)["link"]["answers"] == 6000


@pytest.mark.realtime
def test_px4s_stand_in_gone_mid_flight_ends_the_run_with_what_was_flown(tmp_path):
    from px4_peer import Px4HitlPeer

    cable = PtyCable(baud=921600)
    peer = Px4HitlPeer(cable.b, rate_hz=250.0)
    peer.start()
    log = tmp_path / "hitl.mcap"
    cmd = [sys.executable, "-m", "vsqp_link", "hil", "--port", cable.a, "--realtime", "--yes"]
    cmd += ["--duration", "600", "--json", "--out", str(log)]
    bridge = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_messages(log, bridge, 2000)
        peer.stop()  # PX4 gone, and its cable with it
        cable.close()
        out, err = bridge.communicate(timeout=120)
    finally:
        if bridge.poll() is None:
            bridge.kill()
            bridge.communicate()
        cable.close()
    assert bridge.returncode == 4, err
    doc = json.loads(out)
    assert doc["runs"][0]["ended"] == "lost" and "Traceback" not in err
    assert check(log).valid
    _, ticks = read_topic(log, "/vsqp/tick")
    armed = sum(1 for t in ticks if t["armed"]) / 250.0
    assert doc["armed_s"] == pytest.approx(armed, abs=0.1)
