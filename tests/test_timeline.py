"""Step schedules: references per tick, events, and file errors."""

from __future__ import annotations

import numpy as np
import pytest

from vsqp_link.errors import SequenceError
from vsqp_link.plans import builtin_timeline, resolve_plan
from vsqp_link.timeline import (
    EventKind,
    Step,
    Timeline,
)

HOVER = np.array([-9.80665, 0.0, 0.0, 0.0])


def test_yaw_step_schedule_steps_r_dot_and_leaves_the_rest_to_the_outer_loops():
    s = builtin_timeline("yaw-step").schedule(500.0, HOVER)
    before, during, after = s.reference(499), s.reference(500), s.reference(1000)
    assert not before.active.any() and not after.active.any()
    np.testing.assert_array_equal(during.active, [False, False, False, True])
    assert during.values[3] == 1.0
    assert [(e.tick, e.kind) for e in s.events] == [
        (500, EventKind.STEP_START),
        (1000, EventKind.STEP_END),
    ]
    assert s.n_ticks == 2000


def test_a_z_step_is_relative_to_hover():
    seq = Timeline("az", 1.0, (Step("a_z", 0.5, 0.2, 0.3),))
    ref = seq.schedule(500.0, HOVER).reference(150)
    assert ref.values[0] == pytest.approx(-9.80665 + 0.5)


def test_back_to_back_steps_hand_over_at_one_tick():
    seq = Timeline("two", 1.0, (Step("p_dot", 1.0, 0.1, 0.2), Step("p_dot", -1.0, 0.3, 0.2)))
    s = seq.schedule(500.0, HOVER)
    assert s.reference(149).values[1] == 1.0 and s.reference(149).active[1]
    assert s.reference(150).values[1] == -1.0 and s.reference(150).active[1]
    assert not s.reference(250).active[1]
    assert s.reference(160) is s.reference(170)  # one object while nothing changes


def test_unknown_sequence_name_lists_the_built_ins():
    with pytest.raises(SequenceError, match="yaw-step, roll-step"):
        resolve_plan("nope")
