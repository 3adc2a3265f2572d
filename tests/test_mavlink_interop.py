"""Our MAVLink frames against an independent implementation: node-mavlink (npm).

node-mavlink reads the frames a HIL session sends (signed and unsigned) and agrees
with pymavlink's decoding field by field; we read the frames node-mavlink writes.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hil_peer import link_pair

from vsqp_link.hil.link import load_signing_key
from vsqp_link.hil.protocol import LinkRates, SensorMessages, mavlink, reference_ack
from vsqp_link.signals import NavigationSample, Reference

INTEROP = Path(__file__).parent / "interop"
pytestmark = [
    pytest.mark.interop,
    pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed"),
    pytest.mark.skipif(
        not (INTEROP / "node_modules" / "node-mavlink").is_dir(),
        reason="node-mavlink is not installed (npm install --prefix tests/interop)",
    ),
]

PASSPHRASE = "correct horse battery staple"


def node(mode: str, path: Path, passphrase: str | None = None) -> dict:
    args = ["node", str(INTEROP / "mavlink_peer.mjs"), mode, str(path)]
    if passphrase is not None:
        args.append(passphrase)
    done = subprocess.run(args, capture_output=True, text=True, timeout=60, check=True)
    return json.loads(done.stdout) if mode == "read" else {}


def _tick_frames(signing_key: bytes | None) -> tuple[bytes, list]:
    """Ten ticks of the bridge's messages, as a bridge link packs them."""
    bridge, _ = link_pair(bridge_key=signing_key)
    builder = SensorMessages(bridge.mav, LinkRates(sensor_hz=500, truth_hz=500, gps_hz=500))
    rng = np.random.default_rng(7)
    frames, msgs = [], []
    for k in range(10):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        row = (
            rng.normal(size=3).tolist(),
            rng.normal(size=3).tolist(),
            q.tolist(),
            rng.normal(size=3).tolist(),
            rng.normal(size=3).tolist(),
            rng.normal(size=3).tolist(),
            rng.normal(size=3).tolist(),
        )
        navigation = NavigationSample(
            mag_gauss=rng.normal(size=(1, 3)),
            pressure_hpa=rng.uniform(900, 1100, size=1),
            pressure_altitude_m=rng.uniform(0, 500, size=1),
            temperature_c=rng.uniform(-10, 40, size=1),
            latitude_deg=rng.uniform(-89, 89, size=1),
            longitude_deg=rng.uniform(-179, 179, size=1),
            gps_altitude_m=rng.uniform(0, 500, size=1),
            gps_velocity_ned_m_s=rng.normal(size=(1, 3)),
        )
        for m in builder.tick(1_000_000 + 2000 * k, row, navigation):
            frames.append(bridge.pack(m))
            msgs.append(m)
    return b"".join(frames), msgs


_FIELDS = {
    "HIL_SENSOR": [
        ("time_usec", "timeUsec"),
        ("xacc", "xacc"),
        ("zgyro", "zgyro"),
        ("xmag", "xmag"),
        ("abs_pressure", "absPressure"),
        ("fields_updated", "fieldsUpdated"),
    ],
    "ATTITUDE_QUATERNION": [
        ("time_boot_ms", "timeBootMs"),
        ("q1", "q1"),
        ("q4", "q4"),
        ("yawspeed", "yawspeed"),
    ],
    "LOCAL_POSITION_NED": [("x", "x"), ("z", "z"), ("vz", "vz")],
    "HIL_STATE_QUATERNION": [("lat", "lat"), ("alt", "alt"), ("vz", "vz"), ("zacc", "zacc")],
    "HIL_GPS": [("lat", "lat"), ("lon", "lon"), ("vd", "vd"), ("fix_type", "fixType")],
}


def test_node_mavlink_reads_our_frames_as_pymavlink_does(tmp_path):
    data, _ = _tick_frames(None)
    path = tmp_path / "ours.bin"
    path.write_bytes(data)
    theirs = node("read", path)
    ours = mavlink.MAVLink(None).parse_buffer(data)
    assert theirs["crcErrors"] == 0
    assert len(theirs["packets"]) == len(ours) == 10 * 5
    for mine, other in zip(ours, theirs["packets"], strict=True):
        assert other["name"] == mine.get_type()
        assert (other["sysid"], other["compid"], other["seq"]) == (
            mine.get_srcSystem(),
            mine.get_srcComponent(),
            mine.get_seq(),
        )
        assert not other["signed"]
        for py_name, js_name in _FIELDS[mine.get_type()]:
            assert float(other["fields"][js_name]) == float(getattr(mine, py_name)), py_name


def test_node_mavlink_reads_our_reference_and_its_acknowledgement(tmp_path):
    bridge, fc = link_pair()
    builder = SensorMessages(bridge.mav, LinkRates())
    values = np.array([-9.81, 0.5, -0.25, 1.0])
    reference = Reference(
        values, np.array([False, True, False, True]), np.full(6, 0.125), np.ones(6, bool)
    )
    ref = builder.reference(1_002_000, reference)
    data = bridge.pack(ref) + fc.pack(reference_ack(fc.mav, ref))
    path = tmp_path / "reference.bin"
    path.write_bytes(data)
    theirs = node("read", path)
    assert theirs["crcErrors"] == 0
    sent, acked = theirs["packets"]
    assert sent["name"] == "DEBUG_FLOAT_ARRAY" and acked["name"] == "NAMED_VALUE_INT"
    f = sent["fields"]
    assert f["name"].rstrip("\x00") == "VSQP_REF" and int(f["arrayId"]) == ref.array_id
    assert int(f["timeUsec"]) == 1_002_000
    # values, the mask (bits 1 and 3, then all six outer-loop bits) and the outer loop
    expected = [*values.astype(np.float32), float(0b1111111010), *[0.125] * 6]
    assert [float(x) for x in f["data"][:11]] == [float(x) for x in expected]
    g = acked["fields"]
    assert g["name"].rstrip("\x00") == "VSQP_RACK" and int(g["value"]) == ref.array_id
    assert int(g["timeBootMs"]) == 1002 and acked["sysid"] == 1


def test_node_mavlink_checks_our_signatures(tmp_path):
    key_file = tmp_path / "key.txt"
    key_file.write_text(PASSPHRASE)
    data, _ = _tick_frames(load_signing_key(key_file))
    path = tmp_path / "signed.bin"
    path.write_bytes(data)
    good = node("read", path, PASSPHRASE)["packets"]
    assert len(good) == 50 and all(p["signed"] and p["valid"] for p in good)
    bad = node("read", path, "not the passphrase")["packets"]
    assert all(p["signed"] and not p["valid"] for p in bad)


def _parse(data: bytes, key: bytes | None):
    _, fc = link_pair(fc_key=key)
    # feed the bytes as if they came from the link
    return fc._parse(data), fc.stats


def test_we_read_node_mavlink_frames_unsigned_and_signed(tmp_path):
    plain, signed = tmp_path / "plain.bin", tmp_path / "signed.bin"
    node("write", plain)
    node("write", signed, PASSPHRASE)
    key_file = tmp_path / "key.txt"
    key_file.write_text(PASSPHRASE)
    key = load_signing_key(key_file)

    msgs, stats = _parse(plain.read_bytes(), None)
    assert [m.get_type() for m in msgs] == ["HIL_ACTUATOR_CONTROLS"] * 5
    for i, m in enumerate(msgs):
        assert m.time_usec == 1000 + 2000 * i
        assert list(m.controls[:4]) == [0.125 * (j + 1) + 0.0625 * i for j in range(4)]
        assert m.mode == 129 and m.get_srcSystem() == 1
    assert stats.crc_errors == 0

    msgs, stats = _parse(signed.read_bytes(), key)
    assert len(msgs) == 5 and all(m.get_signed() for m in msgs)
    assert stats.signature_rejected == 0
    # with another key, and unsigned frames to a signed link: rejected, counted
    msgs, stats = _parse(signed.read_bytes(), bytes(32))
    assert msgs == [] and stats.signature_rejected == 5
    msgs, stats = _parse(plain.read_bytes(), key)
    assert msgs == [] and stats.signature_rejected == 5
