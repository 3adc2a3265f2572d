"""The VSQP MAVLink protocol (``hil/protocol.py``): the link budget."""

from __future__ import annotations

import pytest
from helpers import run_cli
from hil_peer import (
    PtyCable,
)

from vsqp_link.hil.protocol import (
    LinkRates,
    link_budget,
)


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
