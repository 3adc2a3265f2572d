"""The run's policy `vsqp-link hil` asks ``hil/runs.py`` for: which option combinations
it refuses, the link's rates of a plan, which runs flew and how each ended."""

from __future__ import annotations

import pytest

from vsqp_link.airframe import default_airframe
from vsqp_link.errors import ConfigError
from vsqp_link.hil.bridge import RunOutcome
from vsqp_link.hil.runs import (
    check_duration,
    check_plan_link,
    flown_and_disarmed,
    link_rates,
    run_ended,
)
from vsqp_link.plans import parse_plan, resolve_plan

AF = default_airframe()

RAMP = """name = "ramp"
[[segments]]
kind = "ramp"
axis = "a_z"
amplitude = "-1 m/s^2"
duration = "1 s"
"""


def test_the_reference_is_sent_each_tick_only_where_a_ramp_or_chirp_moves_it_each_tick():
    af = AF.with_control_rate(400.0)
    ramp = link_rates(af, parse_plan(RAMP, "ramp.toml", af))
    assert (ramp.sensor_hz, ramp.reference_hz) == (400.0, 400.0)
    step = link_rates(af, resolve_plan("yaw-step", af))
    assert (step.sensor_hz, step.reference_hz) == (400.0, 10.0)


def test_duration_serves_px4_only_over_a_link_without_a_sequence():
    check_duration(None, None, "yaw-step")
    check_duration(30.0, "tcpin:127.0.0.1:4560", None)
    for port, sequence in ((None, None), ("tcpin:127.0.0.1:4560", "yaw-step")):
        with pytest.raises(ConfigError, match="--duration"):
            check_duration(30.0, port, sequence)


def test_a_bench_plan_flies_in_loopback_and_a_takeoff_over_a_link():
    bench, px4 = resolve_plan("motor-id", AF), resolve_plan("px4-yaw-step", AF)
    check_plan_link(bench, None, dry_run=False)
    with pytest.raises(ConfigError, match="motor test-bench"):
        check_plan_link(bench, "udpin:127.0.0.1:14560", dry_run=False)
    check_plan_link(px4, "tcpin:127.0.0.1:4560", dry_run=False)
    check_plan_link(px4, None, dry_run=True)  # (a dry run prints it)
    with pytest.raises(ConfigError, match="PX4 flies it"):
        check_plan_link(px4, None, dry_run=False)


def _outcome(ticks: int, armed: int, **ended: object) -> RunOutcome:
    o = RunOutcome("andi", "yaw-step", 0, 0, ticks * 2000, ticks=ticks, armed_ticks=armed)
    for key, value in ended.items():
        setattr(o, key, value)
    return o


def test_a_run_never_armed_flew_nothing_and_each_run_says_how_it_ended():
    flown, idle, partly, empty = _outcome(10, 10), _outcome(10, 0), _outcome(10, 4), _outcome(0, 0)
    assert flown_and_disarmed([flown, idle, partly, empty]) == ([flown, partly, empty], [idle])
    assert run_ended(flown) == "completed"
    assert run_ended(_outcome(5, 5, interrupted=True, aborted="tilt")) == "interrupted"
    assert run_ended(_outcome(5, 5, aborted="tilt")) == "aborted"
    assert run_ended(_outcome(5, 5, lost="silent for 1 s")) == "lost"
