"""Analysis of logs: repetitions (paper section 8), identification (section 4), export."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import G_STEP, indi_az_peak, markers_and_az
from mcap.reader import make_reader

from vsqp_link.airframe import OUTPUTS, default_airframe_text, parse_airframe
from vsqp_link.cli import main


def _repeated(name, axis, amplitude, step_s, rest_s, reps=10, saturate=False):
    """A sequence file: ``reps`` steps, the first 0.5 s in, ``rest_s`` of hover after each."""
    unit = "m/s^2" if axis == "a_z" else "rad/s^2"
    return (
        "\n".join(
            [
                f'name = "{name}"',
                f"repetitions = {reps}",
                'lead = "0.5 s"',
                f'rest = "{rest_s} s"',
                "[[segments]]",
                'kind = "step"',
                f'axis = "{axis}"',
                f'amplitude = "{amplitude} {unit}"',
                f'duration = "{step_s} s"',
                *(["saturate = true"] if saturate else []),
            ]
        )
        + "\n"
    )


@pytest.fixture(scope="module")
def paper_logs(tmp_path_factory):
    """10 repetitions of the yaw and the roll step for each law, noisy IMU."""
    folder = tmp_path_factory.mktemp("paper")
    logs = {}
    for name, axis, amp, step, rest in (
        ("yaw-x10", "r_dot", 1.0, 0.5, 1.5),
        ("roll-x10", "p_dot", 4.0, 0.25, 1.25),
    ):
        seq = folder / f"{name}.toml"
        seq.write_text(_repeated(name, axis, amp, step, rest))
        logs[name] = folder / f"{name}.mcap"
        assert (
            main(
                [
                    "hil",
                    "--sequence",
                    str(seq),
                    "--noise",
                    "--seed",
                    "4",
                    "--out",
                    str(logs[name]),
                    "--json",
                ]
            )
            == 0
        )
    return logs


def _analyze(path, capsys, *extra):
    capsys.readouterr()
    assert main(["logs", "analyze", str(path), "--json", *extra]) == 0
    data = json.loads(capsys.readouterr().out)
    return {s["controller"]: s for s in data["steps"]}, data


def test_yaw_step_repetitions_show_indi_coupling_and_andi_below_a_fifth(paper_logs, capsys):
    steps, data = _analyze(paper_logs["yaw-x10"], capsys)
    assert data["log"] == str(paper_logs["yaw-x10"])
    keys = {
        "controller",
        "sequence",
        "axis",
        "repetitions",
        "rise_time_s",
        "overshoot",
        "settling_time_s",
        "peak_az_mean",
        "peak_az_std",
        "peak_az_ratio_to_indi",
    }
    assert all(keys <= set(s) for s in steps.values())
    assert all(s["repetitions"] == 10 for s in steps.values())
    assert steps["indi"]["peak_az_mean"] > 0
    assert steps["indi"]["peak_az_mean"] > 3 * steps["indi"]["peak_az_std"]
    assert steps["andi"]["peak_az_ratio_to_indi"] < 0.2
    assert steps["ll-indi"]["peak_az_ratio_to_indi"] < 0.2


def test_roll_step_ll_indi_rises_later_than_andi_beyond_both_spreads(paper_logs, capsys):
    steps, _ = _analyze(paper_logs["roll-x10"], capsys)
    andi, ll = steps["andi"], steps["ll-indi"]
    gap = ll["rise_time_s"] - andi["rise_time_s"]
    assert gap > ll["rise_time_std_s"] + andi["rise_time_std_s"]


def test_unfiltered_statistics_agree_with_an_independent_reading(paper_logs, capsys):
    # mean peak a_z of INDI from the raw messages, computed here without the analysis code
    path = paper_logs["yaw-x10"]
    markers, truth = markers_and_az(path)  # an independent decoder
    t = np.array([x[0] for x in truth])
    az = np.array([x[1] for x in truth])
    starts = [tm for tm, b in markers if b["kind"] == "step_start" and b["controller"] == "indi"]
    ends = [tm for tm, b in markers if b["kind"] == "step_end" and b["controller"] == "indi"]
    peaks = []
    for s, e in zip(starts, ends, strict=True):
        sel = (t >= s) & (t <= e)
        dev = az[sel] - az[sel][0]
        peaks.append(dev[np.argmax(np.abs(dev))])
    steps, _ = _analyze(path, capsys, "--cutoff", "none")
    assert steps["indi"]["peak_az_mean"] == pytest.approx(np.mean(peaks), rel=1e-6)
    assert steps["indi"]["peak_az_std"] == pytest.approx(np.std(peaks, ddof=1), rel=1e-6)


def test_reading_the_steps_reports_its_progress_to_the_last_step(paper_logs):
    from vsqp_link.logs.analyze import read_repetitions

    calls = []
    reps, _ = read_repetitions(paper_logs["yaw-x10"], progress=lambda *a: calls.append(a))
    assert len(reps) == 30  # 3 laws x 10 repetitions
    assert calls == [(k, 30) for k in range(1, 31)]


def test_an_80_column_terminal_gets_every_figure_uncut(paper_logs, capsys, monkeypatch):
    import io

    from rich.console import Console

    from vsqp_link.cli import _common, logs

    assert main(["logs", "analyze", str(paper_logs["yaw-x10"]), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    steps = doc["steps"]
    assert doc["warnings"] == []  # clean runs: no note under the table
    for width in (80, 200):
        screen = io.StringIO()
        screen_console = Console(file=screen, width=width, soft_wrap=True)
        for module in (_common, logs):  # the console, where the command and its tables print
            monkeypatch.setattr(module, "out", screen_console)
        assert main(["logs", "analyze", str(paper_logs["yaw-x10"])]) == 0
        text = screen.getvalue()
        assert "…" not in text, width
        for step in steps:
            assert f"{step['peak_az_mean']:+.4f}" in text, (width, step["controller"])
        assert "note:" not in text


def test_plots_are_written_per_step(paper_logs, tmp_path, capsys):
    assert main(["logs", "plot", str(paper_logs["roll-x10"]), "-o", str(tmp_path)]) == 0
    png = tmp_path / "roll-x10-p_dot.png"
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_one_repetition_has_no_spread_rather_than_a_zero_one(tmp_path, capsys):
    log = tmp_path / "once.mcap"
    assert main(["hil", "-c", "indi", "--out", str(log), "--json"]) == 0
    steps, _ = _analyze(log, capsys)
    (step,) = steps.values()
    assert step["repetitions"] == 1 and step["rise_time_s"] > 0
    assert step["rise_time_std_s"] is None and step["peak_az_std"] is None
    assert set(step["peak_std"].values()) == {None}
    assert main(["logs", "analyze", str(log)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if "indi" in line)
    assert "+/-" not in row
    assert main(["logs", "plot", str(log), "-o", str(tmp_path / "plots")]) == 0
    assert list((tmp_path / "plots").glob("*.png"))


def _without_limit_counts(src, dst):
    """``src`` copied as a log written before step ends carried their limit counts."""
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as out:
        writer = Writer(out)
        writer.start()
        channels = {}
        for schema, channel, m in make_reader(f).iter_messages():
            if channel.id not in channels:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, sid
                )
            data = m.data
            if channel.topic == "/vsqp/markers":
                body = json.loads(data)
                body.pop("ticks", None), body.pop("ticks_at_limit", None)
                data = json.dumps(body).encode()
            writer.add_message(channels[channel.id], m.log_time, data, m.publish_time)
        writer.finish()


def test_analyze_gives_each_step_its_share_of_ticks_with_a_command_at_a_limit(
    paper_logs, tmp_path, capsys
):
    from vsqp_link.airframe import default_airframe
    from vsqp_link.logs.reader import read_topic

    seq, log = tmp_path / "large-x2.toml", tmp_path / "large.mcap"
    seq.write_text(_repeated("large-x2", "r_dot", 2.5, 0.5, 1.0, reps=2, saturate=True))
    assert main(["hil", "-s", str(seq), "-c", "andi", "--out", str(log), "--json"]) == 0
    steps, _ = _analyze(log, capsys)
    fraction, peak = steps["andi"]["at_limit_fraction"], steps["andi"]["peak_az_mean"]
    # counted again from the recorded commands: the ticks of both steps with a command
    # at 0 or 9600
    af = default_airframe()
    marker_t, markers = read_topic(log, "/vsqp/markers")
    starts = [t for t, m in zip(marker_t, markers, strict=True) if m["kind"] == "step_start"]
    ends = [t for t, m in zip(marker_t, markers, strict=True) if m["kind"] == "step_end"]
    t, msgs = read_topic(log, "/vsqp/actuators")
    u = np.array([m["command_pprz"] for m in msgs])
    at = ((u <= af.u_min) | (u >= af.u_max)).any(axis=1)
    inside = np.zeros(len(t), dtype=bool)
    for a, b in zip(starts, ends, strict=True):
        inside |= (t >= a) & (t < b)
    assert len(starts) == 2 and inside.sum() == 2 * 250
    assert fraction == pytest.approx(at[inside].mean(), abs=1e-12)
    assert 0.5 < fraction < 1.0
    assert main(["logs", "analyze", str(log)]) == 0
    shown = capsys.readouterr().out
    assert (
        f"note: andi r_dot +2.5: a command at its limit in {fraction:.0%} of the ticks "
        "of its 2 steps" in shown
    )
    # steps inside the limits: 0, and no note
    inside_limits, _ = _analyze(paper_logs["yaw-x10"], capsys)
    assert {s["at_limit_fraction"] for s in inside_limits.values()} == {0.0}
    assert main(["logs", "analyze", str(paper_logs["yaw-x10"])]) == 0
    assert "at its limit" not in capsys.readouterr().out
    # a log whose step ends do not say: unknown, not 0
    old = tmp_path / "old.mcap"
    _without_limit_counts(log, old)
    steps, _ = _analyze(old, capsys)
    assert steps["andi"]["at_limit_fraction"] is None
    assert steps["andi"]["peak_az_mean"] == peak
    assert main(["logs", "analyze", str(old)]) == 0
    assert "at its limit" not in capsys.readouterr().out


def test_a_step_flown_before_the_vehicle_settled_is_noted_by_hil_and_analyze(tmp_path, capsys):
    from vsqp_link.logs.reader import read_topic

    # 0.3 s after a 1 s yaw step the vehicle is still braking its yaw rate
    seq, log = tmp_path / "tight.toml", tmp_path / "tight.mcap"
    seq.write_text(_repeated("tight", "r_dot", 1.0, 1.0, 0.3, reps=2))
    capsys.readouterr()
    assert main(["hil", "-s", str(seq), "-c", "andi", "--out", str(log)]) == 0
    shown = capsys.readouterr().out
    # the truth before each step start, read from the log
    marker_t, markers = read_topic(log, "/vsqp/markers")
    starts = [t for t, m in zip(marker_t, markers, strict=True) if m["kind"] == "step_start"]
    t, truth = read_topic(log, "/vsqp/truth")
    r_dot = np.array([m["outputs"]["r_dot"] for m in truth])
    before = [r_dot[(t > s - 20_000_000) & (t <= s)].mean() for s in starts]
    assert abs(before[0]) < 0.02 and before[1] < -0.5
    assert "note: andi r_dot +1: 1 of 2 steps started before the vehicle settled" in shown
    steps, _ = _analyze(log, capsys)
    assert steps["andi"]["unsettled_repetitions"] == 1
    assert steps["andi"]["start_offset_max"] == pytest.approx(before[1], abs=0.02)
    assert main(["logs", "analyze", str(log)]) == 0
    assert "1 of 2 steps started before the vehicle settled" in capsys.readouterr().out
    # the noisy IMU makes a hovering vehicle's a_z wander by a tenth of a small step:
    # that is not a step started unsettled
    seq.write_text(_repeated("small", "a_z", 0.2, 0.5, 1.5, reps=5))
    argv = ["hil", "-s", str(seq), "-c", "indi", "--noise", "--out", str(log), "--json"]
    assert main(argv) == 0
    capsys.readouterr()
    marker_t, markers = read_topic(log, "/vsqp/markers")
    t, truth = read_topic(log, "/vsqp/truth")
    a_z = np.array([m["outputs"]["a_z"] for m in truth]) + 9.80665
    wander = [
        abs(a_z[(t > s - 100_000_000) & (t <= s)].mean())
        for s, m in zip(marker_t, markers, strict=True)
        if m["kind"] == "step_start"
    ]
    assert 0.05 * 0.2 < max(wander) < 0.25 * 0.2
    steps, _ = _analyze(log, capsys)
    assert steps["indi"]["unsettled_repetitions"] == 0


def test_export_columns_equal_the_messages(paper_logs, tmp_path):
    out = tmp_path / "cols.npz"
    assert (
        main(
            [
                "logs",
                "export",
                str(paper_logs["roll-x10"]),
                "--format",
                "npz",
                "--channels",
                "/vsqp/tick",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    cols = np.load(out)
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders  # an independent decoder

    with open(paper_logs["roll-x10"], "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders()])
        msgs = [body for *_, body in reader.iter_decoded_messages(topics=["/vsqp/tick"])]
    np.testing.assert_array_equal(
        cols["/vsqp/tick/truth.angular_accel_rad_s2[0]"],
        [m.truth.angular_accel_rad_s2[0] for m in msgs],
    )
    np.testing.assert_array_equal(
        cols["/vsqp/tick/truth.motors_pprz[3]"], [m.truth.motors_pprz[3] for m in msgs]
    )
    csv_dir = tmp_path / "csv"
    assert (
        main(
            [
                "logs",
                "export",
                str(paper_logs["roll-x10"]),
                "-o",
                str(csv_dir),
                "--channels",
                "/vsqp/markers",
            ]
        )
        == 0
    )
    lines = (csv_dir / "vsqp_markers.csv").read_text().splitlines()
    assert lines[0].startswith("log_time_ns,") and len(lines) == 1 + 3 * (2 + 2 * 10)


def _motor_test(tmp_path, airframe_text, name):
    af = tmp_path / f"{name}.toml"
    af.write_text(airframe_text)
    log = tmp_path / f"{name}.mcap"
    assert (
        main(
            [
                "motor-test",
                "--airframe",
                str(af),
                "--out",
                str(log),
                "--noise-pprz",
                "20",
                "--seed",
                "5",
            ]
        )
        == 0
    )
    return log


def test_identify_recovers_the_corner_frequencies_under_noise(tmp_path, capsys):
    # realistic motors (rate limits) with equal spin-up and spin-down, noisy speed sensor
    text = "\n".join(
        line
        for line in default_airframe_text().splitlines()
        if not line.startswith(("spin_up_rad_s", "spin_down_rad_s"))
    )
    log = _motor_test(tmp_path, text, "equal")
    capsys.readouterr()
    written = tmp_path / "identified.toml"
    assert main(["logs", "identify", str(log), "--json", "--write-airframe", str(written)]) == 0
    fits = {f["actuator"]: f for f in json.loads(capsys.readouterr().out)["actuators"]}
    for name, true in (("front", 22.0), ("back", 22.0), ("right", 29.0), ("left", 29.0)):
        assert fits[name]["corner_frequency_rad_s"] == pytest.approx(true, rel=0.02)
        ci = fits[name]["corner_frequency_ci95"]
        assert 0 < ci < 0.02 * true
    identified = parse_airframe(written.read_text())
    np.testing.assert_allclose(
        identified.eps_u, [fits[m.name]["corner_frequency_rad_s"] for m in identified.motors]
    )
    # first-order motors: the two phases agree, and no note says otherwise
    assert not any(f["phases_differ"] for f in fits.values())
    assert main(["logs", "identify", str(log)]) == 0
    assert "note:" not in capsys.readouterr().out


def test_identify_separates_spin_up_from_spin_down(tmp_path, capsys):
    log = _motor_test(tmp_path, default_airframe_text(), "asymmetric")
    capsys.readouterr()
    assert main(["logs", "identify", str(log), "--asymmetric", "--json"]) == 0
    fits = {f["actuator"]: f for f in json.loads(capsys.readouterr().out)["actuators"]}
    truth = parse_airframe(default_airframe_text())
    for m in truth.motors:
        assert fits[m.name]["spin_up_rad_s"] == pytest.approx(m.spin_up_rad_s, rel=0.02)
        assert fits[m.name]["spin_down_rad_s"] == pytest.approx(m.spin_down_rad_s, rel=0.02)
        assert fits[m.name]["spin_up_rad_s"] > fits[m.name]["spin_down_rad_s"] * 1.2
        assert fits[m.name]["phases_differ"]
    # asked for one corner frequency, the user is told that one does not describe them
    assert main(["logs", "identify", str(log)]) == 0
    shown = capsys.readouterr().out
    assert "note: spin-up and spin-down differ (front, right, back, left)" in shown
    assert "--asymmetric fits both" in shown


def test_identify_fits_across_runs_and_gaps_as_if_each_piece_were_alone():
    # two runs of a first-order actuator (scipy's ZOH discretisation of e/(s+e)), the
    # second restarted from another state, and 40 samples missing from the first
    from scipy import signal

    from vsqp_link.analysis.identify import fit_first_order

    e, dt = 25.0, 0.002
    zoh = signal.cont2discrete(tuple(np.array([[v]]) for v in (-e, e, 1.0, 0.0)), dt, "zoh")
    rng = np.random.default_rng(7)
    commands = np.repeat(rng.uniform(1000, 8000, size=(40, 1)), 25, axis=0)
    runs = [signal.dlsim(zoh, commands, x0=[x0])[1] for x0 in (2000.0, 7000.0)]
    t = np.arange(2000) * dt
    c, y = np.vstack([commands, commands]), np.vstack(runs)
    keep = np.ones(2000, dtype=bool)
    keep[300:340] = False
    fit = fit_first_order(t[keep], c[keep], y[keep], ["m"], breaks_s=np.array([2.0]))[0]
    assert fit.corner_frequency_rad_s == pytest.approx(e, rel=1e-6)
    assert fit.residual_rms_pprz < 1e-6
    # without its run start, the recursion carries the first run's state into the second
    carried = fit_first_order(t[keep], c[keep], y[keep], ["m"])[0]
    assert carried.residual_rms_pprz > 10


def test_identify_on_a_log_of_several_runs_recovers_the_plant_motors(paper_logs, capsys):
    # three runs, each from hover, motor speeds read with the noisy IMU's sensor noise. A
    # fit that ran across the runs' starts left more than the noise in its residual here
    # (and was off by 12 % on the default `vsqp-link hil` log)
    from vsqp_link.plant.sensors import ImuConfig

    assert main(["logs", "identify", str(paper_logs["yaw-x10"]), "--json"]) == 0
    fits = {f["actuator"]: f for f in json.loads(capsys.readouterr().out)["actuators"]}
    noise = ImuConfig.noisy().motor_noise_pprz
    for m in parse_airframe(default_airframe_text()).motors:
        fit = fits[m.name]
        assert fit["corner_frequency_rad_s"] == pytest.approx(m.corner_frequency_rad_s, rel=0.01)
        assert fit["residual_rms_pprz"] == pytest.approx(noise, rel=0.05)


def test_bad_input_to_the_analysis_commands(paper_logs, tmp_path, capsys):
    no_steps = tmp_path / "hover.mcap"
    assert main(["hil", "--sequence", "hover", "--controller", "andi", "--out", str(no_steps)]) == 0
    capsys.readouterr()
    not_mcap = tmp_path / "x.mcap"
    not_mcap.write_text("not a log")
    for argv, match in (
        (["logs", "analyze", str(no_steps)], "no complete step"),
        (["logs", "analyze", str(paper_logs["roll-x10"]), "--axis", "q_dot"], "no q_dot step"),
        (["logs", "analyze", str(paper_logs["roll-x10"]), "--axis", "yaw"], "unknown axis"),
        (["logs", "analyze", str(not_mcap)], "not an MCAP file"),
        (["logs", "identify", str(no_steps)], "never stepped"),
        (
            ["logs", "export", str(no_steps), "-o", str(tmp_path / "e"), "--channels", "/x"],
            "no channel /x",
        ),
        (
            ["logs", "export", str(no_steps), "-o", str(tmp_path / "e"), "--format", "xls"],
            "csv or npz",
        ),
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and match in err, (argv, err)
    # every reading command, on a file shorter than MCAP's magic and on a log cut short
    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes(b"hi\n")
    cut = tmp_path / "cut.mcap"
    data = no_steps.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    for log, match in ((tiny, "not an MCAP file"), (cut, "logs recover")):
        for argv in (
            ["logs", "analyze", str(log)],
            ["logs", "plot", str(log), "-o", str(tmp_path / "p")],
            ["logs", "identify", str(log)],
            ["logs", "export", str(log), "-o", str(tmp_path / "e")],
        ):
            assert main(argv) == 2, argv
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and match in err, (argv, err)


@pytest.mark.parametrize("rate_hz", [None, 500.0])
@pytest.mark.parametrize("axis", ["r_dot", "q"])
def test_a_step_starts_from_the_ticks_before_it_though_the_loop_writes_one_array(axis, rate_hz):
    """The observer is given the same two arrays every tick, written again in between
    (as the bridge's frames are): the mean and scatter of the stepped axis before the
    step are still those of the values it was shown, over the last 0.1 s (numpy)."""
    from vsqp_link.analysis.steps import SETTLE_AVERAGE_S, STEPPED_AXES, STEPPED_HOVER, StepObserver

    rng = np.random.default_rng(7)
    observer = StepObserver(rate_hz)  # (told the rate of 500 Hz, it keeps only 52 ticks)
    outputs, rates = np.empty((2, 4)), np.empty((2, 3))
    shown = []
    tick_us = 2000
    for k in range(400):
        outputs[:] = rng.standard_normal((2, 4))
        rates[:] = rng.standard_normal((2, 3))
        observer.observe(k * tick_us, outputs, rates)
        shown.append((k * tick_us, np.concatenate((outputs, rates), 1)))
    start = 399 * tick_us
    observer.step_started(start, 0, axis, 1.0, "andi", "test", outputs, rates)
    j = STEPPED_AXES.index(axis)
    window = np.array([v[:, j] for t, v in shown if start - SETTLE_AVERAGE_S * 1e6 < t <= start])
    assert len(window) == 50
    results = observer.step_ended(0)  # one per vehicle
    offsets = [r.start_offset for r in results]
    spreads = [r.start_spread for r in results]
    np.testing.assert_allclose(offsets, window.mean(axis=0) - STEPPED_HOVER[j])
    np.testing.assert_allclose(spreads, window.std(axis=0))


def test_each_vehicle_of_a_batch_gets_its_own_step_figures():
    """Three vehicles through one yaw step, their signals made up: each result holds that
    vehicle's figures (numpy's, from the signals shown), in the field they belong to."""
    from vsqp_link.analysis.steps import RISE_FRACTION, STEPPED_HOVER, StepObserver

    rng = np.random.default_rng(3)
    observer = StepObserver(500.0)
    tick_us, start = 2000, 200 * 2000
    before = rng.normal(0.0, [[0.01], [0.02], [0.03]], (3, 4)) + np.array(STEPPED_HOVER[:4])
    for k in range(201):  # the ticks up to the step: steady at `before`
        observer.observe(k * tick_us, before)
    observer.step_started(start, 0, "r_dot", 2.0, "andi", "made-up", before)
    slopes = np.array([10.0, 0.0, 40.0])  # r_dot's rise a second; the second never rises
    lower, upper = np.zeros(4), np.full(4, 9600.0)
    shown = []
    for k in range(1, 101):
        t = start + k * tick_us
        y = before + rng.normal(0.0, 0.05, (3, 4))
        y[:, 3] = before[:, 3] + np.minimum(slopes * k * tick_us * 1e-6, 2.0)
        observer.observe(t, y)
        u = np.full((3, 4), 5000.0)
        u[0, 1] = 0.0 if k % 5 == 0 else 5000.0  # the first at a limit a tick in five,
        u[1, 2] = 9600.0 if k % 4 == 0 else 5000.0  # the second one in four
        observer.command(u, lower, upper)
        shown.append(y - before)
    results = observer.step_ended(0)
    deviation = np.array(shown)  # (ticks, B, 4)
    worst = np.take_along_axis(deviation, np.abs(deviation).argmax(axis=0)[None], 0)[0]
    for b, r in enumerate(results):
        assert (r.controller, r.sequence, r.axis, r.amplitude) == ("andi", "made-up", "r_dot", 2.0)
        assert r.start_s == start * 1e-6 and r.ticks == 100
        assert r.peak_az == worst[b, 0]
        assert r.peak_abs_deviation == dict(zip(OUTPUTS, np.abs(worst[b]).tolist(), strict=True))
        assert r.ticks_at_limit == (20, 25, 0)[b]
        assert r.start_offset == pytest.approx(before[b, 3] - STEPPED_HOVER[3], abs=1e-12)
        assert r.start_spread == pytest.approx(0.0, abs=1e-12)
        if slopes[b]:
            assert r.rise_time_s == pytest.approx(2.0 * RISE_FRACTION / slopes[b], abs=2e-3)
        else:
            assert r.rise_time_s is None


HEXA = Path(__file__).parents[1] / "docs" / "examples" / "hexa.toml"


def test_a_reference_within_two_float32_steps_of_g_gives_no_ratio_one_above_it_does():
    """Constructed peaks: INDI's at twice float32's step near g (the log's rounding and
    the law's, each half a step at both ends of the deviation) is no reference; at three
    it is."""
    from vsqp_link.analysis.repetitions import (
        NO_RATIO_UNRESOLVED,
        against_indi,
        peak_az_ratio_reasons,
        peak_az_ratios,
    )

    law = 2.7e-3
    peaks = {
        ("px4", "r", 0.17): law,
        ("indi", "r", 0.17): -2 * G_STEP,
        ("px4", "p_dot", 4.0): law,
        ("indi", "p_dot", 4.0): 3 * G_STEP,
    }
    explained = peak_az_ratio_reasons(peaks)
    assert explained["px4", "r", 0.17] == (None, NO_RATIO_UNRESOLVED, -2 * G_STEP)
    assert explained["indi", "r", 0.17][:2] == (None, NO_RATIO_UNRESOLVED)
    assert explained["px4", "p_dot", 4.0] == (law / (3 * G_STEP), None, 3 * G_STEP)
    assert peak_az_ratios(peaks)["px4", "r", 0.17] is None
    # against another log's INDI (`hil --compare`, `logs analyze --compare`)
    assert against_indi(None, "px4", "r", 0.17, law, {("r", 0.17): 2 * G_STEP}) is None
    ratio = against_indi(None, "px4", "r", 0.17, law, {("r", 0.17): -3 * G_STEP})
    assert ratio == pytest.approx(law / (3 * G_STEP), rel=1e-12)


def test_analyze_of_the_hexacopter_prints_na_where_indi_s_peak_is_rounding(tmp_path, capsys):
    """The hexacopter's equal motors do not couple yaw into a_z: in its log INDI's peak
    is within float32's rounding of g. `logs analyze` gives no ratio to it: null and a
    reason in the JSON, `n/a` in the table and one line under it that says why."""
    log = tmp_path / "hexa.mcap"
    assert main(["hil", "-a", str(HEXA), "--out", str(log), "--json"]) == 0
    assert abs(indi_az_peak(log)) <= G_STEP  # the log holds rounding, not a coupling
    for cutoff in ("none", "40"):
        steps, _ = _analyze(log, capsys, "--cutoff", cutoff)
        assert set(steps) == {"andi", "indi", "ll-indi"}
        for s in steps.values():
            assert s["peak_az_ratio_to_indi"] is None
            assert s["peak_az_ratio_reason"] == "INDI's peak a_z is within the resolution"
            assert s["reference_peak_az"] == steps["indi"]["peak_az_mean"]
            assert abs(s["reference_peak_az"]) <= 2 * G_STEP
        capsys.readouterr()
        assert main(["logs", "analyze", str(log), "--cutoff", cutoff]) == 0
        out = capsys.readouterr().out
        rows = [line for line in out.splitlines() if line.startswith("│")]
        assert len(rows) == 3 and all(line.split("│")[-2].strip() == "n/a" for line in rows)
        text = " ".join(out.split())
        assert text.count("n/a:") == 1
        assert f"{2 * G_STEP:.1e} m/s^2" in text and "r_dot +1" in text


def test_analyze_of_the_vsqp_holds_each_law_against_indi_s_resolved_peak(tmp_path, capsys):
    log = tmp_path / "vsqp.mcap"
    assert main(["hil", "-s", "roll-step", "--out", str(log), "--json"]) == 0
    capsys.readouterr()
    indi = indi_az_peak(log)
    assert abs(indi) > 1000 * G_STEP
    steps, _ = _analyze(log, capsys, "--cutoff", "none")
    for s in steps.values():
        assert s["peak_az_ratio_reason"] is None and s["reference_peak_az"] == pytest.approx(indi)
        assert s["peak_az_ratio_to_indi"] == pytest.approx(abs(s["peak_az_mean"] / indi))
