"""PX4 flown by the bridge: parameters for its control allocation and gains
(``px4_params``), ``param load``, and sequences through offboard setpoints, against
stand-ins written from PX4 v1.16's source (``tests/px4_peer.py``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from helpers import run_cli
from hil_peer import fc_process, free_tcp_port, free_udp_port
from px4_peer import (
    COMMANDER_LOOP_US,
    COMMANDER_STATE_US,
    MAIN_OFFBOARD,
    Px4OffboardPeer,
    Px4SitlPeer,
    control_mode_publications,
    px4_custom_mode,
    rate_controller_follows,
)
from scipy import signal

from vsqp_link.airframe import GRAVITY_M_S2, default_airframe, parse_airframe
from vsqp_link.errors import ConfigError
from vsqp_link.hil import offboard
from vsqp_link.hil.protocol import mavlink
from vsqp_link.logs.reader import read_topic
from vsqp_link.logs.schemas import SCHEMAS
from vsqp_link.px4_params import (
    MAV_PARAM_TYPE_INT32,
    parse_params,
    px4_allocation,
    px4_parameters,
    write_params,
)


def _ring(n: int) -> str:
    """An airframe of ``n`` motors on a ring, spinning in turn, channels reversed."""
    motors = []
    for i in range(n):
        a = math.radians(360 / n * i + 180 / n)
        motors.append(
            f"""
[[motors]]
name = "m{i}"
channel = {n - 1 - i}
position_m = [{0.4 * math.cos(a):.6f}, {0.4 * math.sin(a):.6f}, -0.05]
yaw_sign = {1 if i % 2 else -1}
thrust_n_per_pprz = 1.2e-3
yaw_torque_nm_per_pprz = 0.03e-3
prop_inertia_nm_per_pprz_s = 1e-6
corner_frequency_rad_s = {30 + 5 * (i % 2)}
"""
        )
    head = 'name = "ring"\nmass_kg = 3.0\ninertia_kg_m2 = [0.05, 0.05, 0.09]\n'
    return head + "control_rate_hz = 250.0\n" + "".join(motors)


HEXA = (Path(__file__).parents[1] / "docs" / "examples" / "hexa.toml").read_text()
"""The example of a second airframe (docs/px4.md): an X hexacopter."""


def _params(airframe) -> dict[str, float]:
    return {p.name: p.value for p in px4_parameters(airframe)}


@pytest.mark.parametrize("text", [None, HEXA], ids=["vsqp", "hexa"])
def test_the_parameter_file_round_trips(text):
    af = default_airframe() if text is None else parse_airframe(text)
    params = px4_parameters(af)
    back = parse_params(write_params(params, "a title"), "x.params")
    assert [(p.name, p.type) for p in back] == [(p.name, p.type) for p in params]
    for a, b in zip(params, back, strict=True):
        assert np.float32(a.value) == np.float32(b.value), a.name
    # every derived value says where it comes from, in a comment QGroundControl skips
    assert "# MPC_THR_HOVER: weight" in write_params(params)


@pytest.mark.parametrize("text", [None, HEXA], ids=["vsqp", "hexa"])
def test_the_allocation_is_the_airframes_effectiveness(text):
    """PX4's effectiveness from the generated CA_ROTORn_* (its formula, written here
    again) equals the airframe's own F_u scaled to commands 0..1; PX4's hover thrust
    gives the airframe's own hover trim."""
    af = default_airframe() if text is None else parse_airframe(text)
    p = _params(af)
    n = int(p["CA_ROTOR_COUNT"])
    assert n == af.n_actuators
    e = np.zeros((6, n))
    for i in range(n):
        pos = np.array([p[f"CA_ROTOR{i}_P{k}"] for k in "XYZ"])
        axis = np.array([p[f"CA_ROTOR{i}_A{k}"] for k in "XYZ"])
        ct, km = p[f"CA_ROTOR{i}_CT"], p[f"CA_ROTOR{i}_KM"]
        e[:3, i] = ct * np.cross(pos, axis) - ct * km * axis
        e[3:, i] = ct * axis
    span = np.array([m.max_pprz - m.min_pprz for m in af.motors])
    # a_z = F_z / m; p_dot, q_dot, r_dot = moment / J (the static part of F_u)
    np.testing.assert_allclose(e[5] / af.mass_kg / span, af.F_u[0], rtol=1e-6)
    for j in range(3):
        np.testing.assert_allclose(
            e[j] / af.inertia_kg_m2[j] / span, af.F_u[j + 1], rtol=1e-6, atol=1e-12
        )
    # the motor channels: output c+1 runs motor i when the airframe says channel c
    for i, c in enumerate(af.channels):
        assert p[f"PWM_MAIN_FUNC{c + 1}"] == 101 + i
    assert sum(1 for k, v in p.items() if k.startswith("PWM_MAIN_FUNC") and v) == n
    # hover: the normalised collective times PX4's mix gives the airframe's trim
    alloc = px4_allocation(af)
    np.testing.assert_allclose(alloc.effectiveness, e, rtol=1e-6)
    hover = alloc.mix[:, 5] * -p["MPC_THR_HOVER"]
    np.testing.assert_allclose(hover * span, af.hover_trim, rtol=1e-6)
    assert np.sum(-e[5] * hover) == pytest.approx(af.mass_kg * GRAVITY_M_S2)


@pytest.mark.parametrize("axis, j", [("ROLL", 0), ("PITCH", 1), ("YAW", 2)])
def test_the_rate_loops_cross_over_below_the_motors_with_margin(axis, j):
    """Each rate loop with the generated gains, on the axis' plant (normalised torque to
    body rate, through the slowest acting motor's first order): it crosses over at a
    quarter of that motor's corner, with 60 degrees of phase margin or more."""
    af = default_airframe()
    p = _params(af)
    alloc = px4_allocation(af)
    b = alloc.torque_per_unit_nm[j] / af.inertia_kg_m2[j]
    wm = float(af.eps_y[j + 1])
    k = p[f"MC_{axis}RATE_K"]
    for name in ("P", "I", "D", "FF"):
        assert p[f"MC_{axis}RATE_{name}"] >= 0
    assert 0.01 <= k <= 5.0 and p[f"MC_{axis}RATE_P"] <= 0.6  # PX4's documented ranges
    kp, ki = k * p[f"MC_{axis}RATE_P"], k * p[f"MC_{axis}RATE_I"]
    # L(s) = (kp s + ki) / s * b / (s (s / wm + 1))
    loop = signal.TransferFunction([kp * b, ki * b], np.polymul([1, 0, 0], [1 / wm, 1]))
    w = np.logspace(-1, 3, 20000)
    _, h = signal.freqresp(loop, w)
    cross = w[np.argmin(np.abs(np.abs(h) - 1))]
    assert cross == pytest.approx(wm / 4, rel=0.1)
    margin = 180 + np.degrees(np.angle(h[np.argmin(np.abs(np.abs(h) - 1))]))
    assert margin > 60
    closed = signal.TransferFunction(loop.num, np.polyadd(loop.den, loop.num))
    assert np.all(np.real(closed.poles) < 0)


def test_an_airframe_or_target_px4_cannot_take_is_refused():
    with pytest.raises(ConfigError, match="13 motors; PX4's CA_ROTOR_COUNT takes at most 12"):
        px4_parameters(parse_airframe(_ring(13)))
    with pytest.raises(ConfigError, match="target 'x'"):
        px4_parameters(default_airframe(), "x")


def test_a_bad_parameter_line_is_named():
    with pytest.raises(ConfigError, match=r"^f.params:2: expected 5 columns"):
        parse_params("# c\n1\t1\tMPC_XY_P\n", "f.params")
    with pytest.raises(ConfigError, match=r"^f.params:2: MPC_XY_P again \(first on line 1\)"):
        parse_params("1 1 MPC_XY_P 1 9\n1 1 MPC_XY_P 2 9\n", "f.params")
    with pytest.raises(ConfigError, match="not a number"):
        parse_params("1 1 MPC_XY_P x 9\n", "f.params")


def test_px4_params_writes_the_file(tmp_path, capsys):
    out = tmp_path / "vsqp.params"
    code, _, err = run_cli(capsys, "airframe", "px4-params", "-o", str(out), "--target", "hitl")
    assert code == 0, err
    names = {p.name: p for p in parse_params(out.read_text())}
    assert names["HIL_ACT_FUNC1"].value == 101 and names["HIL_ACT_FUNC1"].type == 6
    assert "PWM_MAIN_FUNC1" not in names


def test_param_load_reports_what_the_fc_refused_and_does_not_know(tmp_path, capsys):
    port = free_udp_port()
    url = f"udpout:127.0.0.1:{port}"
    f = tmp_path / "mine.params"
    f.write_text(
        "# a QGroundControl file\n"
        "1\t1\tVSQP_CUTOFF\t12.5\t9\n"  # taken
        "1\t1\tVSQP_FILT\t7\t9\n"  # refused: the fc keeps 1 (its filter forms are 0, 1)
        f"1\t1\tVSQP_LAW\t2\t{MAV_PARAM_TYPE_INT32}\n"  # refused: the fc's is REAL32
        "1\t1\tVSQP_CUTOF\t3\t9\n"  # unknown
    )
    with fc_process(f"udpin:127.0.0.1:{port}"):
        code, out, err = run_cli(capsys, "param", "load", str(f), "--port", url, "--json")
        code2, out2, _ = run_cli(capsys, "param", "get", "VSQP_CUTOFF", "--port", url)
    assert code == 1, err
    doc = json.loads(out)
    assert doc["taken"] == ["VSQP_CUTOFF"] and doc["unknown"] == ["VSQP_CUTOF"]
    assert doc["did_you_mean"] == {"VSQP_CUTOF": "VSQP_CUTOFF"}
    assert set(doc["refused"]) == {"VSQP_FILT", "VSQP_LAW"}
    assert "kept VSQP_FILT = 1" in doc["refused"]["VSQP_FILT"]
    assert doc["refused"]["VSQP_LAW"] == "type INT32 in the file, REAL32 on the flight controller"
    assert code2 == 0 and out2.strip() == "VSQP_CUTOFF 12.5"  # read back by another command


_SHORT = """
name = "px4-short"
lead = "1 s"
rest = "0.5 s"
[[segments]]
kind = "arm"
[[segments]]
kind = "hold"
duration = "2.5 s"
[[segments]]
kind = "takeoff"
height = "1.5 m"
duration = "2 s"
[[segments]]
kind = "hold"
duration = "1 s"
[[segments]]
kind = "step"
axis = "r"
amplitude = "10 deg/s"
duration = "1 s"
[[segments]]
kind = "hold"
duration = "1 s"
[[segments]]
kind = "land"
duration = "3 s"
[[segments]]
kind = "disarm"
"""


def _fly(tmp_path, capsys, period_us=None, monkeypatch=None, sequence=_SHORT, as_json=True):
    seq = tmp_path / "short.toml"
    seq.write_text(sequence)
    port, pilot = free_tcp_port(), free_udp_port()
    sitl = Px4SitlPeer(port, armed_controls=[0.1] * 4 + [0.0] * 12)
    peer = Px4OffboardPeer(sitl, pilot)
    if period_us is not None:
        monkeypatch.setattr(offboard, "SETPOINT_PERIOD_US", period_us)
    sitl.start()
    peer.start()
    try:
        code, out, err = run_cli(
            capsys, "hil", "--port", f"tcpin:127.0.0.1:{port}", "-s", str(seq),
            "--offboard", f"udpin:127.0.0.1:{pilot}", *(["--json"] if as_json else []),
            "--out", str(tmp_path / "short.mcap"),
        )  # fmt: skip
    finally:
        rep = peer.stop()
        sitl.stop()
    return code, out, err, rep, sitl.report()


def test_a_px4_sequence_streams_offboard_setpoints_within_px4s_rule(tmp_path, capsys):
    code, out, err, rep, sitl = _fly(tmp_path, capsys)
    assert code == 0, err
    offboard_mode = px4_custom_mode(MAIN_OFFBOARD)
    # offboard from the switch to the land command, never lost
    assert rep.left_offboard_us is None
    switched = next(t for t, m in rep.modes if m == offboard_mode)
    landed = next(t for t, c, _ in rep.commands if c == mavlink.MAV_CMD_NAV_LAND)
    # (read on the stand-in's clock: up to a few ticks after they were sent)
    assert 1.0e6 < switched < 2.0e6 and 8.5e6 <= landed < 8.6e6
    # the stream starts at the arm segment and ends at the land segment, a setpoint
    # every 50 ms of PX4's clock, as stamped (on the 4 ms ticks): far within
    # COM_OF_LOSS_T, which the stand-in kept on its clock as it read them (above)
    sent = np.array([ms * 1000 for _, _, _, ms in rep.setpoints])
    assert sent[-1] < landed
    assert sent[0] == 1_004_000  # (PX4's first step is at one tick: 4 ms, not 0)
    gaps = np.diff(sent)
    assert gaps.max() <= offboard.SETPOINT_PERIOD_US + 4000
    assert gaps.mean() == pytest.approx(offboard.SETPOINT_PERIOD_US, rel=0.02)
    # the commands, each accepted: offboard, arm, land (PX4 then disarmed by itself)
    results = [(c, r) for _, c, r in rep.commands]
    assert results[:2] == [
        (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED),
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED),
    ]
    land = results.index((mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_ACCEPTED))
    # after it, at most the disarm segment's own (when PX4's 1 Hz heartbeat had not yet
    # said it disarmed itself)
    assert results[land + 1 :] in ([], [(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)])
    assert not sitl.armed
    # position holds before and after the step, at 1.5 m above where it armed (z up is
    # negative); during the step, body rates: yaw 10 deg/s, PX4's hover thrust
    af = default_airframe()
    pos = [(ms * 1000, v) for _, k, v, ms in rep.setpoints if k == "SET_POSITION_TARGET_LOCAL_NED"]
    rates = [(ms * 1000, v) for _, k, v, ms in rep.setpoints if k == "SET_ATTITUDE_TARGET"]
    assert all(v[2] == pytest.approx(-1.5) for t, v in pos if t > 3.6e6)
    assert all(v[2] == 0.0 for t, v in pos if t < 3.4e6)
    # body rates from RATE_LEAD_US before the step (6.5 s) to as long after it (7.5 s),
    # at zero but for the step's own setpoints
    lead = offboard.RATE_LEAD_US
    assert rates and all(6.5e6 - lead <= t < 7.5e6 + lead for t, _ in rates)
    assert len(rates) == pytest.approx((1e6 + 2 * lead) / offboard.SETPOINT_PERIOD_US, abs=1)
    stepped = [(t, v) for t, v in rates if v[2] != 0.0]
    assert all(6.504e6 <= t < 7.504e6 for t, _ in stepped)  # (one tick in)
    # the step's start and its end are sent on the tick they come, not on the grid
    assert stepped[0][0] == 6_504_000
    assert next(t for t, _ in rates if t > stepped[-1][0]) == 7_504_000
    assert len(stepped) == pytest.approx(20, abs=1)
    hover = _params(af)["MPC_THR_HOVER"]
    for _, (p, q, r, thrust) in rates:
        assert (p, q) == (0.0, 0.0) and thrust == pytest.approx(hover, rel=1e-6)
        assert r == 0.0 or r == pytest.approx(math.radians(10), rel=1e-6)
    # PX4's rate controller follows them from the step's start to the first setpoint
    # of its return to zero, at whatever phase commander's 2 Hz publication of the
    # control mode runs (tests/px4_peer.py)
    kinds = [(ms * 1000, k) for _, k, _, ms in rep.setpoints]
    back = next(t for t, v in rates if t > stepped[-1][0])
    for period in (COMMANDER_STATE_US, COMMANDER_STATE_US + COMMANDER_LOOP_US):
        for phase in range(0, period, 10_000):
            published = control_mode_publications(sent[0], int(landed), phase, period)
            for t in (6_500_000, *(t for t, _ in stepped), back):
                assert rate_controller_follows(kinds, t, published), (period, phase, t)
    doc = json.loads(out)
    assert doc["flight_controller"] == "px4"
    assert [s["axis"] for s in doc["results"]] == ["r"]  # a PX4 step, measured
    # the hover after the takeoff: from its end (5.5 s) to the step (6.5 s); the
    # stand-in at idle left the vehicle on the ground
    (hover,) = doc["hovers"]
    assert hover["target_m"] == 1.5 and hover["start_s"] == pytest.approx(5.5)
    assert hover["duration_s"] == pytest.approx(1.0)
    assert hover["min_altitude_m"] == hover["max_altitude_m"] == 0.0
    assert hover["max_error_m"] == 1.5
    # the log's markers of the flight, each valid by the log's own schema
    _, markers = read_topic(tmp_path / "short.mcap", "/vsqp/markers")
    check = jsonschema.Draft202012Validator(SCHEMAS["vsqp_link.Marker"]).validate
    for m in markers:
        check(m)
    kinds = [m["kind"] for m in markers]
    assert [k for k in kinds if k in ("arm", "takeoff", "land", "disarm")] == [
        "arm", "takeoff", "land", "disarm"
    ]  # fmt: skip


def test_the_steps_alone_would_be_taken_late_by_px4s_rate_controller():
    """The model of commander's 2 Hz switch the flight test holds the pilot to: a rate
    step sent with no lead (position holds until its start) is not followed at its
    start at most phases of the publication."""
    setpoints = [(t, "SET_POSITION_TARGET_LOCAL_NED") for t in range(0, 6_000_000, 50_000)]
    setpoints += [(t, "SET_ATTITUDE_TARGET") for t in range(6_000_000, 7_000_000, 50_000)]
    follows = [
        rate_controller_follows(setpoints, 6_000_000, control_mode_publications(0, 8_000_000, p))
        for p in range(0, COMMANDER_STATE_US, 10_000)
    ]
    assert not any(follows)
    later = [
        rate_controller_follows(setpoints, 6_520_000, control_mode_publications(0, 8_000_000, p))
        for p in range(0, COMMANDER_STATE_US, 10_000)
    ]
    assert all(later)  # half a second (and a setpoint) after it, whatever the phase


def test_a_rate_step_too_near_the_takeoff_is_refused_in_one_line(tmp_path, capsys):
    near = _SHORT.replace(
        'duration = "1 s"\n[[segments]]\nkind = "step"',
        'duration = "0.5 s"\n[[segments]]\nkind = "step"',
    )
    assert near != _SHORT
    code, _, err, rep, _ = _fly(tmp_path, capsys, sequence=near)
    assert code != 0 and err.count("\n") == 1
    assert "the r step at 6 s is 0.50 s after the takeoff ends" in err
    assert not rep.setpoints  # refused before anything flew


def test_an_aborted_flight_of_px4_holds_where_it_is_then_lands_and_ends_once_down(tmp_path, capsys):
    """A limit breached in the takeoff (5 s): no step flies; the pilot holds where PX4
    is for the bridge's 2 s, then lands; the run ends when PX4 has disarmed, within the
    sequence's landing segment (3 s), and says why in one line."""
    aborting = _SHORT.replace('rest = "0.5 s"', 'rest = "0.5 s"\n[limits]\nmax_time = "5 s"')
    assert aborting != _SHORT
    code, _, err, rep, sitl = _fly(tmp_path, capsys, sequence=aborting)
    assert code == 3 and err.count("\n") == 1
    assert "aborted: time 5.004 s beyond the limit 5 s" in err
    lands = [t for t, c, r in rep.commands if c == mavlink.MAV_CMD_NAV_LAND]
    assert len(lands) == 1 and 7.0e6 <= lands[0] < 7.1e6  # the abort at 5 s, 2 s of hold
    assert (mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_ACCEPTED) in [
        (c, r) for _, c, r in rep.commands
    ]
    assert not sitl.armed  # PX4 disarmed itself once down
    kinds = {k for _, k, _, _ in rep.setpoints}
    assert kinds == {"SET_POSITION_TARGET_LOCAL_NED"}  # the step (and its lead) never flew
    # before the abort, the takeoff's target (1.5 m up); after it, where PX4 is (the
    # stand-in rests at its origin)
    held = [(ms * 1000, v) for _, _, v, ms in rep.setpoints]
    assert all(v[2] == pytest.approx(-1.5) for t, v in held if 3.6e6 < t <= 5.0e6)
    assert [v[2] for t, v in held if t > 5.01e6] and all(v[2] == 0.0 for t, v in held if t > 5.01e6)
    assert held[-1][0] < lands[0]  # the stream stops with the land command
    _, markers = read_topic(tmp_path / "short.mcap", "/vsqp/markers")
    kinds = [m["kind"] for m in markers]
    assert kinds.index("abort") < kinds.index("land") and "disarm" not in kinds
    end = next(m for m in markers if m["kind"] == "run_end")
    end_s = end["timestamp"]["sec"] + end["timestamp"]["nsec"] * 1e-9
    assert lands[0] * 1e-6 + 2.0 <= end_s < lands[0] * 1e-6 + 3.0  # PX4 down, then the end


def test_sequence_check_refuses_what_the_pilot_cannot_fly_on_px4(tmp_path, capsys):
    """The checks a PX4 flight makes when it starts, made by `sequence check` too."""
    good, near, inner = tmp_path / "good.toml", tmp_path / "near.toml", tmp_path / "inner.toml"
    good.write_text(_SHORT)
    near.write_text(
        _SHORT.replace('"1 s"\n[[segments]]\nkind = "step"', '"0.2 s"\n[[segments]]\nkind = "step"')
    )
    inner.write_text(
        _SHORT.replace(
            'axis = "r"\namplitude = "10 deg/s"', 'axis = "r_dot"\namplitude = "1 rad/s^2"'
        )
    )
    code, out, _ = run_cli(capsys, "sequence", "check", str(good))
    assert code == 0 and "ok: px4-short" in out
    code, _, err = run_cli(capsys, "sequence", "check", str(near))
    assert code != 0 and err.count("\n") == 1
    assert "the r step at 5.7 s is 0.20 s after the takeoff ends" in err
    code, _, err = run_cli(capsys, "sequence", "check", str(inner))
    assert code != 0 and "steps r_dot: PX4 is stepped in body rates" in err


def test_a_disarm_segment_while_px4_is_landing_still_leaves_it_to_disarm_itself(tmp_path, capsys):
    """PX4 refuses a disarm until it is down (the stand-in: 2 s after the land command);
    a landing segment of 1 s brings the disarm segment first: no disarm is sent."""
    quick = _SHORT.replace('kind = "land"\nduration = "3 s"', 'kind = "land"\nduration = "1 s"')
    assert quick != _SHORT
    code, _, err, rep, _ = _fly(tmp_path, capsys, sequence=quick)
    assert code == 0, err
    disarms = [c for _, c, _ in rep.commands if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert len(disarms) == 1  # the arming only
    _, events = read_topic(tmp_path / "short.mcap", "/vsqp/events")
    assert any("landing still" in m["message"] for m in events)


def test_a_stream_slower_than_px4_allows_ends_the_flight_in_one_line(tmp_path, capsys, monkeypatch):
    code, _, err, rep, _ = _fly(tmp_path, capsys, 1_500_000, monkeypatch)
    assert rep.left_offboard_us is not None
    assert code != 0 and err.count("\n") == 1 and "PX4 left offboard" in err
    assert (tmp_path / "short.mcap").exists()  # what was recorded is kept


def test_the_hover_window_runs_from_the_takeoffs_end_to_the_next_step_or_landing():
    from vsqp_link.timeline import Action, Step, Timeline

    up = Action(2.0, "takeoff", 3.0, 4.0)
    down = Action(20.0, "land", 0.0, 5.0)
    with_step = Timeline("a", 30.0, (Step("r", 0.1, 12.0, 1.0),), actions=(up, down))
    assert with_step.hover_window() == (3.0, 6.0, 12.0)
    assert Timeline("b", 30.0, actions=(up, down)).hover_window() == (3.0, 6.0, 20.0)
    assert Timeline("c", 30.0, actions=(up,)).hover_window() == (3.0, 6.0, 30.0)
    assert Timeline("d", 30.0, actions=(Action(1.0, "arm"),)).hover_window() is None
    assert Timeline("e", 6.0, actions=(up,)).hover_window() is None  # no time left


def test_an_abort_before_px4_is_armed_lands_nothing(tmp_path, capsys):
    """Before the arm segment (at 1 s) there is nothing to land: the bridge's hold of
    2 s, and the end."""
    aborting = _SHORT.replace('rest = "0.5 s"', 'rest = "0.5 s"\n[limits]\nmax_time = "0.5 s"')
    code, _, err, rep, sitl = _fly(tmp_path, capsys, sequence=aborting)
    assert code == 3 and err.count("\n") == 1 and "aborted: time" in err
    assert not rep.commands and not rep.setpoints and not sitl.armed
    _, markers = read_topic(tmp_path / "short.mcap", "/vsqp/markers")
    assert [m["kind"] for m in markers] == ["run_start", "abort", "run_end"]
    end = markers[-1]["timestamp"]
    assert end["sec"] + end["nsec"] * 1e-9 == pytest.approx(2.504, abs=0.005)


def test_a_hold_in_a_rate_step_sends_zero_rates_until_px4_can_switch_then_holds_there():
    """An abort mid-step: PX4 follows its last rate setpoint until commander's next
    publication of the control mode, so the pilot sends rates at zero at once, for
    RATE_LEAD_US, then the position PX4 had at the abort."""
    from hil_peer import link_pair

    from vsqp_link.signals import Reference
    from vsqp_link.timeline import Step

    ours, theirs = link_pair()
    step = Step("r", math.radians(10), 1.0, 2.0)
    pilot = offboard.Px4Pilot(ours, default_airframe(), steps=[step])
    pilot.streaming, pilot.position_ned, pilot.yaw_rad = True, np.array([1.0, 2.0, -3.0]), 0.5
    outer, active = np.zeros(6), np.zeros(6, dtype=bool)
    outer[5], active[5] = step.amplitude, True
    stepping = Reference(np.zeros(4), np.zeros(4, dtype=bool), outer, active)
    hover = Reference(np.zeros(4), np.zeros(4, dtype=bool))
    for t in range(1_000_000, 1_500_000, 4000):
        pilot.tick(t, stepping)
    pilot.position_ned = np.array([1.5, 2.5, -3.5])  # where PX4 is at the abort
    pilot.hold(1_500_000)
    for t in range(1_500_000, 3_000_000, 4000):
        pilot.tick(t, hover)
    sent = [m for m in theirs.poll(0.2) if m.get_type().startswith("SET_")]
    after = [m for m in sent if m.time_boot_ms >= 1500]
    assert after[0].get_type() == "SET_ATTITUDE_TARGET" and after[0].time_boot_ms == 1500
    rates = [m for m in after if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert all(m.body_yaw_rate == 0.0 for m in rates)
    assert max(m.time_boot_ms for m in rates) < 1500 + offboard.RATE_LEAD_US // 1000
    held = [m for m in after if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert held[0].time_boot_ms == 1500 + offboard.RATE_LEAD_US // 1000  # at once, then
    assert all((m.x, m.y, m.z) == (1.5, 2.5, -3.5) for m in held)
    assert all(m.get_type() == "SET_ATTITUDE_TARGET" for m in sent if m.time_boot_ms < 1500)
    ours.close()
    theirs.close()


def test_a_command_px4_never_acknowledges_ends_the_flight_after_six_tries():
    from hil_peer import link_pair

    from vsqp_link.errors import LinkError
    from vsqp_link.signals import Reference

    ours, theirs = link_pair()
    pilot = offboard.Px4Pilot(ours, default_airframe())
    hover = Reference(default_airframe().hover_outputs, np.zeros(4, dtype=bool))
    pilot.land(0)
    with pytest.raises(LinkError, match=r"PX4 did not acknowledge landing \(6 tries\)"):
        for t in range(0, 10_000_000, 4000):
            pilot.tick(t, hover)
    lands = [m for m in theirs.poll(0.1) if m.get_type() == "COMMAND_LONG"]
    # sent every RESEND_US of simulated time, the confirmation field counting them
    assert [m.confirmation for m in lands] == list(range(6))
    assert t == pytest.approx(6 * offboard.RESEND_US, abs=4000)
    ours.close()
    theirs.close()


@pytest.mark.parametrize("value", [0, 1, 101, -1, 2**31 - 1, -(2**31)])
def test_integers_travel_byte_wise_as_px4_encodes_them(value):
    """An INT32 parameter's bits in PARAM_VALUE's float (PX4's send_param memcpy), read
    here with numpy's view of the same four bytes."""
    from vsqp_link.hil.gcs import param_value, wire_value

    carried = wire_value(value, MAV_PARAM_TYPE_INT32)
    bits = np.array([carried], dtype="<f4").view("<i4")[0]
    assert bits == value
    assert param_value(carried, MAV_PARAM_TYPE_INT32) == value
    assert param_value(0.25, 9) == 0.25  # a REAL32 is itself


def test_the_parameters_log_what_step_analysis_needs():
    """``SDLOG_PROFILE``: PX4 v1.16's ``SDLogProfileMask`` (``logger/logged_topics.h``)
    has DEFAULT 1 << 0, SYSTEM_IDENTIFICATION 1 << 3 (vehicle_acceleration at full
    rate) and HIGH_RATE 1 << 4 (the angular velocity, the motors and the rate setpoints
    at full rate); all three, and nothing else, an integer."""
    (p,) = [p for p in px4_parameters(default_airframe()) if p.name == "SDLOG_PROFILE"]
    assert p.type == 6  # MAV_PARAM_TYPE_INT32
    assert int(p.value) == (1 << 0) | (1 << 3) | (1 << 4)


def _aborting(limit_s: float) -> str:
    aborting = _SHORT.replace(
        'rest = "0.5 s"', f'rest = "0.5 s"\n[limits]\nmax_time = "{limit_s:g} s"'
    )
    assert aborting != _SHORT
    return aborting


def test_an_abort_before_the_hover_says_what_flew_and_prints_no_hover(tmp_path, capsys):
    """_SHORT's hover after the takeoff runs from 5.5 s (1 s of lead, 2.5 s of hold, 2 s
    of takeoff) to its step at 6.5 s; an abort at 5 s comes before it: what follows is
    the abort's hold and landing, not that hover. No hover line (it printed `hover ...
    for 1.0 s` of the abort's hold), a line that says what was flown."""
    code, out, err, _, _ = _fly(tmp_path, capsys, sequence=_aborting(5), as_json=False)
    assert code == 3 and "aborted: time 5.004 s beyond the limit 5 s" in err
    assert "hover after the takeoff to" not in out
    (line,) = [ln for ln in " ".join(out.split()).split("px4: ") if ln.startswith("aborted")]
    assert line.startswith("aborted at 5.0 s of ")
    assert "(time 5.004 s beyond the limit 5 s): 0 of 1 step flown" in line
    assert "the hover after the takeoff (from 5.5 s) was not reached" in line
    code, out, err, _, _ = _fly(tmp_path, capsys, sequence=_aborting(5))
    doc = json.loads(out)
    assert "hovers" not in doc
    (run,) = doc["runs"]
    assert run["ended"] == "aborted" and run["abort"] == "time 5.004 s beyond the limit 5 s"
    assert run["aborted_at_s"] == pytest.approx(5.0, abs=0.01)


def test_a_hover_an_abort_cut_short_says_so_and_how_much_of_it_flew(tmp_path, capsys):
    """An abort at 6 s, half-way through the hover from 5.5 s to 6.5 s: the hover line
    gives the half flown, of the whole, cut short by the abort."""
    code, out, err, _, _ = _fly(tmp_path, capsys, sequence=_aborting(6), as_json=False)
    assert code == 3, err
    text = " ".join(out.split())
    assert (
        "px4: hover after the takeoff to 1.5 m: 0.000 to 0.000 m for 0.5 s of 1.0 s, cut "
        "short by the abort, from 5.5 s" in text
    )  # (the stand-in at idle leaves the vehicle on the ground: at 0 m, not -0)
    assert "0 of 1 step flown" in text and "was not reached" not in text
    code, out, err, _, _ = _fly(tmp_path, capsys, sequence=_aborting(6))
    (hover,) = json.loads(out)["hovers"]
    assert hover["cut_short"] == "abort" and hover["planned_s"] == pytest.approx(1.0)
    assert 0.5 <= hover["duration_s"] <= 0.51  # 5.5 s to the abort's tick at 6.004 s
