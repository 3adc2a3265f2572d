"""The sequence language: parsing, errors with file/line/key, compiling, shapes, order,
abort limits, and the paper's protocol in one command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from vsqp_link.airframe import OUTPUTS, default_airframe
from vsqp_link.cli import main
from vsqp_link.control import ControllerKind
from vsqp_link.errors import SequenceError
from vsqp_link.logs.reader import read_topic
from vsqp_link.plans import (
    BUILTIN_NAMES,
    BUILTIN_PLANS,
    Order,
    Plan,
    Segment,
    SegmentKind,
    builtin_timeline,
    parse_plan,
    plan_to_toml,
)
from vsqp_link.timeline import Limits

AF = default_airframe()
HOVER = AF.hover_outputs

GOOD = """name = "mine"
description = "a test"
controllers = ["andi", "indi"]
order = "interleaved"
repetitions = 2
lead = "1 s"
rest = "500 ms"

[limits]
max_attitude = "30 deg"

[[segments]]
kind = "step"
name = "yaw"
axis = "r_dot"
amplitude = "1 rad/s^2"
duration = "1 s"

[[segments]]
kind = "hold"
duration = "0.5 s"
"""


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_a_good_file_compiles_into_interleaved_runs():
    plan = parse_plan(GOOD, "mine.toml", AF)
    runs = plan.runs()
    assert [k for k, _ in runs] == [ControllerKind.ANDI, ControllerKind.INDI] * 2
    for _, seq in runs:
        # one repetition per run: lead, the step, the hold, the rest
        assert seq.duration_s == pytest.approx(1.0 + 1.0 + 0.5 + 0.5)
        (step,) = seq.steps
        assert (step.axis, step.amplitude, step.start_s, step.duration_s) == ("r_dot", 1, 1, 1)
        assert seq.limits.max_attitude_rad == pytest.approx(math.radians(30))


@pytest.mark.parametrize(
    ("name", "duration_s", "step"),
    [
        # the paper's section 7: Fig. 6 (yaw) and Fig. 7 (roll); section 6's saturation
        ("yaw-step", 4.0, ("r_dot", 1.0, 1.0, 1.0)),
        ("roll-step", 3.0, ("p_dot", 4.0, 1.0, 0.25)),
        ("yaw-step-large", 4.0, ("r_dot", 2.5, 1.0, 0.5)),
        ("hover", 10.0, None),
    ],
)
def test_the_builtin_timelines_are_the_paper_s_steps(name, duration_s, step):
    """The built-ins exist once, as TOML files: each law flies the same timeline, with
    the duration and the step of the paper's figure."""
    runs = BUILTIN_PLANS[name].runs()
    seq = builtin_timeline(name)
    assert all(t == seq for _, t in runs)
    assert seq.duration_s == pytest.approx(duration_s)
    if step is None:
        assert seq.steps == ()
    else:
        (a,) = seq.steps
        assert (a.axis, a.amplitude, a.start_s, a.duration_s) == pytest.approx(step)


def test_blocked_order_flies_every_repetition_of_a_law_in_one_run():
    plan = parse_plan(GOOD.replace('"interleaved"', '"blocked"'), "b.toml")
    runs = plan.runs()
    assert [k for k, _ in runs] == [ControllerKind.ANDI, ControllerKind.INDI]
    starts = [s.start_s for s in runs[0][1].steps]
    assert starts == [1.0, 1.0 + 2.0]  # step 1 s, hold 0.5 s, rest 0.5 s between


def test_random_order_is_seeded_and_each_repetition_has_every_law():
    text = GOOD.replace('"interleaved"', '"random"').replace("repetitions = 2", "repetitions = 8")
    text = text.replace('["andi", "indi"]', '["andi", "indi", "ll-indi"]')
    plan = parse_plan(text.replace('order = "random"', 'order = "random"\nseed = 5'))
    again = parse_plan(text.replace('order = "random"', 'order = "random"\nseed = 5'))
    other = parse_plan(text.replace('order = "random"', 'order = "random"\nseed = 6'))
    order = [k for k, _ in plan.runs()]
    assert order == [k for k, _ in again.runs()]
    assert order != [k for k, _ in other.runs()]
    for r in range(8):
        assert sorted(order[3 * r : 3 * r + 3]) == sorted(ControllerKind)
    assert len({tuple(order[3 * r : 3 * r + 3]) for r in range(8)}) > 1


def test_shapes_follow_their_closed_forms():
    text = """name = "shapes"
lead = "0.5 s"
rest = "0 s"
[[segments]]
kind = "doublet"
axis = "p_dot"
amplitude = "2 rad/s^2"
duration = "1 s"
[[segments]]
kind = "ramp"
axis = "a_z"
amplitude = "-1 m/s^2"
duration = "1 s"
[[segments]]
kind = "chirp"
axis = "q_dot"
amplitude = "3 deg/s^2"
duration = "2 s"
f0 = "0.5 Hz"
f1 = "4 Hz"
"""
    (_, seq), *_ = parse_plan(text, "shapes.toml", AF).runs(["andi"])
    rate = 500.0
    sched = seq.schedule(rate, HOVER)
    for tick in range(sched.n_ticks):
        t = tick / rate
        ref = sched.reference(tick)
        expect = HOVER.copy()
        if 0.5 <= t < 1.5:
            expect[1] += 2.0 if t < 1.0 else -2.0
        if 1.5 <= t < 2.5:
            expect[0] += -1.0 * (t - 1.5)
        if 2.5 <= t < 4.5:
            tau = t - 2.5
            expect[2] += math.radians(3) * math.sin(
                2 * math.pi * (0.5 * tau + 0.5 * 3.5 * tau**2 / 2.0)
            )
        np.testing.assert_allclose(ref.values, expect, atol=1e-9, err_msg=f"t = {t}")
        assert ref.active[1] == (0.5 <= t < 1.5 - 1e-12)


# -- errors, each with its own message: file, line, key -------------------------------
def _without(text: str, line: str) -> str:
    assert line in text
    return text.replace(line + "\n", "")


BAD = [
    ("bad-toml", "name = \n", "bad.toml: invalid TOML"),
    ("unknown-top-key", "colour = 1\n" + GOOD, "bad.toml:1: colour: unknown key"),
    (
        "unknown-segment-key",
        GOOD.replace('duration = "1 s"', 'duration = "1 s"\nspeed = 2'),
        "bad.toml:18: segments[0].speed: unknown key for a step segment",
    ),
    (
        "unknown-limit",
        GOOD.replace('max_attitude = "30 deg"', 'max_yaw = "3 deg"'),
        "bad.toml:10: limits.max_yaw: unknown limit",
    ),
    ("missing-name", _without(GOOD, 'name = "mine"'), "bad.toml:1: missing key 'name'"),
    (
        "name-wrong-type",
        GOOD.replace('name = "mine"', "name = 3"),
        "bad.toml:1: name: expected a non-empty string",
    ),
    ("empty-sequence", GOOD.split("[[segments]]")[0], "no segments: an empty sequence"),
    (
        "missing-kind",
        GOOD.replace('kind = "step"\n', ""),
        "bad.toml:12: segments[0]: missing key 'kind'",
    ),
    (
        "unknown-kind",
        GOOD.replace('kind = "step"', 'kind = "wiggle"'),
        "bad.toml:13: segments[0].kind: unknown kind 'wiggle'",
    ),
    (
        "missing-axis",
        GOOD.replace('axis = "r_dot"\n', ""),
        "segments[0]: missing key 'axis' for a step segment",
    ),
    (
        "unknown-axis",
        GOOD.replace('"r_dot"', '"yaw_rate"'),
        "bad.toml:15: segments[0].axis: unknown axis 'yaw_rate'",
    ),
    (
        "missing-unit",
        GOOD.replace('amplitude = "1 rad/s^2"', "amplitude = 1.0"),
        "bad.toml:16: segments[0].amplitude: missing unit: write it with the number, as "
        'amplitude = "1.0 rad/s^2"',
    ),
    (
        "wrong-unit",
        GOOD.replace("1 rad/s^2", "1 m/s^2"),
        "segments[0].amplitude: m/s^2 is a unit of acceleration, expected an angular acceleration",
    ),
    (
        "unknown-unit",
        GOOD.replace("1 rad/s^2", "1 furlong"),
        "segments[0].amplitude: unknown unit 'furlong'",
    ),
    (
        "negative-duration",
        GOOD.replace('duration = "1 s"', 'duration = "-1 s"'),
        "bad.toml:17: segments[0].duration: must be positive, got '-1 s'",
    ),
    (
        "duration-under-a-tick",
        GOOD.replace('duration = "1 s"', 'duration = "1 ms"'),
        "bad.toml:17: segments[0].duration: '1 ms' is shorter than one control tick "
        "(2 ms at 500 Hz)",
    ),
    (
        "infinite-amplitude",
        GOOD.replace('amplitude = "1 rad/s^2"', "amplitude = inf"),
        "bad.toml:16: segments[0].amplitude: expected a finite number, got inf",
    ),
    (
        "overflowing-amplitude",
        GOOD.replace("1 rad/s^2", "1e400 rad/s^2"),
        "segments[0].amplitude: expected a finite number, got '1e400 rad/s^2'",
    ),
    (
        "wrong-type-duration",
        GOOD.replace('duration = "1 s"', "duration = [1]"),
        "segments[0].duration: expected a time with its unit",
    ),
    (
        "repetitions-zero",
        GOOD.replace("repetitions = 2", "repetitions = 0"),
        "bad.toml:5: repetitions: expected a whole number from 1 to 10000, got 0",
    ),
    (
        "repetitions-float",
        GOOD.replace("repetitions = 2", "repetitions = 2.5"),
        "repetitions: expected a whole number from 1 to 10000, got 2.5",
    ),
    (
        "repetitions-billion",
        GOOD.replace("repetitions = 2", "repetitions = 1000000000"),
        "repetitions: expected a whole number from 1 to 10000, got 1000000000",
    ),
    (
        "no-controllers",
        GOOD.replace('controllers = ["andi", "indi"]', "controllers = []"),
        "bad.toml:3: controllers: an empty list flies no law",
    ),
    (
        "unknown-controller",
        GOOD.replace('"indi"]', '"pid"]'),
        "bad.toml:3: controllers: unknown control law 'pid'",
    ),
    (
        "duplicate-controller",
        GOOD.replace('["andi", "indi"]', '["andi", "andi"]'),
        "controllers: 'andi' is listed twice",
    ),
    (
        "unknown-order",
        GOOD.replace('"interleaved"', '"shuffled"'),
        "bad.toml:4: order: unknown order 'shuffled'",
    ),
    (
        "duplicate-names",
        GOOD + '\n[[segments]]\nkind = "step"\nname = "yaw"\naxis = "r_dot"\n'
        'amplitude = "0.5 rad/s^2"\nduration = "1 s"\n',
        "segments[2].name: duplicate segment name 'yaw'",
    ),
    (
        "beyond-capability",
        GOOD.replace("1 rad/s^2", "5 rad/s^2"),
        "segments[0].amplitude: 5 rad/s^2 on r_dot is beyond what vsqp can hold from hover "
        "(1.49 rad/s^2)",
    ),
    (
        "chirp-without-f1",
        GOOD.replace('kind = "step"', 'kind = "chirp"\nf0 = "1 Hz"'),
        "segments[0]: missing key 'f1' for a chirp",
    ),
    (
        "negative-limit",
        GOOD.replace('"30 deg"', '"-30 deg"'),
        "limits.max_attitude: must be positive",
    ),
    (
        "hold-with-axis",
        GOOD.replace('kind = "hold"', 'kind = "hold"\naxis = "a_z"'),
        "segments[1].axis: unknown key for a hold segment",
    ),
    (
        "motor-in-flight",
        GOOD.replace(
            'kind = "hold"\nduration = "0.5 s"',
            'kind = "motor"\ncommand = "4000 pprz"\nduration = "1 s"',
        ),
        "segments[0].kind: a motor test-bench sequence takes only motor and hold segments",
    ),
    ("seed-negative", "seed = -1\n" + GOOD, "bad.toml:1: seed: expected a whole number >= 0"),
]


@pytest.mark.parametrize(("text", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_malformed_files_say_where_and_what(text, message):
    with pytest.raises(SequenceError) as info:
        parse_plan(text, "bad.toml", AF)
    assert message in str(info.value)
    assert str(info.value).startswith("bad.toml")


def test_sequence_check_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace('"r_dot"', '"yaw_rate"'))
    code, _, err = run_cli(capsys, "sequence", "check", str(bad))
    assert code == 2 and err.count("\n") == 1
    assert f"{bad}:15: segments[0].axis: unknown axis" in err
    good = tmp_path / "good.toml"
    good.write_text(GOOD)
    code, out, _ = run_cli(capsys, "sequence", "check", str(good))
    assert code == 0 and "ok" in out
    for name in BUILTIN_NAMES:
        assert run_cli(capsys, "sequence", "check", name)[0] == 0


def test_show_prints_the_timeline_and_plots_the_references(tmp_path, capsys):
    good = tmp_path / "good.toml"
    good.write_text(GOOD)
    png = tmp_path / "refs.png"
    code, out, _ = run_cli(capsys, "sequence", "show", str(good), "--plot", str(png))
    assert code == 0
    assert out.count("r_dot") == 4  # 2 repetitions x 2 laws
    assert png.stat().st_size > 10_000
    code, out, _ = run_cli(
        capsys, "hil", "--sequence", str(good), "--dry-run", "--out", str(tmp_path / "never.mcap")
    )
    assert code == 0 and "4 runs" in out
    assert not (tmp_path / "never.mcap").exists()


def test_show_gives_attitude_and_rate_steps_in_the_degrees_they_were_written_in(capsys):
    text = GOOD.replace(
        'axis = "r_dot"\namplitude = "1 rad/s^2"', 'axis = "roll"\namplitude = "5 deg"'
    ).replace('kind = "hold"\n', 'kind = "step"\naxis = "r"\namplitude = "-20 deg/s"\n')
    plan = parse_plan(text, "deg.toml", AF)
    roll, rate = plan.segments
    assert roll.amplitude == pytest.approx(math.radians(5))
    assert rate.amplitude == pytest.approx(math.radians(-20))
    from vsqp_link.plans import _amplitude_text

    assert _amplitude_text(roll) == "+0.08727 rad (+5 deg)"
    assert _amplitude_text(rate) == "-0.3491 rad/s (-20 deg/s)"


# -- property-based -------------------------------------------------------------------
AMPLITUDE = st.floats(-1.0, 1.0, allow_nan=False).filter(lambda a: abs(a) > 1e-3)
DURATION = st.floats(0.01, 3.0, allow_nan=False)


@st.composite
def segments(draw):
    kind = draw(
        st.sampled_from(
            [
                SegmentKind.HOLD,
                *[
                    k
                    for k in SegmentKind
                    if k
                    in (
                        SegmentKind.STEP,
                        SegmentKind.DOUBLET,
                        SegmentKind.RAMP,
                        SegmentKind.CHIRP,
                        SegmentKind.ARM,
                        SegmentKind.DISARM,
                    )
                ],
            ]
        )
    )
    if kind in (SegmentKind.ARM, SegmentKind.DISARM):
        return Segment(kind)
    if kind is SegmentKind.HOLD:
        return Segment(kind, draw(DURATION))
    axis = draw(st.sampled_from(OUTPUTS))
    extra = {}
    if kind is SegmentKind.CHIRP:
        extra = {"f0_hz": draw(st.floats(0.1, 5)), "f1_hz": draw(st.floats(0.1, 20))}
    return Segment(kind, draw(DURATION), axis, draw(AMPLITUDE), **extra)


@st.composite
def plans(draw):
    segs = draw(st.lists(segments(), min_size=1, max_size=5))
    if not any(s.duration_s > 0 for s in segs):
        segs.append(Segment(SegmentKind.HOLD, 1.0))
    laws = draw(st.lists(st.sampled_from(["andi", "indi", "ll-indi"]), unique=True, max_size=3))
    limits = Limits(
        max_attitude_rad=draw(st.one_of(st.none(), st.floats(0.1, 1.5))),
        min_altitude_m=draw(st.one_of(st.none(), st.floats(0.0, 5.0))),
    )
    return Plan(
        name=draw(st.text("abcdefgh-_ ", min_size=1, max_size=12)).strip() or "p",
        segments=tuple(segs),
        description=draw(st.text(st.characters(blacklist_categories=("Cs",)), max_size=20)),
        repetitions=draw(st.integers(1, 4)),
        lead_s=draw(st.floats(0, 2)),
        rest_s=draw(st.floats(0, 2)),
        controllers=tuple(laws),
        order=draw(st.sampled_from(Order)),
        seed=draw(st.integers(0, 1000)),
        limits=limits,
    )


@settings(max_examples=150, deadline=None)
@given(plans())
# found by CI: a zero-length segment closing a run started 1 ulp after the next run
@example(
    Plan(
        name="_",
        segments=(
            Segment(SegmentKind.HOLD, 1.0),
            Segment(SegmentKind.HOLD, 1.1508353350622604),
            Segment(SegmentKind.ARM),
        ),
        repetitions=3,
    )
)
def test_random_valid_sequences_round_trip_through_parse_and_show(plan):
    text = plan_to_toml(plan)
    back = parse_plan(text, "rt.toml", AF)
    assert back == plan
    rows = back.timeline_rows()
    n_laws = len(back.kinds())
    assert len(rows) == len(plan.segments) * plan.repetitions * n_laws
    # runs fly one after another, each segment after the last: starts never go back
    starts = [r.start_s for r in rows]
    assert starts == sorted(starts)
    total = sum(seq.duration_s for _, seq in back.runs())
    assert rows[-1].start_s <= total + 1e-9


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_never_crash_the_sequence_parser(data):
    try:
        parse_plan(data.decode("utf-8", errors="replace"), "fuzz.toml", AF)
    except SequenceError as exc:
        assert str(exc).startswith("fuzz.toml")


# -- flying ---------------------------------------------------------------------------
ABORT = """name = "too-much-roll"
controllers = ["andi", "indi"]
repetitions = 3
lead = "0.5 s"
rest = "1 s"

[limits]
max_attitude = "10 deg"

[[segments]]
kind = "step"
axis = "p_dot"
amplitude = "20 rad/s^2"
duration = "500 ms"
"""


def test_an_attitude_breach_aborts_holds_hover_exits_non_zero_and_the_log_is_complete(
    tmp_path, capsys
):
    path, log = tmp_path / "abort.toml", tmp_path / "abort.mcap"
    path.write_text(ABORT)
    code, out, err = run_cli(capsys, "hil", "--sequence", str(path), "--json", "--out", str(log))
    assert code == 3
    assert "aborted: tilt" in err and "beyond the limit 10 deg" in err and err.count("\n") == 1
    _, markers = read_topic(log, "/vsqp/markers")
    kinds = [m["kind"] for m in markers]
    assert "abort" in kinds
    abort = markers[kinds.index("abort")]
    assert abort["controller"] == "andi" and "tilt" in abort["note"]
    # nothing more flew: one run, ended 2 s of hover after the abort
    assert {m["controller"] for m in markers} == {"andi"}
    t_abort = abort["timestamp"]["sec"] + abort["timestamp"]["nsec"] * 1e-9
    end = markers[-1]
    assert end["kind"] == "run_end" and end["note"] == "aborted"
    assert end["timestamp"]["sec"] + end["timestamp"]["nsec"] * 1e-9 == pytest.approx(t_abort + 2.0)
    # the outer loops brought it back towards level
    times, truth = read_topic(log, "/vsqp/truth")
    q = np.array([[m["attitude"][k] for k in "wxyz"] for m in truth])
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1)))
    assert tilt[-1] < 2.0 and tilt.max() > 10.0
    _, events = read_topic(log, "/vsqp/events")
    assert any("aborted" in e["message"] and e["level"] == 4 for e in events)


def test_the_paper_protocol_in_one_command_reproduces_results_1_and_2(tmp_path, capsys):
    log = tmp_path / "paper.mcap"
    code, out, err = run_cli(capsys, "hil", "--sequence", "paper", "--json", "--out", str(log))
    assert code == 0, err
    results = json.loads(out)["results"]
    assert len(results) == 3 * 2 * 10
    # every step starts from hover: each has its rise time, and the truth on its axis
    # just before it is within 5 % of its amplitude of the hover value (0)
    assert all(r["rise_time_s"] is not None for r in results)
    marker_t, markers = read_topic(log, "/vsqp/markers")
    t, truth = read_topic(log, "/vsqp/truth")
    for when, m in zip(marker_t, markers, strict=True):
        if m["kind"] == "step_start":
            y = [x["outputs"][m["axis"]] for x in truth[np.searchsorted(t, when) - 10 :][:11]]
            assert np.abs(y).max() < 0.05 * m["amplitude"], m
    code, out, err = run_cli(capsys, "logs", "analyze", str(log), "--json", "--cutoff", "none")
    assert code == 0, err
    groups = {(g["controller"], g["axis"]): g for g in json.loads(out)["steps"]}
    assert len(groups) == 6
    for key in groups:
        assert groups[key]["repetitions"] == 10
    yaw = {c: groups[c, "r_dot"] for c in ("andi", "indi", "ll-indi")}
    roll = {c: groups[c, "p_dot"] for c in ("andi", "indi", "ll-indi")}
    # result 1: INDI's a_z peak clearly positive, ANDI's and LL-INDI's within 10 % of it
    indi_peak = yaw["indi"]["peak_az_mean"]
    assert indi_peak > 0.03
    for c in ("andi", "ll-indi"):
        assert abs(yaw[c]["peak_az_mean"]) <= 0.1 * indi_peak
    rises = [yaw[c]["rise_time_s"] for c in yaw]
    assert max(rises) <= 1.3 * min(rises)
    # result 2: ANDI and INDI follow the fast actuators, LL-INDI lags
    assert roll["indi"]["rise_time_s"] == pytest.approx(roll["andi"]["rise_time_s"], rel=0.1)
    assert roll["ll-indi"]["rise_time_s"] >= 1.2 * roll["andi"]["rise_time_s"]


def test_outer_loop_steps_hold_an_angle_and_a_rate(tmp_path, capsys):
    text = """name = "outer"
controllers = ["andi"]
lead = "1 s"
rest = "1 s"
[[segments]]
kind = "step"
axis = "roll"
amplitude = "10 deg"
duration = "2 s"
[[segments]]
kind = "step"
axis = "r"
amplitude = "20 deg/s"
duration = "2 s"
"""
    path, log = tmp_path / "outer.toml", tmp_path / "outer.mcap"
    path.write_text(text)
    assert run_cli(capsys, "hil", "-s", str(path), "--out", str(log))[0] == 0
    times, truth = read_topic(log, "/vsqp/truth")
    t = (times - times[0]) * 1e-9
    q = np.array([[m["attitude"][k] for k in "wxyz"] for m in truth])
    w = np.array([m["rates_rad_s"] for m in truth])
    roll = np.degrees(
        np.arctan2(
            2 * (q[:, 0] * q[:, 1] + q[:, 2] * q[:, 3]), 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)
        )
    )
    # a critically damped attitude loop at 6 rad/s settles well within a second
    held = (t > 2.2) & (t < 3.0)
    assert np.all(np.abs(roll[held] - 10.0) < 0.5)
    # the yaw-rate loop (gain 2 zeta w_n = 5.4 /s) reaches 20 deg/s
    rate = (t > 4.2) & (t < 5.0)
    assert np.all(np.abs(np.degrees(w[rate, 2]) - 20.0) < 0.5)
    assert abs(roll[-1]) < 0.5  # level again


def test_a_sequence_file_that_cannot_be_read_says_why_in_words(tmp_path):
    from vsqp_link.plans import load_plan

    folder, binary = tmp_path / "folder.toml", tmp_path / "binary.toml"
    folder.mkdir()
    binary.write_bytes(b"\xff\xfe")
    for path, match in (
        (folder, "cannot read sequence file: it is a folder"),
        (tmp_path / "missing.toml", "cannot read sequence file: No such file or directory"),
        (binary, "not a text file"),
        (Path("/dev/zero"), "cannot read sequence file: not a regular file"),  # no end
    ):
        with pytest.raises(SequenceError, match=match) as info:
            load_plan(path)
        assert str(info.value).startswith(str(path)) and "Errno" not in str(info.value)
