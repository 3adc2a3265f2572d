"""``vsqp-link hil`` as a user runs it: PX4's simulator port, a sequence file in
loopback and against ``vsqp-link fc``, confirmation before real hardware."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import G_STEP, assert_same_results, commands, indi_az_peak, run_cli
from hil_peer import (
    PtyCable,
    fc_process,
    free_tcp_port,
    free_udp_port,
)

from vsqp_link.logs.reader import read_topic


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
        fc_out, fc_err = fc.stdout.read(), fc.said()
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


@pytest.mark.slow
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


HEXA = Path(__file__).parents[1] / "docs" / "examples" / "hexa.toml"


def _table(out: str) -> list[list[str]]:
    return [
        [c.strip() for c in line.strip().strip("│").split("│")]
        for line in out.splitlines()
        if line.startswith("│")
    ]


def test_a_ratio_to_an_indi_peak_within_the_resolution_is_na_and_says_why_once(tmp_path, capsys):
    """The hexacopter's equal motors do not couple yaw into a_z: INDI's peak on the
    yaw step, 5e-7, is below two of float32's steps of g (the law's and the log's
    rounding of a_z). Its table prints n/a for every ratio and one line under it; the
    JSON null and the reason, against the same reference."""
    code, out, err = run_cli(
        capsys, "hil", "-a", str(HEXA), "--json", "--out", str(tmp_path / "j.mcap")
    )
    assert code == 0, err
    doc = json.loads(out)
    indi = next(r["peak_az"] for r in doc["results"] if r["controller"] == "indi")
    assert abs(indi) <= 2 * G_STEP
    assert [s["controller"] for s in doc["steps"]] == ["andi", "indi", "ll-indi"]
    for s in doc["steps"]:
        assert s["peak_az_ratio_to_indi"] is None
        assert s["peak_az_ratio_reason"] == "INDI's peak a_z is within the resolution"
        assert s["reference_peak_az"] == indi
    code, out, err = run_cli(capsys, "hil", "-a", str(HEXA), "--out", str(tmp_path / "t.mcap"))
    assert code == 0, err
    rows = _table(out)
    assert len(rows) == 3 and [r[-1] for r in rows] == ["n/a"] * 3
    text = " ".join(out.split())
    assert text.count("n/a:") == 1
    assert f"r_dot +1 ({indi:+.1e} m/s^2)" in text and f"{2 * G_STEP:.1e} m/s^2" in text


def test_hil_json_carries_the_table_with_compare_s_ratios(tmp_path, capsys):
    """`hil --compare LOG`: the ratio of ANDI's peak to the INDI peak of LOG (read from
    its ticks with the mcap library), in the JSON's steps as in the table's row."""
    other = tmp_path / "indi.mcap"
    code, _, err = run_cli(capsys, "hil", "-s", "roll-step", "-c", "indi", "--out", str(other))
    assert code == 0, err
    reference = indi_az_peak(other)
    args = ["hil", "-s", "roll-step", "-c", "andi", "--compare", str(other)]
    code, out, err = run_cli(capsys, *args, "--json", "--out", str(tmp_path / "j.mcap"))
    assert code == 0, err
    doc = json.loads(out)
    (step,) = doc["steps"]
    (result,) = doc["results"]
    assert doc["compare"] == str(other)
    assert step["reference_peak_az"] == pytest.approx(reference, rel=1e-6)
    assert step["peak_az_ratio_to_indi"] == pytest.approx(
        abs(result["peak_az"]) / abs(reference), rel=1e-6
    )
    assert step["peak_az_ratio_reason"] is None
    code, out, err = run_cli(capsys, *args, "--out", str(tmp_path / "t.mcap"))
    assert code == 0, err
    (row,) = _table(out)
    assert row == [
        "andi",
        "p_dot",
        "+4",
        f"{step['rise_time_s'] * 1e3:.1f}",
        f"{step['peak_az']:+.4f}",
        f"{step['peak_az_ratio_to_indi']:.3f}",
    ]
    assert f"{doc['messages']} messages recorded" in out
    # the wall time in the unit that shows it: a loopback run of seconds takes
    # milliseconds, which "0.0 s" would print as nothing
    ((number, unit),) = re.findall(r"s simulated in (\d+(?:\.\d)?) (ms|s) ", out)
    wall_s = float(number) * (1e-3 if unit == "ms" else 1.0)
    assert wall_s > 0 and (unit == "ms") == (wall_s < 1.0)


TILTY = """name = "tilty"
lead = "0.5 s"
rest = "0.5 s"
[limits]
max_attitude = "2 deg"
[[segments]]
kind = "step"
axis = "p_dot"
amplitude = "4 rad/s^2"
duration = "0.5 s"
"""
"""A roll step that tilts the vehicle beyond its limit: aborted inside the step."""


def test_an_aborted_run_says_what_it_flew_not_that_it_had_no_step(tmp_path, capsys):
    seq = tmp_path / "tilty.toml"
    seq.write_text(TILTY)
    log = tmp_path / "tilty.mcap"
    code, out, err = run_cli(capsys, "hil", "-s", str(seq), "-c", "andi", "--out", str(log))
    assert code == 3 and "aborted: tilt" in err
    text = " ".join(out.split())
    assert "no step on an inner-loop output" not in text  # it had one: the abort ended it
    _, markers = read_topic(log, "/vsqp/markers")
    (abort,) = [m for m in markers if m["kind"] == "abort"]
    at_s = abort["timestamp"]["sec"] + abort["timestamp"]["nsec"] * 1e-9
    # 0.5 s of lead, the 0.5 s step, 0.5 s of rest: 1.5 s
    assert f"andi: aborted at {at_s:.1f} s of 1.5 s ({abort['note']}): 0 of 1 step flown" in text
    code, out, _ = run_cli(
        capsys, "hil", "-s", str(seq), "-c", "andi", "--json", "--out", str(tmp_path / "j.mcap")
    )
    (run,) = json.loads(out)["runs"]
    assert run["abort"] == abort["note"] and run["aborted_at_s"] == pytest.approx(at_s)
