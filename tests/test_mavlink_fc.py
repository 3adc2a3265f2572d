"""The bridge against a flight controller over MAVLink (``hil/mavlink_fc.py``, and
``vsqp-link fc``, ``hil/fc_server.py``): lockstep equals loopback, over UDP and serial;
lost, corrupted and repeated frames; references; failsafes; real time. Everything
binds to 127.0.0.1 and stops by itself.
"""

from __future__ import annotations

import base64
import json
import math
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_same_results, commands, run_cli
from hil_peer import (
    CorruptingUdpProxy,
    FrameDroppingUdpProxy,
    PtyCable,
    fc_process,
    free_udp_port,
    link_pair,
    read_frames,
)

from vsqp_link.airframe import default_airframe, default_airframe_text
from vsqp_link.cli import main
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.errors import LinkError, PeerGone
from vsqp_link.hil.fc_server import FlightControllerServer
from vsqp_link.hil.mavlink_fc import Failsafe, HilSettings, MavlinkFlightController
from vsqp_link.hil.priority import ClockMode
from vsqp_link.hil.protocol import (
    LinkRates,
    SensorMessages,
    decode_reference,
    decode_reference_ack,
    mavlink,
    reference_ack,
)
from vsqp_link.hil.runs import HilOptions, Session, run_hil
from vsqp_link.hil.wire import single
from vsqp_link.logs.reader import read_metadata, read_topic
from vsqp_link.plans import builtin_timeline
from vsqp_link.plant import Imu, ImuConfig, Plant
from vsqp_link.signals import Reference, SensorPacket
from vsqp_link.timeline import Step, Timeline


# -- lockstep equality ---------------------------------------------------------------
def test_lockstep_over_udp_against_fc_process_equals_loopback(tmp_path, capsys):
    port = free_udp_port()
    loop_log, hil_log = tmp_path / "loop.mcap", tmp_path / "hil.mcap"
    code, out, _ = run_cli(capsys, "hil", "--json", "--out", str(loop_log))
    assert code == 0
    loopback = json.loads(out)
    with fc_process(f"udpin:127.0.0.1:{port}"):
        code, out, err = run_cli(
            capsys, "hil", "--port", f"udpout:127.0.0.1:{port}", "--json", "--out", str(hil_log)
        )
    assert code == 0, err
    hil = json.loads(out)
    assert_same_results(loopback["results"], hil["results"])
    # the same actuator commands, tick by tick
    a, b = commands(loop_log), commands(hil_log)
    assert a.shape == b.shape == (6000, 4)
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9)
    assert hil["link"]["answers"] == 6000
    assert hil["link"]["crc_errors"] == 0 and hil["link"]["failsafes"] == 0
    # the raw frames and the link's settings are in the log
    frames = read_frames(hil_log)
    parser = mavlink.MAVLink(None)
    sent = [m.get_type() for d in frames["to_fc"] for m in parser.parse_buffer(d) or []]
    assert sent.count("HIL_SENSOR") >= 6000
    got = [m for d in frames["from_fc"] for m in parser.parse_buffer(d) or []]
    controls = [m for m in got if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len({m.time_usec for m in controls}) == 6000
    link = read_metadata(hil_log)["link"]
    assert link["port"] == f"udpout:127.0.0.1:{port}" and link["clock"] == "lockstep"


def hil_over_cable(capsys, cable: PtyCable, *args: str) -> tuple[int, str, str]:
    """``vsqp-link hil ARGS`` at 921600 baud over ``cable`` against ``vsqp-link fc`` on
    its other end; the cable is closed after."""
    try:
        with fc_process(cable.b, "--baud", "921600"):
            return run_cli(capsys, "hil", "--port", cable.a, "--baud", "921600", "--yes", *args)
    finally:
        cable.close()


def test_lockstep_over_a_serial_cable_at_921600_baud_equals_loopback(tmp_path, capsys):
    loop_log, hil_log = tmp_path / "loop.mcap", tmp_path / "hil.mcap"
    args = ["--controller", "andi", "--controller", "indi", "--json"]
    code, out, _ = run_cli(capsys, "hil", *args, "--out", str(loop_log))
    loopback = json.loads(out)
    code, out, err = hil_over_cable(capsys, PtyCable(baud=921600), *args, "--out", str(hil_log))
    assert code == 0, err
    # within the budget, with a warning (it is above half of what the link carries)
    assert "warning: link budget" in err and "%" in err
    hil = json.loads(out)
    assert_same_results(loopback["results"], hil["results"])
    np.testing.assert_allclose(commands(hil_log), commands(loop_log), rtol=1e-9, atol=1e-9)
    assert hil["link"]["crc_errors"] == 0


def test_lockstep_over_a_noisy_serial_cable_flies_as_in_loopback(tmp_path, capsys, loopback_indi):
    # One byte in a thousand flipped, both ways: frames lost, and stream parsers thrown
    # into false frames. Before the resync, a parser could misread every resend of a
    # tick the same way until the failsafe cut the motors (4 runs in 6 here). Every
    # loss costs a resend, never a tick flown on other inputs: the loopback run's
    # commands, bit for bit.
    cable = PtyCable(baud=921600, flip_rate=1e-3, seed=3)
    log = tmp_path / "noisy.mcap"
    code, out, err = hil_over_cable(
        capsys, cable, "--controller", "indi", "--json", "--out", str(log)
    )
    assert code == 0, err
    assert cable.flipped > 300
    link = json.loads(out)["link"]
    assert link["crc_errors"] > 50 and link["resent"] > 50
    assert link["failsafes"] == 0 and link["answers"] == link["ticks"] == 2000
    results, loop_commands = loopback_indi
    assert_same_results(results, json.loads(out)["results"])
    np.testing.assert_allclose(commands(log), loop_commands, rtol=1e-9, atol=1e-9)


# -- faults ---------------------------------------------------------------------------
def indi_through(capsys, proxy, log: Path, *args: str) -> tuple[int, str, str]:
    """``vsqp-link hil --controller indi ARGS`` through a UDP ``proxy``, closed after."""
    try:
        return run_cli(
            capsys,
            "hil",
            "--port",
            f"udpout:127.0.0.1:{proxy.port}",
            "--controller",
            "indi",
            "--json",
            "--out",
            str(log),
            *args,
        )
    finally:
        proxy.close()


def test_corrupted_bytes_are_counted_and_the_run_goes_on(tmp_path, capsys, loopback_indi):
    port = free_udp_port()
    log = tmp_path / "noisy.mcap"
    with fc_process(f"udpin:127.0.0.1:{port}"):
        proxy = CorruptingUdpProxy(port, rate=1e-3, seed=1)
        code, out, err = indi_through(capsys, proxy, log)
    assert code == 0, err
    doc = json.loads(out)
    link = doc["link"]
    assert proxy.flipped > 100
    assert link["crc_errors"] > 10
    assert link["resent"] > 0 and link["failsafes"] == 0
    # lost state, references and answers cost resends, nothing else
    results, loop_commands = loopback_indi
    assert_same_results(results, doc["results"])
    np.testing.assert_allclose(commands(log), loop_commands, rtol=1e-9, atol=1e-9)


def dropping(capsys, log: Path, drop: set[tuple[str, int]], loopback) -> tuple[dict, str]:
    """``vsqp-link hil --controller indi`` against ``vsqp-link fc``, the frames ``drop``
    lost on the way; checks that it flew as in loopback, and returns its ``--json``
    document and what the flight controller said."""
    port = free_udp_port()
    with fc_process(f"udpin:127.0.0.1:{port}") as proc:
        proxy = FrameDroppingUdpProxy(port, drop)
        code, out, err = indi_through(capsys, proxy, log)
    assert code == 0, err
    assert sorted(proxy.dropped) == sorted(drop)
    hil = json.loads(out)
    assert hil["link"]["failsafes"] == 0
    results, loop_commands = loopback
    assert_same_results(results, hil["results"])
    np.testing.assert_allclose(commands(log), loop_commands, rtol=1e-9, atol=1e-9)
    return hil, " ".join(proc.said().split())


def test_a_tick_whose_state_is_lost_is_sent_again_and_flown_as_in_loopback(
    tmp_path, capsys, loopback_indi
):
    # The state of the first tick (before it, the flight controller has none) and of a
    # tick in the step, lost on the way: the flight controller must not fly its law on
    # no state or on the state of another tick, but wait for the tick to come again.
    drop = {("LOCAL_POSITION_NED", 0), ("ATTITUDE_QUATERNION", 1200)}
    hil, said = dropping(capsys, tmp_path / "hil.mcap", drop, loopback_indi)
    assert hil["link"]["resent"] >= 2
    assert said.count("warning: HIL_SENSOR at 0 us came without the ATTITUDE_QUATERNION") == 1
    assert "answered 2000 sensor packets, left 2 without their state unanswered" in said
    assert "discretised for" not in said  # lost packets are no other rate


def test_a_lost_reference_is_sent_again_and_the_step_starts_on_its_tick(
    tmp_path, capsys, loopback_indi
):
    # The reference of the yaw step's start (1 s) lost on the way to the flight
    # controller, and the acknowledgement of the step's end (2 s) on the way back.
    # Held until its 10 Hz repeat instead, the step would start 100 ms late and its
    # rise time would grow by as much.
    drop = {("DEBUG_FLOAT_ARRAY", 1000), ("NAMED_VALUE_INT", 2000)}
    hil, _ = dropping(capsys, tmp_path / "hil.mcap", drop, loopback_indi)
    assert hil["link"]["reference_resent"] >= 2


def test_fc_warns_once_when_packets_come_at_another_rate_than_its_laws(tmp_path, capsys):
    port = free_udp_port()
    with fc_process(f"udpin:127.0.0.1:{port}", "--rate", "250", idle_exit=1.0) as proc:
        code, _, err = run_cli(
            capsys,
            "hil",
            "--port",
            f"udpout:127.0.0.1:{port}",
            "-c",
            "andi",
            "--out",
            str(tmp_path / "rates.mcap"),
        )
        assert code == 0, err
        proc.wait(timeout=20)
    said = " ".join(proc.said().split())
    assert (
        said.count(
            "warning: sensor packets come every 2 ms, but the laws are "
            "discretised for 250 Hz (4 ms)"
        )
        == 1
    )


def _scripted_fc(fc_link, answer, stop: threading.Event, reference=None) -> threading.Thread:
    """A flight controller that acks commands and answers sensors with ``answer(msg)``;
    ``reference(msg)``, when given, gets each ``VSQP_REF`` (and may answer it)."""

    def run() -> None:
        while not stop.is_set():
            for m in fc_link.poll(0.02):
                if m.get_type() == "COMMAND_LONG":
                    fc_link.send(
                        fc_link.mav.command_ack_encode(m.command, mavlink.MAV_RESULT_ACCEPTED)
                    )
                elif m.get_type() == "HIL_SENSOR":
                    reply = answer(m)
                    if reply is not None:
                        fc_link.send(reply)
                elif m.get_type() == "DEBUG_FLOAT_ARRAY" and reference is not None:
                    reply = reference(m)
                    if reply is not None:
                        fc_link.send(reply)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _packet(t_us: int) -> SensorPacket:
    """A hovering vehicle's packet, with the sensors a MAVLink flight controller reads."""
    plant = Plant(default_airframe())
    state = plant.hover_state()
    return Imu(ImuConfig(navigation=True)).sample(state, plant.truth(state), t_us)


HOVER_REF = Reference(default_airframe().hover_outputs, np.zeros(4, dtype=bool))


class Log:
    def __init__(self) -> None:
        self.events: list[tuple[int, str, int]] = []
        self.raw: list[tuple[str, bytes]] = []

    def event(self, time_us: int, message: str, level: int = 2) -> None:
        self.events.append((time_us, message, level))

    def frames(self, time_us: int, direction: str, data: bytes, count: int) -> None:
        self.raw.append((direction, data))

    def location(self, time_us: int, *fix: float) -> None:
        pass


def test_bad_controls_are_rejected_or_clamped_and_other_systems_ignored():
    af = default_airframe()
    bridge_link, fc_link = link_pair()
    stop = threading.Event()
    foreign = mavlink.MAVLink(None, 42, 1)

    def answer(m):
        t = m.time_usec
        controls = [0.5] * 4 + [0.0] * 12
        if t == 2000:
            controls[1] = math.nan
        elif t == 4000:
            controls[2] = 1.5
        elif t == 6000:
            controls[0] = -math.inf
        elif t == 8000:
            # another system answers first with junk: ignored
            junk = foreign.hil_actuator_controls_encode(t, [1.0] * 16, 128, 0)
            fc_link.write(bytes(junk.pack(foreign)))
        return fc_link.mav.hil_actuator_controls_encode(t, controls, 128, 0)

    thread = _scripted_fc(fc_link, answer, stop)
    log = Log()
    fc = MavlinkFlightController(bridge_link, af, HilSettings(connect_timeout_s=3), log)
    try:
        fc.select(ControllerKind.ANDI)
        got = [fc.exchange(_packet(k * 2000), HOVER_REF) for k in range(5)]
    finally:
        stop.set()
        thread.join()
    half = af.pprz_from_controls(np.array([[0.5] * 4 + [0.0] * 12]))
    np.testing.assert_array_equal(got[0].u_pprz, half)
    np.testing.assert_array_equal(got[1].u_pprz, half)  # NaN: the last command stays
    clamped = half.copy()
    clamped[0, 2] = af.motors[2].max_pprz
    np.testing.assert_array_equal(got[2].u_pprz, clamped)
    np.testing.assert_array_equal(got[3].u_pprz, clamped)  # -inf: rejected, held
    np.testing.assert_array_equal(got[4].u_pprz, half)
    assert fc.counters.rejected_controls == 2 and fc.counters.clamped_controls == 1
    assert bridge_link.stats.foreign == 1
    texts = [e[1] for e in log.events]
    assert any("rejected non-finite" in t for t in texts)
    assert any("clamped" in t for t in texts)


def _steps_of_references() -> list[Reference]:
    """Five ticks' references: hover, a yaw step (twice: not new), a roll step, hover."""
    hover = default_airframe().hover_outputs
    yaw, roll = hover.copy(), hover.copy()
    yaw[3], roll[1] = 1.0, 0.5
    step = Reference(yaw, np.array([False, False, False, True]))
    return [
        HOVER_REF,
        step,
        step,
        Reference(roll, np.array([False, True, False, False])),
        HOVER_REF,
    ]


@pytest.mark.parametrize("lose", [False, True])
def test_in_lockstep_each_tick_finds_its_reference_at_the_flight_controller(lose):
    # What the flight controller holds when each HIL_SENSOR comes must be the reference
    # the bridge flies that tick with, also when the first copy of each new reference
    # is lost on the way (a flight controller that does not hear it, nor acknowledge it).
    af = default_airframe()
    bridge_link, fc_link = link_pair()
    stop = threading.Event()
    held: list[Reference | None] = [None]
    seen: set[int] = set()
    at_sensor: dict[int, Reference | None] = {}
    controls = [0.4] * 4 + [0.0] * 12

    received: list[int] = []

    def on_reference(m):
        received.append(m.array_id)
        if lose and m.array_id not in seen:
            seen.add(m.array_id)
            return None  # lost: neither held nor acknowledged
        held[0] = decode_reference(m)
        return reference_ack(fc_link.mav, m)

    def answer(m):
        at_sensor[m.time_usec] = held[0]
        return fc_link.mav.hil_actuator_controls_encode(m.time_usec, controls, 128, 0)

    thread = _scripted_fc(fc_link, answer, stop, on_reference)
    fc = MavlinkFlightController(bridge_link, af, HilSettings(connect_timeout_s=3), Log())
    references = _steps_of_references()
    try:
        fc.select(ControllerKind.ANDI)
        for k, ref in enumerate(references):
            fc.exchange(_packet(k * 2000), ref)
    finally:
        stop.set()
        thread.join()
    for k, ref in enumerate(references):
        got = at_sensor[k * 2000]
        assert got is not None
        np.testing.assert_array_equal(got.values, single(ref.values))
        np.testing.assert_array_equal(got.active, ref.active)
    # four new references (the repeated step is not new), each lost once: each sent
    # again. Every copy the bridge counts as sent again reached the flight controller (a
    # slow answer on a loaded host is one more copy of the same reference, no new one)
    assert len(set(received)) == 4
    assert fc.counters.reference_resent == len(received) - 4
    assert fc.counters.reference_resent >= (4 if lose else 0)
    # every tick answered once (a tick sent again for a slow answer, on a loaded host,
    # is answered once too: its repeat's answer is a stale one)
    assert fc.counters.ticks == fc.counters.answers == len(references)


def test_references_are_numbered_1_to_65535_and_acknowledged_with_their_number():
    mav = mavlink.MAVLink(None, 255, 190)
    builder = SensorMessages(mav, LinkRates())
    ids = [builder.reference(k, HOVER_REF).array_id for k in range(65537)]
    assert ids[:2] == [1, 2] and ids[65534:] == [65535, 1, 2]  # 0 is never a number
    # vsqp-link fc answers every copy, with its number and its millisecond
    bridge_link, fc_link = link_pair()
    server = FlightControllerServer(fc_link, default_airframe())
    ref = builder.reference(1_234_567, HOVER_REF)
    for _ in range(2):
        bridge_link.send(ref)
        (got,) = fc_link.poll(1.0)
        server.handle(got)
        (ack,) = [m for m in bridge_link.poll(1.0) if m.get_type() == "NAMED_VALUE_INT"]
        assert decode_reference_ack(ack) == ref.array_id == 3
        assert ack.time_boot_ms == 1234
    np.testing.assert_array_equal(server.reference.values, single(HOVER_REF.values))


def test_a_flight_controller_that_does_not_acknowledge_references_is_warned_of_once():
    af = default_airframe()
    bridge_link, fc_link = link_pair()
    stop = threading.Event()
    held: list[Reference | None] = [None]
    at_sensor: dict[int, Reference | None] = {}
    controls = [0.4] * 4 + [0.0] * 12

    def on_reference(m):
        held[0] = decode_reference(m)  # held, never acknowledged

    def answer(m):
        at_sensor[m.time_usec] = held[0]
        return fc_link.mav.hil_actuator_controls_encode(m.time_usec, controls, 128, 0)

    thread = _scripted_fc(fc_link, answer, stop, on_reference)
    log, warnings = Log(), []
    fc = MavlinkFlightController(
        bridge_link, af, HilSettings(connect_timeout_s=3), log, warn=warnings.append
    )
    references = _steps_of_references()
    try:
        fc.select(ControllerKind.ANDI)
        t0 = time.monotonic()
        fc.exchange(_packet(0), references[0])
        assert time.monotonic() - t0 >= 0.5  # the first reference waited for its ack
        resent = fc.counters.reference_resent
        for k, ref in enumerate(references[1:], 1):
            fc.exchange(_packet(k * 2000), ref)
    finally:
        stop.set()
        thread.join()
    # then each new reference went with its tick, with no wait and no resend
    assert fc.counters.reference_resent == resent
    for k, ref in enumerate(references):
        got = at_sensor[k * 2000]
        assert got is not None
        np.testing.assert_array_equal(got.values, single(ref.values))
    (warning,) = warnings
    assert "does not acknowledge VSQP_REF with VSQP_RACK" in warning
    assert sum("does not acknowledge" in e[1] for e in log.events) == 1


@pytest.mark.parametrize("policy", [Failsafe.CUT, Failsafe.HOLD])
def test_silence_starts_the_failsafe_and_answers_end_it(policy):
    af = default_airframe()
    bridge_link, fc_link = link_pair()
    stop = threading.Event()
    silent = threading.Event()
    controls = [0.4] * 4 + [0.0] * 12
    thread = _scripted_fc(
        fc_link,
        lambda m: (
            None
            if silent.is_set()
            else fc_link.mav.hil_actuator_controls_encode(m.time_usec, controls, 128, 0)
        ),
        stop,
    )
    log = Log()
    settings = HilSettings(
        timeout_s=0.2, failsafe=policy, hold_s=0.1, lost_after_s=30.0, connect_timeout_s=3
    )
    fc = MavlinkFlightController(bridge_link, af, settings, log)
    held = af.pprz_from_controls(single(np.array([controls])))  # float32 on the wire
    try:
        fc.select(ControllerKind.ANDI)
        assert np.array_equal(fc.exchange(_packet(0), HOVER_REF).u_pprz, held)
        silent.set()
        t0 = time.monotonic()
        first = fc.exchange(_packet(2000), HOVER_REF)
        assert time.monotonic() - t0 >= 0.2
        if policy is Failsafe.HOLD:
            assert np.array_equal(first.u_pprz, held) and first.armed
            time.sleep(0.12)
        later = fc.exchange(_packet(4000), HOVER_REF)
        np.testing.assert_array_equal(later.u_pprz, af.u_min[None, :])
        assert not later.armed
        silent.clear()
        back = fc.exchange(_packet(6000), HOVER_REF)
        np.testing.assert_array_equal(back.u_pprz, held)
    finally:
        stop.set()
        thread.join()
    assert fc.counters.failsafes == 1 and fc.counters.resumptions == 1
    texts = " | ".join(e[1] for e in log.events)
    assert "failsafe" in texts and "back after" in texts


@pytest.mark.slow
def test_a_flight_controller_that_restarts_mid_run_is_rearmed_and_the_log_is_complete(
    tmp_path,
):
    port = free_udp_port()
    af = default_airframe()
    # In the failsafe the run is paced to the wall, so the new flight controller comes
    # back as far into the run as it takes to start: the step lasts long enough that it
    # is still on however slow that is.
    seq = Timeline("long-yaw", 20.0, (Step("r_dot", 1.0, 1.0, 19.0),))
    configs = {ControllerKind.ANDI: ControllerConfig(LawConfig(kind=ControllerKind.ANDI))}
    session = Session(af, default_airframe_text(), seq, configs, tmp_path / "r.mcap")
    # (the failsafe waits for it as long as it takes to start again)
    settings = HilSettings(timeout_s=0.3, lost_after_s=60.0)
    options = HilOptions(f"udpout:127.0.0.1:{port}", settings=settings)
    cmd = [
        sys.executable,
        "-m",
        "vsqp_link",
        "fc",
        "--port",
        f"udpin:127.0.0.1:{port}",
        "--idle-exit",
        "5",
    ]
    procs = [subprocess.Popen(cmd, stderr=subprocess.DEVNULL)]
    midway = threading.Event()
    ticks = [0]

    def progress(n: int) -> None:
        ticks[0] += n
        if ticks[0] >= 800:  # 1.6 s into the run: kill the flight controller
            midway.set()

    def restart() -> None:
        if not midway.wait(timeout=60):
            return
        procs[0].kill()
        procs[0].wait()
        time.sleep(0.8)  # longer than the timeout: failsafe, then resumption
        procs.append(subprocess.Popen(cmd, stderr=subprocess.DEVNULL))

    killer = threading.Thread(target=restart)
    killer.start()
    try:
        result = run_hil(session, options, progress=progress)
    finally:
        midway.set()
        killer.join()
        for p in procs:
            p.terminate()
            p.wait(timeout=10)
    assert result.error is None
    assert result.counters.failsafes >= 1 and result.counters.resumptions >= 1
    _, events = read_topic(session.out, "/vsqp/events")
    texts = " | ".join(e["message"] for e in events)
    assert "failsafe" in texts and "back after" in texts and "arming" in texts
    # the log is finished and holds every tick of the run
    _, acts = read_topic(session.out, "/vsqp/actuators")
    assert len(acts) == int(seq.duration_s * af.control_rate_hz)
    assert any(not a["armed"] for a in acts)
    # the new flight controller got the step's reference with the tick after re-arming,
    # not at its 10 Hz repeat (up to 50 ticks later, flying hover in the step meanwhile)
    rearmed = min(
        e["timestamp"]["sec"] * 1e6 + e["timestamp"]["nsec"] / 1e3
        for e in events
        if "selecting the law and arming" in e["message"]
    )
    parser = mavlink.MAVLink(None)
    _, raw = read_topic(session.out, "/vsqp/mavlink")
    after = [
        m
        for r in raw
        if r["direction"] == "to_fc"
        and r["timestamp"]["sec"] * 1e6 + r["timestamp"]["nsec"] / 1e3 > rearmed
        for m in parser.parse_buffer(base64.b64decode(r["data"])) or []
        if m.get_type() == "DEBUG_FLOAT_ARRAY"
    ]
    first = after[0]
    ref = decode_reference(first)
    assert ref is not None and ref.active[3]  # the yaw step, not hover
    # sent anew from the next tick on (a 10 Hz repeat would carry the step's 1.0 s)
    assert rearmed < first.time_usec <= rearmed + 2000


# -- real time -----------------------------------------------------------------------
@pytest.mark.realtime
def test_realtime_counts_and_warns_of_answers_computed_before_their_reference(tmp_path, capsys):
    # In real time nothing waits: the step's reference lost on the way is held until
    # its 10 Hz repeat, 50 ticks later, and the flight controller's acknowledgement,
    # which comes before its answer to the reference's tick, tells the bridge so.
    port = free_udp_port()
    with fc_process(f"udpin:127.0.0.1:{port}"):
        proxy = FrameDroppingUdpProxy(port, {("DEBUG_FLOAT_ARRAY", 1000)})
        code, out, err = indi_through(capsys, proxy, tmp_path / "rt.mcap", "--realtime")
    assert code == 0, err
    assert proxy.dropped == [("DEBUG_FLOAT_ARRAY", 1000)]
    doc = json.loads(out)
    assert doc["link"]["reference_late"] == 50
    warnings = [line for line in err.splitlines() if "before it had their reference" in line]
    assert len(warnings) == 1
    assert "computed 50 answers before it had their reference (from 1.000 s" in warnings[0]
    # and the log says so where a reader of it looks first
    assert main(["logs", "info", str(tmp_path / "rt.mcap"), "--json"]) == 0
    warned = json.loads(capsys.readouterr().out)["warnings"]
    (late,) = [w for w in warned if "before it had their reference" in w["message"]]
    # logged when the bridge hears the acknowledgement of the 1.1 s repeat (the count of
    # 50 says it is that one): at its tick, or later on a loaded host, before the next
    assert late["level"] == "warning" and 1.1 - 0.01 <= late["time_s"] < 1.2
    # and the step statistics of it carry the note (the step started 100 ms late)
    assert main(["logs", "analyze", str(tmp_path / "rt.mcap"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["warnings"] == warned
    assert main(["logs", "analyze", str(tmp_path / "rt.mcap")]) == 0
    note = capsys.readouterr().out.split("note: ", 1)[1].splitlines()[0]
    assert f"at {warned[0]['time_s']:.3f} s: {warned[0]['message']}" in note
    assert f"`vsqp-link logs info {tmp_path / 'rt.mcap'}` lists" in note


@pytest.mark.realtime
def test_realtime_against_fc_holds_the_wall_clock_and_counts_late_commands(
    tmp_path, capsys, loopback_indi_peak_az
):
    port = free_udp_port()
    with fc_process(f"udpin:127.0.0.1:{port}"):
        t0 = time.monotonic()
        code, out, err = run_cli(
            capsys,
            "hil",
            "--port",
            f"udpout:127.0.0.1:{port}",
            "--realtime",
            "--controller",
            "indi",
            "--json",
            "--out",
            str(tmp_path / "rt.mcap"),
        )
        wall = time.monotonic() - t0
    assert code == 0, err
    doc = json.loads(out)
    assert wall >= builtin_timeline("yaw-step").duration_s
    link = doc["link"]
    assert link["answers"] > 0.9 * link["ticks"]
    assert link["ticks"] == 2000
    assert link["reference_late"] == 0  # every reference came with its tick
    assert read_metadata(tmp_path / "rt.mcap")["link"]["clock"] == "realtime"
    (step,) = doc["results"]
    # late commands (a held answer now and then) change INDI's coupling only a little
    assert step["peak_az"] == pytest.approx(loopback_indi_peak_az, rel=0.2)
    # the loop flew at real-time priority (or said why not), and gave it back after
    _, events = read_topic(tmp_path / "rt.mcap", "/vsqp/events")
    (scheduling,) = [e["message"] for e in events if e["message"].startswith("loop scheduling")]
    if "refused" in scheduling:
        assert "refused" in err
    else:
        assert scheduling == "loop scheduling: SCHED_FIFO priority 10"
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_silence_past_the_failsafe_ends_the_run_with_what_was_flown():
    af = default_airframe()
    bridge_link, fc_link = link_pair()
    stop = threading.Event()
    silent = threading.Event()
    controls = [0.4] * 4 + [0.0] * 12
    thread = _scripted_fc(
        fc_link,
        lambda m: (
            None
            if silent.is_set()
            else fc_link.mav.hil_actuator_controls_encode(m.time_usec, controls, 128, 0)
        ),
        stop,
    )
    settings = HilSettings(timeout_s=0.2, hold_s=0.3, connect_timeout_s=3)
    fc = MavlinkFlightController(bridge_link, af, settings, Log())
    try:
        fc.select(ControllerKind.ANDI)
        fc.exchange(_packet(0), HOVER_REF)
        fc.exchange(_packet(2000), HOVER_REF)
        silent.set()
        with pytest.raises(PeerGone, match=r"went silent at 0\.002 s \(simulated\)"):
            for k in range(2, 10_000):  # the failsafe paces the ticks to the wall
                fc.exchange(_packet(2000 * k), HOVER_REF)
    finally:
        stop.set()
        thread.join()
    assert fc.counters.failsafes == 1


@pytest.mark.parametrize("cause", ["future", "signature", "nothing"])
def test_the_cause_of_a_silence_is_named_with_its_count(cause):
    af = default_airframe()
    keys = (bytes(32), bytes([1] * 32)) if cause == "signature" else (None, None)
    bridge_link, fc_link = link_pair(*keys)
    stop = threading.Event()
    controls = [0.4] * 4 + [0.0] * 12
    quiet = threading.Event()

    def answer(m):
        if quiet.is_set() and cause == "nothing":
            return None
        t = m.time_usec + (10_000_000 if quiet.is_set() and cause == "future" else 0)
        return fc_link.mav.hil_actuator_controls_encode(t, controls, 128, 0)

    thread = _scripted_fc(fc_link, answer, stop)
    settings = HilSettings(timeout_s=0.2, hold_s=0.2, connect_timeout_s=3)
    if cause == "signature":
        # both sides sign, with different keys: nothing either sends is taken, and
        # the flight controller's heartbeats are rejected as they come
        def beat() -> None:
            while not stop.is_set():
                fc_link.send(fc_link.mav.heartbeat_encode(2, 0, 0, 1, 3))
                time.sleep(0.05)

        threading.Thread(target=beat, daemon=True).start()
        with pytest.raises(LinkError, match=r"\d+ of its frames failed the signature check"):
            MavlinkFlightController(
                bridge_link, af, settings, Log(), clock_mode=ClockMode.WALL
            ).select(ControllerKind.ANDI)
        stop.set()
        thread.join()
        return
    fc = MavlinkFlightController(bridge_link, af, settings, Log(), clock_mode=ClockMode.WALL)
    try:
        fc.select(ControllerKind.ANDI)
        t = 0
        while fc.counters.answers < 20:  # answered, in real time
            t += 2000
            fc.exchange(_packet(t), HOVER_REF)
            time.sleep(0.002)
        quiet.set()
        with pytest.raises(PeerGone) as gone:
            for _ in range(100_000):
                t += 2000
                fc.exchange(_packet(t), HOVER_REF)
                time.sleep(0.002)
    finally:
        stop.set()
        thread.join()
    text = str(gone.value)
    if cause == "future":
        assert re.search(
            r"\d+ answers stamped later than any tick sent \(another time base\)", text
        )
        assert len(fc._answers) <= 64 and fc.counters.future > 0
    else:
        assert "nothing at all heard" in text


def test_a_flood_of_status_text_is_said_five_lines_a_second_and_kept_whole_in_the_log():
    af = default_airframe()
    bridge_link, fc_link = link_pair()
    said: list[str] = []
    log = Log()
    clock = [0.0]
    fc = MavlinkFlightController(
        bridge_link, af, HilSettings(), log, now=lambda: clock[0], warn=said.append
    )
    mav = fc_link.mav
    for k in range(2000):  # 2,000 lines in two seconds
        clock[0] = k / 1000
        fc.handle([_decode(mav.statustext_encode(4, f"line {k}".encode()))])
    assert len(said) == 10  # five a second
    assert "lines more, in the log" in said[5] and "1995" not in said[5]
    assert len([e for e in log.events if e[1].startswith("flight controller: line")]) == 2000


def _decode(msg):
    mav = mavlink.MAVLink(None, 1, 1)
    return mavlink.MAVLink(None, 0, 0).decode(bytearray(msg.pack(mav)))
