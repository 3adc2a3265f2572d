"""MAVLink links (``hil/link.py``): stream resync, signing, ports that cannot open."""

from __future__ import annotations

import json
import random
import socket

import pytest
from helpers import run_cli
from hil_peer import (
    PtyCable,
    fc_process,
    free_udp_port,
    link_pair,
    read_frames,
)

from vsqp_link.hil.link import load_signing_key
from vsqp_link.hil.protocol import (
    mavlink,
)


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


@pytest.mark.slow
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


class _Waits:
    """``select.select`` as the link calls it, recording each call's timeout."""

    def __init__(self) -> None:
        import select

        self.select = select.select
        self.timeouts: list[float] = []

    def __call__(self, r, w, x, timeout):
        self.timeouts.append(timeout)
        return self.select(r, w, x, timeout)


@pytest.mark.parametrize("spin_s", [0.0, 0.004])
def test_a_wait_polls_for_its_spin_then_sleeps_the_rest(monkeypatch, spin_s):
    import vsqp_link.hil.link as link_module

    bridge, fc = link_pair()
    try:
        fc.spin_s = spin_s
        waits = _Waits()
        monkeypatch.setattr(link_module.select, "select", waits)
        assert not fc.wait_readable(0.02)  # nothing comes
        polls, sleeps = waits.timeouts[:-1], waits.timeouts[-1]
        if spin_s == 0:
            assert polls == [] and sleeps == pytest.approx(0.02)
        else:  # polled without sleeping, then slept what the spin left of the timeout
            assert len(polls) > 1 and set(polls) == {0.0}
            assert 0 < sleeps <= 0.02 - spin_s
        # bytes already there are seen by the first poll, whatever the spin
        bridge.send(bridge.mav.heartbeat_encode(6, 8, 0, 0, 0))
        waits.timeouts.clear()
        assert fc.wait_readable(0.02)
        assert waits.timeouts == ([0.0] if spin_s else [pytest.approx(0.02)])
        assert [m.get_type() for m in fc.poll()] == ["HEARTBEAT"]
        # a spin longer than the wait polls only for the wait
        fc.spin_s = 1.0
        waits.timeouts.clear()
        assert not fc.wait_readable(0.01)
        assert waits.timeouts[-1] == 0.0
    finally:
        bridge.close()
        fc.close()


def test_one_core_waits_asleep_and_a_negative_spin_is_refused(monkeypatch, capsys):
    import vsqp_link.hil.priority as priority
    from vsqp_link.errors import ConfigError
    from vsqp_link.hil.mavlink_fc import HilSettings

    monkeypatch.setattr(priority.os, "sched_getaffinity", lambda pid: {0})
    assert priority.default_spin_s() == 0.0 and HilSettings().spin_s == 0.0
    monkeypatch.setattr(priority.os, "sched_getaffinity", lambda pid: {0, 1})
    assert HilSettings().spin_s == priority.SPIN_S > 0
    with pytest.raises(ConfigError, match="spin_s"):
        HilSettings(spin_s=-1e-3)
    code, _, err = run_cli(capsys, "fc", "--port", "udpin:127.0.0.1:9", "--spin-us", "-5")
    assert code != 0 and "--spin-us" in err


def test_a_peer_slower_than_the_spin_is_waited_for_asleep(monkeypatch):
    # a peer in real time sends a period later: after one such wait, the next sleeps
    # at once; an answer within the spin again (lockstep) brings the polling back
    import threading

    import vsqp_link.hil.link as link_module

    bridge, fc = link_pair()
    try:
        fc.spin_s = 0.004
        heartbeat = bridge.mav.heartbeat_encode(6, 8, 0, 0, 0)
        later = threading.Timer(0.05, lambda: bridge.send(heartbeat))
        later.start()
        assert fc.wait_readable(5.0)  # found asleep, 50 ms on: longer than the spin
        later.join()
        fc.poll()
        waits = _Waits()
        monkeypatch.setattr(link_module.select, "select", waits)
        assert not fc.wait_readable(0.01)
        assert waits.timeouts == [pytest.approx(0.01)]  # no poll: asleep at once
        bridge.send(heartbeat)  # an answer at once
        assert fc.wait_readable(0.01)
        fc.poll()
        waits.timeouts.clear()
        assert not fc.wait_readable(0.01)
        assert len(waits.timeouts) > 1 and waits.timeouts[0] == 0.0  # polling again
    finally:
        bridge.close()
        fc.close()
