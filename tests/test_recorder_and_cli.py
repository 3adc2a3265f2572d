"""`vsqp-link hil` end to end: the JSON contract, the MCAP log, Ctrl-C, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from vsqp_link.airframe import parse_airframe
from vsqp_link.cli import main
from vsqp_link.logs.reader import Decoders
from vsqp_link.logs.recorder import McapRecorder
from vsqp_link.logs.schemas import SCHEMAS


@pytest.fixture(scope="module")
def hil_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("hil") / "yaw.mcap"
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["hil", "--out", str(path), "--json"])
    assert code == 0
    return path, json.loads(buf.getvalue())


def _truth_az(schema, message):
    """a_z (the body z specific force) of a tick, decoded by mcap-ros2-support (not by
    the project)."""
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    return Ros2Decoders().decoder_for("cdr", schema)(message.data).truth.specific_force_m_s2[2]


def _messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(s, c, m) for s, c, m in reader.iter_messages()]
    return summary, msgs


def test_json_output_follows_the_contract(hil_run):
    path, result = hil_run
    assert result["log"] == str(path)
    assert [r["controller"] for r in result["results"]] == ["andi", "indi", "ll-indi"]
    for r in result["results"]:
        assert set(r) == {"controller", "sequence", "axis", "amplitude", "rise_time_s", "peak_az"}
        assert r["sequence"] == "yaw-step" and r["axis"] == "r_dot" and r["amplitude"] == 1.0
    indi = result["results"][1]["peak_az"]
    assert indi > 0.03
    assert abs(result["results"][0]["peak_az"]) < 0.1 * indi


def test_log_has_every_channel_with_its_schema_and_one_message_per_tick(hil_run):
    path, _ = hil_run
    summary, msgs = _messages(path)
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert topics["/vsqp/events"] == "foxglove.Log"
    assert topics["/vsqp/pose"] == "foxglove.PoseInFrame"
    counts = {}
    for _, c, _ in msgs:
        counts[c.topic] = counts.get(c.topic, 0) + 1
    ticks = 3 * 4.0 * 500  # three laws, 4 s, 500 Hz
    assert topics["/vsqp/tick"] == "vsqp_link/msg/Tick"
    assert counts["/vsqp/tick"] == ticks
    assert counts["/vsqp/pose"] == ticks / 10
    assert "/vsqp/navigation" not in counts  # HIL only (a channel comes with its first message)
    assert counts["/vsqp/markers"] == 12  # run start, step start, step end, run end x 3


def _ros2_dict(value):
    """A message decoded by mcap-ros2-support (an independent CDR decoder) as a dict of
    ours: nested messages as dicts, the stamp's ``nanosec`` as ``nsec``."""
    if hasattr(value, "__slots__"):
        out = {k: _ros2_dict(getattr(value, k)) for k in value.__slots__}
        return {"nsec" if k == "nanosec" else k: v for k, v in out.items()}
    if isinstance(value, list | tuple):
        return [_ros2_dict(v) for v in value]
    return value


def test_every_message_decodes_by_its_schema_with_matching_times(hil_run):
    """JSON messages validate against their JSON Schema; CDR messages decode with an
    independent implementation (mcap-ros2-support) to what our reader decodes."""
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    path, _ = hil_run
    _, msgs = _messages(path)
    validators = {name: jsonschema.Draft202012Validator(s) for name, s in SCHEMAS.items()}
    ours, theirs = Decoders(), Ros2Decoders()
    decoders: dict[int, tuple] = {}
    last = {}
    seen = set()
    for i, (schema, channel, message) in enumerate(msgs):
        if channel.message_encoding == "cdr":
            if schema.id not in decoders:
                decoders[schema.id] = (
                    ours.decoder_for("cdr", schema),
                    theirs.decoder_for("cdr", schema),
                )
            mine, independent = decoders[schema.id]
            data = mine(message.data)
            if i % 97 == 0 or channel.topic not in seen:
                assert data == _ros2_dict(independent(message.data)), channel.topic
            seen.add(channel.topic)
        else:
            data = json.loads(message.data)
            if i % 97 == 0 or channel.topic in ("/vsqp/markers", "/vsqp/events"):
                validators[schema.name].validate(data)
        ts = data["timestamp"]
        assert message.log_time == ts["sec"] * 10**9 + ts["nsec"]
        assert message.log_time >= last.get(channel.topic, -1)
        last[channel.topic] = message.log_time


def test_peak_az_recomputed_from_the_log_matches_the_summary(hil_run):
    path, result = hil_run
    _, msgs = _messages(path)
    markers = [
        json.loads(m.data) | {"t": m.log_time} for _, c, m in msgs if c.topic == "/vsqp/markers"
    ]
    truth = [(m.log_time, _truth_az(s, m)) for s, c, m in msgs if c.topic == "/vsqp/tick"]
    t = np.array([x[0] for x in truth])
    az = np.array([x[1] for x in truth])
    starts = [m for m in markers if m["kind"] == "step_start"]
    ends = [m for m in markers if m["kind"] == "step_end"]
    for start, end, expected in zip(starts, ends, result["results"], strict=True):
        assert start["controller"] == expected["controller"]
        sel = (t >= start["t"]) & (t <= end["t"])
        dev = az[sel] - az[sel][0]
        peak = dev[np.argmax(np.abs(dev))]
        # the log's float32: a_z near 9.8 m/s^2 is within half a float32 step, 4.8e-7
        assert peak == pytest.approx(expected["peak_az"], abs=1e-6)


def test_metadata_holds_airframe_controllers_and_version(hil_run):
    path, _ = hil_run
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    airframe = parse_airframe(meta["airframe"]["toml"])
    assert airframe.name == "vsqp" and airframe.n_actuators == 4
    assert set(meta["controllers"]) == {"andi", "indi", "ll-indi"}
    assert json.loads(meta["controllers"]["andi"])["law"]["pipeline"]["form"] == "complementary"
    from vsqp_link import __version__

    assert meta["run"]["version"] == __version__
    assert meta["run"]["sequence"] == "yaw-step"


def test_ctrl_c_finishes_the_log_and_prints_what_ran(tmp_path, monkeypatch, capsys):
    original = McapRecorder._written  # (after each message, from Python or from C)
    calls = {"n": 0}

    def interrupt_later(self, *args):
        calls["n"] += 1
        if calls["n"] == 3000:  # during the second run (each is 2000 ticks, 200 poses)
            raise KeyboardInterrupt
        return original(self, *args)

    monkeypatch.setattr(McapRecorder, "_written", interrupt_later)
    path = tmp_path / "cut.mcap"
    assert main(["hil", "--out", str(path)]) == 130
    captured = capsys.readouterr()
    assert "andi" in captured.out and "interrupted" in captured.err
    summary, msgs = _messages(path)  # a finished file: summary and index readable
    assert summary is not None
    markers = [json.loads(m.data) for _, c, m in msgs if c.topic == "/vsqp/markers"]
    assert markers[-1]["kind"] == "run_end" and markers[-1]["note"] == "interrupted"
    events = [json.loads(m.data)["message"] for _, c, m in msgs if c.topic == "/vsqp/events"]
    assert any("Ctrl-C" in e for e in events)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["hil", "--controller", "pid"], "unknown control law 'pid'"),
        (["hil", "--sequence", "loop-the-loop"], "unknown sequence 'loop-the-loop'"),
        (["hil", "--airframe", "/nonexistent/vsqp.toml"], "cannot read airframe file"),
        (["hil", "--out", "/proc/no/such/dir/x.mcap"], "cannot write in /proc"),
        (["hil", "--out", "log.txt"], "should end in .mcap"),
        (["hil", "--filter", "kalman"], "Invalid value for '--filter'"),
        (["hil", "--cutoff", "fast"], "--cutoff"),
        (["hil", "--cutoff", "400"], "cut-off must be in"),
        (["airframe", "show", "/etc/hostname"], "invalid TOML"),
        (["hil", "--noise", "--seed", "-1"], "Invalid value for '--seed'"),
        (["motor-test", "--seed", "-1"], "Invalid value for '--seed'"),
    ],
    ids=[
        "controller",
        "sequence",
        "airframe",
        "unwritable",
        "suffix",
        "filter",
        "cutoff",
        "cutoff-nyquist",
        "airframe-not-toml",
        "negative-seed",
        "negative-seed-bench",
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err and "Traceback" not in err
    assert not (tmp_path / "logs").exists()  # nothing was run, nothing recorded


def test_out_under_a_file_says_the_file_is_no_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").write_text("a file where a folder was meant")
    assert main(["hil", "--out", "runs/x.mcap"]) == 2
    err = capsys.readouterr().err
    assert err == "vsqp-link: error: --out runs/x.mcap: runs is a file, not a folder\n"
    assert main(["hil", "--out", "runs/deeper/x.mcap"]) == 2
    said = capsys.readouterr().err
    assert said == "vsqp-link: error: --out runs/deeper/x.mcap: runs is a file, not a folder\n"


def test_bad_airframe_file_names_the_file_and_field(tmp_path, capsys):
    bad = tmp_path / "heavy.toml"
    from vsqp_link.airframe import default_airframe_text

    bad.write_text(default_airframe_text().replace("mass_kg = 6.5", "mass_kg = -6.5"))
    assert main(["hil", "--airframe", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "heavy.toml: mass_kg must be positive" in err


def test_airframe_show_json_gives_the_matrices(capsys):
    assert main(["airframe", "show", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["eps_y"] == [22.0, 29.0, 22.0, 22.0]
    assert np.array(data["F_u"]).shape == (4, 4)


def test_python_m_vsqp_link_runs_the_cli():
    result = subprocess.run(
        [sys.executable, "-m", "vsqp_link", "--version"], capture_output=True, text=True
    )
    assert result.returncode == 0 and result.stdout.startswith("vsqp-link ")


def test_every_unit_in_an_option_help_is_shown_by_help():
    # Rich reads a lowercase "[s]" as a style tag and drops it: "[s]" is strikethrough
    import re

    import typer
    from typer.testing import CliRunner

    from vsqp_link.cli import app

    def commands(group, path):
        for name, cmd in group.commands.items():
            if hasattr(cmd, "commands"):  # a group (typer's click, maybe vendored)
                yield from commands(cmd, [*path, name])
            else:
                yield [*path, name], cmd

    runner, checked = CliRunner(), 0
    for path, cmd in commands(typer.main.get_command(app), []):
        units = [
            unit
            for p in cmd.params
            for unit in re.findall(
                r"\[[^\]]+\]", (getattr(p, "help", None) or "").replace("\\[", "[")
            )
        ]
        if not units:
            continue
        shown = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "300"}).output
        for unit in units:
            assert unit in shown, (path, unit)
            checked += 1
    assert checked >= 8


def test_each_paragraph_of_a_commands_help_is_printed_on_one_line_of_a_wide_terminal():
    # the docstrings are wrapped for the source; printed as they are, a terminal of any
    # other width breaks each of their lines again, or sooner
    import inspect

    from typer.testing import CliRunner

    from vsqp_link.cli import COMMANDS, app

    runner = CliRunner()
    for group, name, function in COMMANDS:
        path = [name] if group is None else [group, name]
        shown = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "400"}).output
        lines = [line.strip(" │") for line in shown.splitlines()]
        for paragraph in inspect.cleandoc(function.__doc__ or "").split("\n\n"):
            assert " ".join(paragraph.split()) in lines, (path, paragraph)
        # and the summary in its group's list of commands, beside the command's name
        summary = " ".join(inspect.cleandoc(function.__doc__ or "").split("\n\n")[0].split())
        listing = runner.invoke(app, [*path[:-1], "--help"], env={"COLUMNS": "400"}).output
        rows = [line.strip(" │").split(None, 1) for line in listing.splitlines()]
        assert [name, summary] in rows, path


def test_a_step_with_commands_at_their_limits_is_noted_with_the_fraction_in_the_log(
    tmp_path, capsys
):
    import re

    from vsqp_link.logs.reader import read_topic

    log = tmp_path / "large.mcap"
    argv = ["hil", "-s", "yaw-step-large", "-c", "andi", "--allocation", "wls", "--out", str(log)]
    assert main(argv) == 0
    shown = capsys.readouterr().out
    (percent,) = re.findall(r"note: andi r_dot \+2\.5: a command at its limit in (\d+)%", shown)
    # the same fraction counted from the log: ticks of the step with a command at 0 or 9600
    from vsqp_link.airframe import default_airframe

    af = default_airframe()
    marker_t, markers = read_topic(log, "/vsqp/markers")
    kinds = [m["kind"] for m in markers]
    start, end = marker_t[kinds.index("step_start")], marker_t[kinds.index("step_end")]
    t, msgs = read_topic(log, "/vsqp/actuators")
    u = np.array([m["command_pprz"] for m in msgs])[(t >= start) & (t < end)]
    at = ((u <= af.u_min) | (u >= af.u_max)).any(axis=1)
    assert int(percent) == round(100 * at.mean())
    assert 0.5 < at.mean() < 1.0
    # the default yaw step stays inside the limits: no note
    assert main(["hil", "-c", "andi", "--out", str(tmp_path / "small.mcap")]) == 0
    assert "note:" not in capsys.readouterr().out


def test_hover_reports_how_well_each_law_held_attitude_and_altitude(tmp_path, capsys):
    from vsqp_link.logs.reader import read_topic

    log = tmp_path / "hover.mcap"
    args = ["hil", "-s", "hover", "--noise", "--seed", "2", "--out", str(log), "--exact-log"]
    assert main([*args, "--json"]) == 0  # (the excursions are tenths of a millimetre)
    holds = json.loads(capsys.readouterr().out)["holds"]
    assert [h["controller"] for h in holds] == ["andi", "indi", "ll-indi"]
    # the same excursions computed from the log's ground truth, run by run
    marker_t, markers = read_topic(log, "/vsqp/markers")
    starts = [t for t, m in zip(marker_t, markers, strict=True) if m["kind"] == "run_start"]
    t, truth = read_topic(log, "/vsqp/truth")
    q = np.array([[m["attitude"][k] for k in "wxyz"] for m in truth])
    q /= np.linalg.norm(q, axis=1, keepdims=True)  # the log's float32 quaternions
    z = np.array([m["position_ned_m"][2] for m in truth])
    for h, lo, hi in zip(holds, starts, [*starts[1:], np.inf], strict=True):
        run = (t >= lo) & (t < hi)
        # the angle of q0^-1 q, from the norm of its vector part (arccos of the dot
        # product is ill-conditioned near 0)
        rel = (
            Rotation.from_quat(q[run][:, [1, 2, 3, 0]])
            * Rotation.from_quat(q[run][0, [1, 2, 3, 0]]).inv()
        )
        angle = np.degrees(rel.magnitude()).max()
        dz = np.abs(z[run] - z[run][0]).max()
        assert h["max_attitude_deg"] == pytest.approx(angle, rel=0.01, abs=1e-6)
        assert h["max_altitude_dev_m"] == pytest.approx(dz, rel=0.01, abs=1e-9)
        assert h["duration_s"] == pytest.approx(10.0)
        # issue 2: hover within 0.5 deg and 5 cm over 10 s, here with a noisy IMU
        assert h["max_attitude_deg"] < 0.5 and h["max_altitude_dev_m"] < 0.05


def test_the_summary_compares_each_step_with_indi_on_the_same_step(tmp_path, capsys):
    # two yaw steps of different size and an a_z step: each law's coupling ratio is
    # against INDI's peak on the same step, and an a_z step (its peak is the step) has none
    seq = tmp_path / "mixed.toml"
    seq.write_text(
        'name = "mixed"\ncontrollers = ["andi", "indi"]\nlead = "1 s"\nrest = "1.5 s"\n'
        + "".join(
            f'[[segments]]\nkind = "step"\naxis = "{axis}"\namplitude = "{amp}"\n'
            'duration = "0.5 s"\n'
            for axis, amp in (
                ("r_dot", "1 rad/s^2"),
                ("r_dot", "-0.5 rad/s^2"),
                ("a_z", "-1 m/s^2"),
            )
        )
    )
    log = tmp_path / "mixed.mcap"
    assert main(["hil", "-s", str(seq), "--out", str(log), "--json"]) == 0
    results = json.loads(capsys.readouterr().out)["results"]
    indi = {(r["axis"], r["amplitude"]): r["peak_az"] for r in results if r["controller"] == "indi"}
    assert main(["hil", "-s", str(seq), "--out", str(log)]) == 0
    rows = [
        [cell.strip() for cell in line.split("│")[1:-1]]
        for line in capsys.readouterr().out.splitlines()
        if line.startswith("│")
    ]
    assert len(rows) == 6
    for controller, axis, step, *_, ratio in rows:
        r = next(
            x
            for x in results
            if (x["controller"], x["axis"], f"{x['amplitude']:+g}") == (controller, axis, step)
        )
        if axis == "a_z":
            assert ratio == "-"
        else:
            expected = abs(r["peak_az"]) / abs(indi[axis, r["amplitude"]])
            assert float(ratio) == pytest.approx(expected, abs=6e-4)
    assert {row[-1] for row in rows if row[0] == "indi" and row[1] == "r_dot"} == {"1.000"}
    assert main(["logs", "analyze", str(log), "--json"]) == 0
    groups = json.loads(capsys.readouterr().out)["steps"]
    assert [g["peak_az_ratio_to_indi"] for g in groups if g["axis"] == "a_z"] == [None, None]


def test_repetitions_of_a_step_are_one_row_with_their_mean_and_spread(tmp_path, capsys):
    seq = tmp_path / "three.toml"
    seq.write_text(
        'name = "three"\ncontrollers = ["andi", "indi"]\nrepetitions = 3\nlead = "0.5 s"\n'
        'rest = "1.5 s"\n[[segments]]\nkind = "step"\naxis = "r_dot"\n'
        'amplitude = "1 rad/s^2"\nduration = "0.5 s"\n'
    )
    argv = ["hil", "-s", str(seq), "--noise", "--seed", "3", "--out", str(tmp_path / "x.mcap")]
    assert main([*argv, "--json"]) == 0
    results = json.loads(capsys.readouterr().out)["results"]
    assert len(results) == 6
    assert main(argv) == 0
    rows = [
        [cell.strip() for cell in line.split("│")[1:-1]]
        for line in capsys.readouterr().out.splitlines()
        if line.startswith("│")
    ]
    assert [row[:4] for row in rows] == [["andi", "r_dot", "+1", "3"], ["indi", "r_dot", "+1", "3"]]
    peaks = {}
    for row in rows:
        mine = [r for r in results if r["controller"] == row[0]]
        rise = np.array([r["rise_time_s"] for r in mine]) * 1e3
        assert row[4] == f"{rise.mean():.1f} +/- {rise.std(ddof=1):.1f}"
        peak = np.array([r["peak_az"] for r in mine])
        assert row[5] == f"{peak.mean():+.4f} +/- {peak.std(ddof=1):.4f}"
        peaks[row[0]] = peak.mean()
    assert float(rows[0][6]) == pytest.approx(abs(peaks["andi"] / peaks["indi"]), abs=6e-4)


@pytest.mark.parametrize("argv", [[], ["logs"], ["study"]], ids=["bare", "logs", "study"])
def test_a_command_group_without_a_command_prints_its_help_and_says_what_to_type(argv, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 2
    assert "Usage:" in captured.out and "COMMAND" in captured.out  # the help, listing them
    (line,) = captured.err.splitlines()
    path = " ".join(["vsqp-link", *argv])
    assert line.startswith("vsqp-link: error: ") and line != "vsqp-link: error: "
    assert f"type {path} COMMAND" in line and f"{path} COMMAND --help" in line


def test_bare_vsqp_link_as_a_user_runs_it_ends_in_a_line_that_says_what_to_type():
    run = subprocess.run([sys.executable, "-m", "vsqp_link"], capture_output=True, text=True)
    assert run.returncode == 2 and "Usage:" in run.stdout
    assert run.stderr.splitlines() == [
        "vsqp-link: error: no command given: type vsqp-link COMMAND, one of those listed "
        "above (vsqp-link COMMAND --help for its options)"
    ]
