"""The MAVLink HIL bridge, end to end and fault by fault.

The best test of the bridge (DESIGN.md): a lockstep run against ``vsqp-link fc`` in a
second process gives the log of the in-process loopback run. Everything here binds to
127.0.0.1 and stops by itself.
"""

from __future__ import annotations

import base64
import json
import math
import os
import random
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hil_peer import (
    CorruptingUdpProxy,
    FrameDroppingUdpProxy,
    PtyCable,
    fc_process,
    free_tcp_port,
    free_udp_port,
    link_pair,
    read_frames,
)

from vsqp_link.airframe import default_airframe, default_airframe_text
from vsqp_link.cli import main
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.hil.fc_server import FlightControllerServer
from vsqp_link.hil.link import load_signing_key
from vsqp_link.hil.mavlink_fc import Failsafe, HilSettings, MavlinkFlightController
from vsqp_link.hil.priority import realtime_priority
from vsqp_link.hil.protocol import (
    LinkRates,
    SensorMessages,
    decode_reference,
    decode_reference_ack,
    link_budget,
    mavlink,
    reference_ack,
)
from vsqp_link.hil.runs import HilOptions, LoopbackSession, run_hil, run_loopback
from vsqp_link.hil.wire import SingleWire, single
from vsqp_link.logs.reader import read_metadata, read_topic
from vsqp_link.plant import Imu, ImuConfig, Plant
from vsqp_link.sequences import BUILTIN_SEQUENCES, Sequence, Step
from vsqp_link.signals import Reference, SensorPacket


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def commands(path: Path) -> np.ndarray:
    _, msgs = read_topic(path, "/vsqp/actuators")
    return np.array([m["command_pprz"] for m in msgs])


@pytest.fixture(scope="module")
def loopback_indi_peak_az() -> float:
    """INDI's ``peak_az`` on the built-in yaw step, flown in-process (the reference a
    HIL run against ``vsqp-link fc`` should reproduce)."""
    from vsqp_link.studies import fly

    airframe = default_airframe()
    config = ControllerConfig(LawConfig(kind=ControllerKind.INDI))
    peak, _ = fly(airframe, config, BUILTIN_SEQUENCES["yaw-step"])
    assert peak > 0.01  # INDI's coupling, clearly there
    return peak


@pytest.fixture(scope="module")
def loopback_indi(tmp_path_factory) -> tuple[list[dict], np.ndarray]:
    """The results and the actuator commands of ``vsqp-link hil --controller indi``
    in-process: what a lockstep HIL run against ``vsqp-link fc`` must give, lost or
    corrupted frames or not."""
    import contextlib
    import io

    log = tmp_path_factory.mktemp("loopback") / "indi.mcap"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["hil", "--controller", "indi", "--json", "--out", str(log)])
    assert code == 0
    return json.loads(out.getvalue())["results"], commands(log)


def assert_same_results(a: list[dict], b: list[dict], rtol: float = 1e-6) -> None:
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert (x["controller"], x["axis"]) == (y["controller"], y["axis"])
        for key in ("rise_time_s", "peak_az"):
            assert y[key] == pytest.approx(x[key], rel=rtol, abs=1e-12), (x, y)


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


def test_resync_ends_any_false_frame_a_stream_parser_is_in():
    # on a clean line its zeros are no error, and the frame after them arrives
    bridge, fc = link_pair()
    try:
        bridge.resync()
        bridge.send(bridge.mav.heartbeat_encode(6, 8, 0, 0, 0))
        got = []
        while fc.wait_readable(0.05):
            got += fc.poll()
        assert [m.get_type() for m in got] == ["HEARTBEAT"] and fc.stats.crc_errors == 0
    finally:
        bridge.close()
        fc.close()
    rng = random.Random(7)
    lost_without = 0
    for trial in range(120):
        bridge, fc = link_pair()
        try:
            mav = bridge.mav
            tick = [
                mav.attitude_quaternion_encode(trial, *(rng.uniform(-1, 1) for _ in range(7))),
                mav.local_position_ned_encode(trial, *(rng.uniform(-9, 9) for _ in range(6))),
                mav.heartbeat_encode(6, 8, 0, 0, 0),
            ]
            # what a noisy line leaves in the far parser: a frame cut short, a frame
            # with a flipped byte, or a false start with any length and flags
            frame = bytearray(bridge.pack(tick[rng.randrange(3)]))
            kind = trial % 3
            if kind == 0:
                junk = bytes(frame[: rng.randrange(1, len(frame))])
            elif kind == 1:
                frame[rng.randrange(len(frame))] ^= rng.randrange(1, 256)
                junk = bytes(frame)
            else:
                junk = bytes([0xFD, rng.randrange(256), rng.choice([0, 1])]) + rng.randbytes(7)
            bridge.write(junk, 0)
            resync = trial % 2 == 0
            if resync:
                bridge.resync()
            bridge.send(*tick)
            got: list = []
            while fc.wait_readable(0.005):
                got += fc.poll()
            types = [m.get_type() for m in got]
            complete = {m.get_type() for m in tick} <= set(types)
            if resync:
                assert complete, (trial, junk.hex(), types)
            elif not complete:
                lost_without += 1
        finally:
            bridge.close()
            fc.close()
    assert lost_without > 10  # without it, the junk eats frames that follow it


def test_link_budget_is_refused_above_90_percent_of_the_baud_rate(tmp_path, capsys):
    cable = PtyCable(baud=115200)
    try:
        code, _, err = run_cli(
            capsys, "hil", "--port", cable.a, "--baud", "115200", "--out", str(tmp_path / "x.mcap")
        )
    finally:
        cable.close()
    assert code == 2
    assert err.count("\n") == 1 and "above 90 %" in err
    assert not (tmp_path / "x.mcap").exists()


def test_link_budget_counts_the_frames_the_spec_defines():
    # MAVLink 2 frame: 10 header + payload (trailing zeros dropped) + 2 CRC (+ 13 signed).
    # Payloads from the common dialect's field lists: HIL_SENSOR 65, ending in
    # fields_updated = 0x00001FFF (little endian) and id = 0: 62 on the wire, a 74-byte
    # frame as DESIGN.md says; ATTITUDE_QUATERNION 32 (+16 zero extension), LOCAL_POSITION_NED
    # 28, HIL_STATE_QUATERNION 64, HIL_GPS 36 (+3 zero extension), DEBUG_FLOAT_ARRAY 20
    # + 4 values and the mask (5 floats) = 40, HEARTBEAT 9, HIL_ACTUATOR_CONTROLS 81,
    # NAMED_VALUE_INT 18 (its name "VSQP_RACK" ends in one zero byte) = 17, one per VSQP_REF.
    rates = LinkRates(sensor_hz=500, truth_hz=10, gps_hz=10, reference_hz=10, heartbeat_hz=1)
    per_tick = (62 + 12) + (32 + 12) + (28 + 12)
    to_fc = per_tick * 500 + (64 + 12) * 10 + (36 + 12) * 10 + (40 + 12) * 10 + (9 + 12)
    from_fc = (81 + 12) * 500 + (17 + 12) * 10 + (9 + 12)
    b = link_budget(rates, 4, 921600)
    assert b.to_fc_bytes_s == to_fc and b.from_fc_bytes_s == from_fc
    assert b.load == pytest.approx(to_fc / 92160)
    signed = link_budget(rates, 4, 921600, signed=True)
    assert signed.to_fc_bytes_s == to_fc + 13 * (3 * 500 + 10 + 10 + 10 + 1)
    assert link_budget(rates, 4, None).load == 0.0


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
    assert proc.stderr is not None
    return hil, " ".join(proc.stderr.read().split())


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
    said = " ".join(proc.stderr.read().split())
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

    def on_reference(m):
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
    # four new references (the repeated step is not new), each lost once
    assert fc.counters.reference_resent == (4 if lose else 0)
    assert fc.counters.resent == 0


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
    settings = HilSettings(timeout_s=0.2, failsafe=policy, hold_s=0.1, connect_timeout_s=3)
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


def test_a_flight_controller_that_restarts_mid_run_is_rearmed_and_the_log_is_complete(
    tmp_path,
):
    port = free_udp_port()
    af = default_airframe()
    seq = Sequence("long-yaw", 5.0, (Step("r_dot", 1.0, 1.0, 3.0),))
    configs = {ControllerKind.ANDI: ControllerConfig(LawConfig(kind=ControllerKind.ANDI))}
    session = LoopbackSession(af, default_airframe_text(), seq, configs, tmp_path / "r.mcap")
    options = HilOptions(f"udpout:127.0.0.1:{port}", settings=HilSettings(timeout_s=0.3))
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


# -- signing --------------------------------------------------------------------------
def test_key_files_a_user_can_get_wrong_are_one_clear_line(tmp_path):
    import hashlib

    from vsqp_link.errors import LinkError

    hexkey, phrase = tmp_path / "hex", tmp_path / "phrase"
    hexkey.write_text(bytes(range(32)).hex() + "\n")
    phrase.write_text("correct horse\n")
    assert load_signing_key(hexkey) == bytes(range(32))
    assert load_signing_key(phrase) == hashlib.sha256(b"correct horse").digest()
    empty, binary = tmp_path / "empty", tmp_path / "binary"
    empty.write_text("\n")
    binary.write_bytes(b"\xff\xfe\x00")
    for path, match in (
        (empty, "is empty"),
        (binary, "not a text file"),
        (tmp_path / "missing", "No such file or directory"),
    ):
        with pytest.raises(LinkError, match=match) as info:
            load_signing_key(path)
        assert "\n" not in str(info.value) and "Errno" not in str(info.value)


def test_signed_frames_are_accepted_with_the_key_and_rejected_without():
    key, other = bytes(range(32)), bytes(range(1, 33))
    for bridge_key, fc_key, accepted in [
        (key, key, True),
        (None, key, False),  # unsigned to a signed receiver
        (other, key, False),  # wrongly signed
    ]:
        bridge, fc = link_pair(bridge_key, fc_key)
        bridge.send(bridge.mav.heartbeat_encode(6, 8, 0, 0, 0))
        got = fc.poll(1.0)
        assert bool(got) is accepted
        assert fc.stats.signature_rejected == (0 if accepted else 1)
        if accepted:
            # what a signed link sends carries a signature block
            assert got[0].get_signed()


def test_hil_with_a_signing_key_against_a_signed_fc(tmp_path, capsys):
    port = free_udp_port()
    key_file = tmp_path / "key.txt"
    key_file.write_text("correct horse battery staple\n")
    wrong = tmp_path / "wrong.txt"
    wrong.write_text("another passphrase\n")
    args = ["--controller", "andi", "--json", "--sequence", "yaw-step"]
    with fc_process(f"udpin:127.0.0.1:{port}", "--signing-key", str(key_file)):
        code, out, err = run_cli(
            capsys,
            "hil",
            "--port",
            f"udpout:127.0.0.1:{port}",
            "--signing-key",
            str(key_file),
            *args,
            "--out",
            str(tmp_path / "signed.mcap"),
        )
        assert code == 0, err
        assert json.loads(out)["link"]["signature_rejected"] == 0
        frames = read_frames(tmp_path / "signed.mcap")
        parser = mavlink.MAVLink(None)
        parser.signing.secret_key = load_signing_key(key_file)
        msgs = [m for d in frames["to_fc"][:20] for m in parser.parse_buffer(d) or []]
        assert msgs and all(m.get_signed() for m in msgs)
    with fc_process(f"udpin:127.0.0.1:{port}", "--signing-key", str(key_file)):
        code, _, err = run_cli(
            capsys,
            "hil",
            "--port",
            f"udpout:127.0.0.1:{port}",
            "--signing-key",
            str(wrong),
            *args,
            "--out",
            str(tmp_path / "wrong.mcap"),
        )
    # (after "waiting for a flight controller", if it took a while to start)
    assert code == 2 and "signed with our key" in err.splitlines()[-1]


# -- bad ports ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "port, message",
    [
        ("/dev/ttyNOPE0", "does not exist"),
        ("udpin:10.255.255.1:14550", "cannot open udpin:10.255.255.1:14550"),
        ("bogus", "not a port"),
        ("udpin:127.0.0.1", "expected udpin:HOST:PORT"),
    ],
)
def test_ports_that_cannot_open_end_in_one_line(tmp_path, capsys, port, message):
    code, _, err = run_cli(capsys, "hil", "--port", port, "--out", str(tmp_path / "x.mcap"))
    assert code == 2
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


def test_a_busy_serial_port_is_reported(tmp_path, capsys):
    import serial

    cable = PtyCable()
    holder = serial.Serial(cable.a, 921600, exclusive=True)
    try:
        code, _, err = run_cli(capsys, "hil", "--port", cable.a, "--out", str(tmp_path / "x.mcap"))
    finally:
        holder.close()
        cable.close()
    assert code == 2 and "busy" in err and err.count("\n") == 1


def test_a_udp_port_another_program_listens_on_is_reported(tmp_path, capsys):
    # held as pymavlink holds it (SO_REUSEADDR), which lets a second bind share it
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        holder.bind(("127.0.0.1", port))
        for cmd in (["fc"], ["hil", "--out", str(tmp_path / "x.mcap")]):
            code, _, err = run_cli(capsys, *cmd, "--port", f"udpin:127.0.0.1:{port}")
            assert code == 2 and "the port is in use" in err and err.count("\n") == 1, cmd
    assert not (tmp_path / "x.mcap").exists()


def test_no_flight_controller_ends_with_one_line_and_no_empty_log(tmp_path, capsys):
    port = free_udp_port()
    out = tmp_path / "alone.mcap"
    code, _, err = run_cli(
        capsys,
        "hil",
        "--port",
        f"udpout:127.0.0.1:{port}",
        "--connect-timeout",
        "1.5",
        "--out",
        str(out),
    )
    assert code == 2 and "no HEARTBEAT from a flight controller" in err
    assert err.splitlines()[-1].startswith("vsqp-link: error:") and "Traceback" not in err
    assert not out.exists()  # nothing flew: no log of nothing


# -- ground-station duties ------------------------------------------------------------
def test_params_arm_and_disarm_against_fc(capsys):
    port = free_udp_port()
    url = f"udpout:127.0.0.1:{port}"
    with fc_process(f"udpin:127.0.0.1:{port}"):
        code, out, err = run_cli(capsys, "param", "list", "--port", url, "--json")
        assert code == 0, err
        values = json.loads(out)
        assert values["VSQP_LAW"] == 1 and values["VSQP_CUTOFF"] == 20
        code, out, _ = run_cli(capsys, "param", "set", "VSQP_CUTOFF", "12.5", "--port", url)
        assert code == 0 and out.strip() == "VSQP_CUTOFF 12.5"
        code, out, _ = run_cli(capsys, "param", "get", "VSQP_CUTOFF", "--port", url)
        assert out.strip() == "VSQP_CUTOFF 12.5"
        code, _, err = run_cli(capsys, "param", "set", "VSQP_FILT", "7", "--port", url)
        assert code == 2 and "kept VSQP_FILT = 1" in err
        # a negative value is sent as the value (and refused), not taken for an option
        code, _, err = run_cli(capsys, "param", "set", "VSQP_CUTOFF", "-5", "--port", url)
        assert code == 2 and "kept VSQP_CUTOFF = 12.5 (refused -5)" in err
        # a name the flight controller does not know gets no answer in MAVLink's
        # parameter protocol: its list tells the name wrong, not the link silent
        wait = ("--port", url, "--timeout", "0.5")
        code, _, err = run_cli(capsys, "param", "get", "VSQP_CUTOF", *wait)
        assert code == 2
        assert err.strip().endswith("has no parameter VSQP_CUTOF; did you mean VSQP_CUTOFF?")
        code, _, err = run_cli(capsys, "param", "set", "NOPE", "1", *wait)
        assert code == 2 and "has no parameter NOPE (`vsqp-link param list` shows its 6)" in err
        # a name param_id cannot carry is refused before anything is sent
        code, _, err = run_cli(capsys, "param", "get", "X" * 17, "--port", url)
        assert code == 2 and "has 17 characters; MAVLink's param_id holds 1 to 16" in err
        assert len(err.strip().splitlines()) == 1
        assert run_cli(capsys, "arm", "--port", url)[0] == 0
        assert run_cli(capsys, "disarm", "--port", url)[0] == 0


def test_fc_traffic_is_forwarded_to_another_ground_station(tmp_path):
    port, gcs_port = free_udp_port(), free_udp_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(0.2)
    seen: list[str] = []
    replies: list[str] = []
    stop = threading.Event()
    parser = mavlink.MAVLink(None, 200, 190)

    def listen() -> None:
        asked = False
        while not stop.is_set():
            try:
                data, addr = gcs.recvfrom(65536)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                seen.append(m.get_type())
                if m.get_type() == "PARAM_VALUE":
                    replies.append(m.param_id)
            if not asked and "HEARTBEAT" in seen:
                asked = True
                req = parser.param_request_read_encode(1, 1, b"VSQP_LAW", -1)
                gcs.sendto(bytes(req.pack(parser)), addr)

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    af = default_airframe()
    seq = Sequence("short-yaw", 3.0, (Step("r_dot", 0.5, 1.0, 1.0),))
    configs = {ControllerKind.ANDI: ControllerConfig(LawConfig(kind=ControllerKind.ANDI))}
    session = LoopbackSession(af, default_airframe_text(), seq, configs, tmp_path / "g.mcap")
    options = HilOptions(f"udpout:127.0.0.1:{port}", gcs=f"udpout:127.0.0.1:{gcs_port}")
    try:
        with fc_process(f"udpin:127.0.0.1:{port}"):
            result = run_hil(session, options)
    finally:
        stop.set()
        thread.join()
        gcs.close()
    assert result.error is None
    assert "HEARTBEAT" in seen  # the flight controller's, through the bridge
    assert "HIL_ACTUATOR_CONTROLS" not in seen  # HIL traffic stays on the HIL link
    assert any(str(r).rstrip("\x00") == "VSQP_LAW" for r in replies)


# -- real time -----------------------------------------------------------------------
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
    assert late["level"] == "warning" and late["time_s"] == pytest.approx(1.1, abs=0.01)
    # and the step statistics of it carry the note (the step started 100 ms late)
    assert main(["logs", "analyze", str(tmp_path / "rt.mcap"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["warnings"] == warned
    assert main(["logs", "analyze", str(tmp_path / "rt.mcap")]) == 0
    note = capsys.readouterr().out.split("note: ", 1)[1].splitlines()[0]
    assert f"at {warned[0]['time_s']:.3f} s: {warned[0]['message']}" in note
    assert f"`vsqp-link logs info {tmp_path / 'rt.mcap'}` lists" in note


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
    assert wall >= BUILTIN_SEQUENCES["yaw-step"].duration_s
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


def _scheduling_in_thread(priority):
    """Inside and after ``realtime_priority`` in a thread of its own (a thread's own
    scheduling: the test's thread is never made real-time)."""
    seen = {}

    def body():
        with realtime_priority(priority) as got:
            seen["got"], seen["held"] = got, got.priority
            seen["inside"] = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        seen["after"] = os.sched_getscheduler(0), got.priority

    t = threading.Thread(target=body)
    t.start()
    t.join()
    return seen


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no POSIX scheduling here")
def test_realtime_priority_is_had_or_refused_and_always_given_back():
    seen = _scheduling_in_thread(12)
    got = seen["got"]
    if got.refused is None:
        assert seen["held"] == 12 and seen["inside"] == (os.SCHED_FIFO, 12)
    else:
        assert seen["held"] == 0 and "refused" in got.refused
        assert seen["inside"][0] == os.SCHED_OTHER
    assert seen["after"] == (os.SCHED_OTHER, 0)
    assert _scheduling_in_thread(0)["inside"] == (os.SCHED_OTHER, 0)


class _SlowSink:
    """A sink that makes every tick 5 ms long (the period is 2 ms), and notes the
    thread's scheduling at each tick."""

    def __init__(self):
        self.policies = []

    def record(self, *args):
        self.policies.append(os.sched_getscheduler(0))
        time.sleep(0.005)

    def marker(self, marker):
        pass


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no POSIX scheduling here")
def test_a_real_time_loop_that_cannot_keep_up_gives_its_priority_back(tmp_path):
    af = default_airframe()
    kind = ControllerKind.ANDI
    seq = Sequence("slow", 1.0, ())
    session = LoopbackSession(
        af,
        default_airframe_text(),
        seq,
        {kind: ControllerConfig(LawConfig(kind=kind))},
        tmp_path / "slow.mcap",
        realtime=True,
    )
    sink, warnings, done = _SlowSink(), [], {}

    def fly():  # in a thread of its own: the test's thread is never made real-time
        done["result"] = run_loopback(session, extra_sinks=[sink], warn=warnings.append)

    t = threading.Thread(target=fly)
    t.start()
    t.join()
    assert done["result"].error is None
    _, events = read_topic(session.out, "/vsqp/events")
    texts = [e["message"] for e in events]
    if any("refused" in x for x in texts):
        pytest.skip("real-time priority is not permitted here")
    assert sink.policies[0] == os.SCHED_FIFO and sink.policies[-1] == os.SCHED_OTHER
    # each tick at least 5 ms for a 2 ms period: at least 3 ms behind per tick, so 0.5 s
    # behind (the drop) within 167 ticks of the 500; not at the first late tick (that
    # would take ticks of 50 ms, even on a loaded machine)
    dropped = sink.policies.index(os.SCHED_OTHER)
    assert 10 <= dropped <= 168
    (warning,) = [w for w in warnings if "priority dropped" in w]
    assert "behind the wall clock" in warning
    assert sum("real-time priority dropped" in x for x in texts) == 1


@pytest.mark.skipif(not hasattr(os, "getuid") or os.getuid() != 0, reason="needs root to drop root")
def test_realtime_priority_without_the_right_to_it_is_refused_in_one_line():
    # a process that gives up root (and its capabilities) and any rtprio limit asks for
    # real time
    code = (
        "import json, os, resource\n"
        "from vsqp_link.hil.priority import realtime_priority\n"
        "resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))\n"
        "os.setuid(65534)\n"
        "with realtime_priority(10) as s:\n"
        "    print(json.dumps([s.priority, s.refused, os.sched_getscheduler(0)]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    priority, refused, policy = json.loads(proc.stdout)
    assert priority == 0 and policy == os.SCHED_OTHER
    assert refused.startswith("SCHED_FIFO priority 10 refused") and "\n" not in refused


# -- the wire ------------------------------------------------------------------------
def test_wire_rounding_is_what_the_mavlink_round_trip_gives():
    af = default_airframe()
    wire = SingleWire(af)
    rng = np.random.default_rng(3)
    u = rng.uniform(0, 9600, size=(50, 4))
    controls = wire.controls(u)
    # pack and unpack through pymavlink: float32 on the wire
    mav = mavlink.MAVLink(None)
    for row_u, row_c in zip(u, controls, strict=True):
        msg = mav.hil_actuator_controls_encode(1, af.controls_from_pprz(row_u[None])[0], 128, 0)
        (back,) = mavlink.MAVLink(None).parse_buffer(msg.pack(mav))
        np.testing.assert_array_equal(np.array(back.controls), row_c)
    # applying the wire twice changes nothing
    once = wire.command(u)
    np.testing.assert_array_equal(wire.command(once), once)
    assert np.max(np.abs(once - u)) < 9600 * 2**-24


def test_the_bridge_listens_where_px4_connects_its_simulator_tcp(tmp_path, capsys):
    # PX4 SITL connects to its simulator on TCP 4560; here a free port, same roles
    port = free_tcp_port()
    args = ["--controller", "andi", "--json"]
    code, out, _ = run_cli(capsys, "hil", *args, "--out", str(tmp_path / "loop.mcap"))
    loopback = json.loads(out)
    with fc_process(f"tcp:127.0.0.1:{port}", idle_exit=30.0) as fc:
        code, out, err = run_cli(
            capsys,
            "hil",
            "--port",
            f"tcpin:127.0.0.1:{port}",
            *args,
            "--out",
            str(tmp_path / "tcp.mcap"),
        )
        # the bridge closes the connection: the flight controller ends (long before its
        # idle exit), instead of reading the dead socket in a loop
        t0 = time.monotonic()
        fc.wait(timeout=10)
        ended_s = time.monotonic() - t0
        fc_out, fc_err = fc.stdout.read(), fc.stderr.read()
    assert code == 0, err
    assert_same_results(loopback["results"], json.loads(out)["results"])
    assert fc.returncode == 0 and ended_s < 5
    assert "the other side closed the connection" in fc_err
    assert fc_out == "" and "pymavlink" not in fc_err  # (its prints went to stdout)


PLAN = """name = "mixed"
controllers = ["andi", "indi"]
order = "random"
seed = 4
repetitions = 2
lead = "0.5 s"
rest = "0.5 s"

[[segments]]
kind = "doublet"
axis = "q_dot"
amplitude = "3 rad/s^2"
duration = "400 ms"

[[segments]]
kind = "step"
name = "yaw"
axis = "r_dot"
amplitude = "1 rad/s^2"
duration = "500 ms"

[[segments]]
kind = "ramp"
axis = "a_z"
amplitude = "-0.5 m/s^2"
duration = "300 ms"

[[segments]]
kind = "step"
axis = "roll"
amplitude = "5 deg"
duration = "400 ms"
"""


def _markers(path: Path) -> list[tuple]:
    _, msgs = read_topic(path, "/vsqp/markers")
    return [
        (
            m["timestamp"]["sec"],
            m["timestamp"]["nsec"],
            m["kind"],
            m["controller"],
            m["axis"],
            m["amplitude"],
            m["note"],
        )
        for m in msgs
    ]


def test_a_sequence_file_gives_the_same_markers_in_loopback_and_against_fc(tmp_path, capsys):
    plan = tmp_path / "mixed.toml"
    plan.write_text(PLAN)
    port = free_udp_port()
    loop_log, hil_log = tmp_path / "loop.mcap", tmp_path / "hil.mcap"
    code, out, err = run_cli(capsys, "hil", "-s", str(plan), "--json", "--out", str(loop_log))
    assert code == 0, err
    loopback = json.loads(out)
    with fc_process(f"udpin:127.0.0.1:{port}"):
        code, out, err = run_cli(
            capsys,
            "hil",
            "-s",
            str(plan),
            "--port",
            f"udpout:127.0.0.1:{port}",
            "--json",
            "--out",
            str(hil_log),
        )
    assert code == 0, err
    a, b = _markers(loop_log), _markers(hil_log)
    assert a == b
    kinds = [m[2] for m in a]
    # steps on outputs are steps; doublets, ramps and outer-loop steps are segments
    assert kinds.count("step_start") == 4 and kinds.count("segment_start") == 12
    assert_same_results(loopback["results"], json.loads(out)["results"])
    # the ramp's reference changes every tick: those ticks' commands still agree
    np.testing.assert_allclose(commands(hil_log), commands(loop_log), rtol=1e-9, atol=1e-9)


def test_real_hardware_needs_a_confirmation(tmp_path, capsys):
    cable = PtyCable()
    try:
        code, _, err = run_cli(capsys, "hil", "--port", cable.a, "--out", str(tmp_path / "x.mcap"))
    finally:
        cable.close()
    assert code == 2 and "needs a confirmation" in err and "--yes" in err
    assert err.count("\n") == 2  # the budget warning, then the error
    assert not (tmp_path / "x.mcap").exists()  # asked before anything was opened or flown
