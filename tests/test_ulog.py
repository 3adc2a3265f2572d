"""PX4 flight logs through the analysis: `logs import FLIGHT.ulg`, and the `logs`
commands on a ULog directly.

The data are PX4's own (tests/data/px4/README.md says how they were made): a ULog of a
PX4 SITL v1.16 flight of `px4-yaw-step`, the same steps logged at PX4's default
intervals, and the bridge's log of the first flight, whose truth the ULog's figures
are held to. What the figures of the ULog are compared with is computed here from the
ULog itself with pyulog and scipy: PX4's filter settings, its rate setpoints, the
noise of its accelerometer.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pyulog import ULog
from scipy import signal

from vsqp_link.airframe import default_airframe
from vsqp_link.analysis.steps import setpoint_steps
from vsqp_link.errors import ConfigError
from vsqp_link.logs.reader import read_metadata, read_topic
from vsqp_link.logs.ulog import import_ulog

DATA = Path(__file__).parent / "data" / "px4"
FLIGHT = DATA / "yaw-step.ulg"
DEFAULT_PROFILE = DATA / "yaw-step-default-profile.ulg"
BRIDGE = DATA / "yaw-step-bridge.mcap"
YAW_STEP = math.radians(10.0)


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    """`logs analyze FLIGHT.ulg --compare BRIDGE.mcap --json`, run once."""
    import contextlib
    import io

    from vsqp_link.cli import main

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = main(["logs", "analyze", str(FLIGHT), "--compare", str(BRIDGE), "--json"])
    assert code == 0
    return json.loads(buffer.getvalue())


@pytest.fixture(scope="module")
def px4():
    return ULog(str(FLIGHT))


def test_the_flight_s_ten_steps_are_found_where_px4_s_rate_setpoint_jumps(tmp_path, px4):
    out = tmp_path / "flight.mcap"
    done = import_ulog(FLIGHT, out, default_airframe())
    assert done.steps == 10
    times, markers = read_topic(out, "/vsqp/markers")
    starts = times[[m["kind"] == "step_start" for m in markers]] * 1e-9
    # independently: where the yaw setpoint goes from 0 to 10 deg/s
    sp = px4.get_dataset("vehicle_rates_setpoint")
    t, yaw = sp.data["timestamp"] * 1e-6, sp.data["yaw"].astype(float)
    jumps = t[1:][(np.abs(yaw[:-1]) < 1e-6) & (np.abs(yaw[1:] - YAW_STEP) < 1e-6)]
    np.testing.assert_allclose(starts, jumps, atol=1e-9)
    # and where the bridge started them: PX4's clock in lockstep is the simulation's
    b_times, b_markers = read_topic(BRIDGE, "/vsqp/markers")
    bridge = b_times[[m["kind"] == "step_start" for m in b_markers]] * 1e-9
    np.testing.assert_allclose(starts, bridge, atol=0.004)  # one tick at 250 Hz
    amplitudes = [m["amplitude"] for m in markers if m["kind"] == "step_start"]
    assert amplitudes == [pytest.approx(YAW_STEP, rel=1e-6)] * 10
    assert {m["axis"] for m in markers if m["kind"] == "step_start"} == {"r"}


def test_the_import_keeps_px4_s_values_at_px4_s_times(tmp_path, px4):
    out = tmp_path / "flight.mcap"
    import_ulog(FLIGHT, out, default_airframe())
    times, rates = read_topic(out, "/vsqp/rates")
    av = px4.get_dataset("vehicle_angular_velocity")
    np.testing.assert_array_equal(times, av.data["timestamp_sample"].astype(np.int64) * 1000)
    np.testing.assert_array_equal(
        [r["rates_rad_s"][2] for r in rates], av.data["xyz[2]"].astype(np.float32)
    )
    np.testing.assert_array_equal(
        [r["angular_accel_rad_s2"][0] for r in rates], av.data["xyz_derivative[0]"]
    )
    times, force = read_topic(out, "/vsqp/specific_force")
    acc = px4.get_dataset("vehicle_acceleration")
    np.testing.assert_array_equal([f["specific_force_m_s2"][2] for f in force], acc.data["xyz[2]"])
    # motor commands through the airframe's output range
    _, cmds = read_topic(out, "/vsqp/motor_commands")
    motors = px4.get_dataset("actuator_motors")
    af = default_airframe()
    for i, m in enumerate(af.motors):
        expected = m.min_pprz + (m.max_pprz - m.min_pprz) * motors.data[f"control[{i}]"]
        np.testing.assert_allclose(
            [c["command_pprz"][i] for c in cmds], expected, rtol=1e-6, equal_nan=True
        )
    meta = read_metadata(out)
    assert meta["px4"]["ver_hw"] == "PX4_SITL"
    assert meta["px4_parameters"]["SDLOG_PROFILE"] == "25"
    assert "/vsqp/tick" not in {c for c in json.loads(meta["import"]["channels"])}
    # PX4's own messages, as events
    _, events = read_topic(out, "/vsqp/events")
    texts = [e["message"] for e in events]
    assert "Takeoff detected" in texts and "\x1b" not in "".join(texts)


def test_rise_time_and_peak_a_z_agree_with_the_bridge_s_truth(analysed, px4):
    (step,) = analysed["steps"]
    (compared,) = analysed["compared"]
    assert step["repetitions"] == 10 and compared["other_repetitions"] == 10
    assert compared["controller"] == compared["other_controller"] == "px4"
    n = step["repetitions"]
    # Rise time: PX4's gyro filter (a 2nd-order Butterworth at IMU_GYRO_CUTOFF) delays
    # the rate by sqrt(2) / w_c; the import's samples are 4 ms apart and the repetitions
    # are aligned to within one of them; the rest is the spread of the two means
    w_c = 2 * math.pi * px4.initial_parameters["IMU_GYRO_CUTOFF"]
    delay = math.sqrt(2) / w_c
    sample = 1.0 / 250.0
    # (the truth's spread is far below the ULog's, which bounds both)
    spread = math.sqrt(2) * step["rise_time_std_s"] / math.sqrt(n)
    difference = compared["rise_time_difference_s"]
    assert abs(difference - delay) <= sample + 3 * spread, (difference, delay)
    assert difference > 0  # the measured rate lags the true one
    # Peak a_z of the mean response: the accelerometer's noise, filtered as the analysis
    # filters it, averaged over the ten repetitions
    noise = _filtered_az_noise(px4, _step_starts(px4))
    tolerance = 3 * noise / math.sqrt(n)
    assert compared["other_peak_of_mean_az"] > 2 * tolerance  # a coupling to measure
    assert abs(compared["peak_of_mean_az"] - compared["other_peak_of_mean_az"]) <= tolerance


def _step_starts(px4: ULog) -> list[float]:
    sp = px4.get_dataset("vehicle_rates_setpoint")
    t = sp.data["timestamp"] * 1e-6
    return [t[a] for a, _, _ in setpoint_steps(t, sp.data["yaw"].astype(float))]


def _filtered_az_noise(px4: ULog, starts: list[float]) -> float:
    """The scatter of a_z in the second before each step (a hover), after the analysis's
    zero-phase 40 rad/s Butterworth."""
    acc = px4.get_dataset("vehicle_acceleration")
    t, az = acc.data["timestamp_sample"] * 1e-6, acc.data["xyz[2]"].astype(float)
    b, a = signal.butter(2, 40.0 / (2 * np.pi), fs=250.0)
    scatter = []
    for s in starts:
        window = (t > s - 1.0) & (t <= s)
        scatter.append(np.std(signal.filtfilt(b, a, az[window] - az[window].mean())))
    return float(np.mean(scatter))


def test_a_log_at_the_default_profile_is_refused_with_the_profile_that_fixes_it(capsys):
    code, out, err = run_cli(capsys, "logs", "analyze", str(DEFAULT_PROFILE))
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(DEFAULT_PROFILE) in err and "vsqp-ulog" not in err
    assert "50 Hz" in err and "100 Hz" in err and "SDLOG_PROFILE 25" in err


def test_a_file_that_is_no_ulog_is_refused_in_one_line(tmp_path, capsys):
    fake = tmp_path / "flight.ulg"
    fake.write_text("not a log\n")
    for command in (
        ["logs", "import", str(fake), "-o", str(tmp_path / "x.mcap")],
        ["logs", "analyze", str(fake)],
    ):
        code, _, err = run_cli(capsys, *command)
        assert code == 2 and err.count("\n") == 1
        assert "not a ULog" in err


def test_a_topic_missing_is_named(tmp_path, capsys):
    # the flight with vehicle_angular_velocity left out, written by pyulog
    kept = [d.name for d in ULog(str(FLIGHT)).data_list if d.name != "vehicle_angular_velocity"]
    ULog(str(FLIGHT), kept).write_ulog(str(tmp_path / "no-rates.ulg"))
    code, _, err = run_cli(
        capsys, "logs", "import", str(tmp_path / "no-rates.ulg"), "-o", str(tmp_path / "x.mcap")
    )
    assert code == 2 and err.count("\n") == 1
    assert "no vehicle_angular_velocity" in err
    assert not (tmp_path / "x.mcap").exists()


def test_a_ulog_cut_short_is_refused_unless_partial(tmp_path, capsys):
    data = FLIGHT.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) * 2 // 3 + 1])
    code, _, err = run_cli(capsys, "logs", "analyze", str(cut))
    assert code == 2 and err.count("\n") == 1
    assert "cut short" in err and "--partial" in err
    out = tmp_path / "cut.mcap"
    code, text, _ = run_cli(capsys, "logs", "import", str(cut), "-o", str(out), "--partial")
    assert code == 0, text
    _, markers = read_topic(out, "/vsqp/markers")
    steps = sum(m["kind"] == "step_start" for m in markers)
    assert 0 < steps < 10


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(fraction=st.floats(0.0, 1.0))
def test_a_cut_anywhere_is_one_error_or_an_import(tmp_path, fraction):
    data = DEFAULT_PROFILE.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: int(len(data) * fraction)])
    try:
        import_ulog(cut, tmp_path / "cut.mcap", default_airframe())
    except ConfigError as exc:
        assert "\n" not in str(exc)
        assert str(cut) in str(exc)


def test_sitl_esc_telemetry_is_no_motor_state_and_identify_says_so(capsys):
    code, _, err = run_cli(capsys, "logs", "identify", str(FLIGHT))
    assert code == 2 and err.count("\n") == 1
    assert "SITL" in err and "esc_status" in err


def test_identify_recovers_the_corner_frequencies_from_esc_telemetry(tmp_path, capsys):
    """The flight's motor commands, and ESC telemetry as a board would log it: each
    motor a first-order lag of its command at the airframe's corner frequency (its
    closed-form response over each interval between the logged commands), its speed
    the square root of its state (thrust ~ rpm^2, linear in the command)."""
    af = default_airframe()
    ulog = ULog(str(FLIGHT))
    ulog.msg_info_dict["ver_hw"] = "CUBEPILOT_CUBEORANGE"  # a board: ESC telemetry measures
    motors = ulog.get_dataset("actuator_motors")
    esc = ulog.get_dataset("esc_status")
    t_cmd = motors.data["timestamp_sample"].astype(float) * 1e-6
    armed = np.all(np.isfinite([motors.data[f"control[{i}]"] for i in range(4)]), axis=0)
    # the ESC reports its state as each command comes, before the command acts
    t_esc = motors.data["timestamp_sample"][armed]
    rpm_full = 12000.0
    new = {}
    for key, values in esc.data.items():
        new[key] = np.resize(values, len(t_esc))
    new["timestamp"] = t_esc
    for i, m in enumerate(af.motors):
        c = motors.data[f"control[{i}]"][armed].astype(float)
        e = m.corner_frequency_rad_s
        # exact: u holds c[k] from t_cmd[k]; over each gap u relaxes to it
        u = np.empty_like(c)
        u[0] = c[0]
        dt = np.diff(t_cmd[armed])
        for k in range(1, len(c)):
            u[k] = c[k - 1] + (u[k - 1] - c[k - 1]) * np.exp(-e * dt[k - 1])
        new[f"esc[{i}].esc_rpm"] = np.rint(rpm_full * np.sqrt(np.clip(u, 0, None))).astype(np.int32)
    esc.data = new
    board = tmp_path / "board.ulg"
    ulog.write_ulog(str(board))
    code, out, err = run_cli(
        capsys,
        "logs",
        "import",
        str(board),
        "-o",
        str(tmp_path / "b.mcap"),
        "--rpm-at-full",
        str(rpm_full),
    )
    assert code == 0, err
    code, out, err = run_cli(capsys, "logs", "identify", str(tmp_path / "b.mcap"), "--json")
    assert code == 0, err
    fits = {f["actuator"]: f for f in json.loads(out)["actuators"]}
    for m in af.motors:
        # (the rpm is an integer: the state to about 1e-4 of its range)
        assert fits[m.name]["corner_frequency_rad_s"] == pytest.approx(
            m.corner_frequency_rad_s, rel=0.01
        ), m.name


def test_the_esc_logged_too_coarsely_is_refused_for_identification(tmp_path, capsys):
    ulog = ULog(str(FLIGHT))
    ulog.msg_info_dict["ver_hw"] = "CUBEPILOT_CUBEORANGE"
    board = tmp_path / "board.ulg"
    ulog.write_ulog(str(board))  # esc_status as SITL logged it: every 100 ms
    code, _, err = run_cli(capsys, "logs", "identify", str(board), "--rpm-at-full", "6000")
    assert code == 2 and err.count("\n") == 1
    assert "esc_status is logged at 10 Hz" in err and "SDLOG_PROFILE 25" in err


def test_info_says_the_log_came_from_px4(capsys):
    code, out, _ = run_cli(capsys, "logs", "info", str(FLIGHT))
    assert code == 0
    assert "from PX4" in out and "v1.16.0" in out and "PX4_SITL" in out


def test_export_and_plot_take_a_ulog(tmp_path, capsys):
    code, out, _ = run_cli(
        capsys,
        "logs",
        "export",
        str(FLIGHT),
        "-o",
        str(tmp_path / "csv"),
        "--channels",
        "/vsqp/rates",
    )
    assert code == 0
    rows = (tmp_path / "csv" / "vsqp_rates.csv").read_text().splitlines()
    assert len(rows) - 1 == len(
        ULog(str(FLIGHT)).get_dataset("vehicle_angular_velocity").data["timestamp"]
    )
    code, out, _ = run_cli(capsys, "logs", "plot", str(FLIGHT), "-o", str(tmp_path / "png"))
    assert code == 0 and list((tmp_path / "png").glob("*.png"))


def test_a_copy_under_another_name_is_still_read_as_a_ulog(tmp_path, capsys):
    copy = tmp_path / "flight.bin"
    shutil.copy(FLIGHT, copy)
    code, out, _ = run_cli(capsys, "logs", "info", str(copy))
    assert code == 0 and "from PX4" in out


def test_setpoint_steps_are_held_levels_that_return():
    """A scripted setpoint (held levels), an attitude loop's (no level held) and a
    step's return (not followed by the step's level again)."""
    t = np.arange(0, 10, 0.004)
    rng = np.random.default_rng(3)
    y = rng.normal(0, 1e-3, len(t))  # an attitude loop's setpoints: no level
    held = (t >= 2.0) & (t < 5.0)
    y[(t >= 1.9) & (t < 2.0)] = 0.0  # a short zero before (PX4's mode switch)
    y[held] = 0.2
    y[(t >= 5.0) & (t < 5.6)] = 0.0
    y[(t >= 7.0) & (t < 7.05)] = 0.5  # held 50 ms: too short to be a step
    y[(t >= 7.05) & (t < 7.2)] = 0.0
    found = setpoint_steps(t, y)
    assert len(found) == 1
    start, end, amplitude = found[0]
    assert t[start] == pytest.approx(2.0) and t[end] == pytest.approx(5.0)
    assert amplitude == pytest.approx(0.2)
    assert setpoint_steps(t, rng.normal(0, 0.1, len(t))) == []


def test_a_step_of_the_collective_is_a_step_of_a_z_in_m_s2(px4):
    """PX4's hover collective MPC_THR_HOVER (as this ULog logged it) carries the weight,
    so a step of the collective by d is one of a_z by -d g / MPC_THR_HOVER (FRD:
    thrust_body z is negative up, so is a_z)."""
    from types import SimpleNamespace

    from vsqp_link.logs.ulog import _markers

    t = np.arange(0, 6_000_000, 4000, dtype=np.uint64)
    hover = px4.initial_parameters["MPC_THR_HOVER"]
    thrust = np.full(len(t), -hover, dtype=np.float32)
    thrust[(t >= 2_000_000) & (t < 3_000_000)] = -hover - 0.05
    zero = np.zeros(len(t), dtype=np.float32)
    data = {"timestamp": t, "roll": zero, "pitch": zero, "yaw": zero, "thrust_body[2]": thrust}
    setpoints = SimpleNamespace(name="vehicle_rates_setpoint", multi_id=0, data=data)
    ulog = SimpleNamespace(start_timestamp=0, last_timestamp=int(t[-1]), data_list=[setpoints])
    found = [b for _, b in _markers(ulog, setpoints, "x", default_airframe())]
    (step,) = [b for b in found if b["kind"] == "step_start"]
    assert step["axis"] == "a_z"
    assert step["amplitude"] == pytest.approx(-0.05 * 9.80665 / hover, rel=1e-3)
