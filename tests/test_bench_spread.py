"""`vsqp-link bench` reports a repeated figure as its median with its range: held to
numpy's median and the plain extremes of the same passes, and the table shows them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vsqp_link.bench.spread import spread, spreads


@given(st.lists(st.floats(-1e9, 1e9, allow_nan=False), min_size=1, max_size=9))
def test_a_figure_is_the_median_of_its_passes_with_their_least_and_most(values):
    got = spread("x", values)
    assert got == {"x": float(np.median(values)), "x_min": min(values), "x_max": max(values)}
    assert got["x_min"] <= got["x"] <= got["x_max"]


def test_spreads_takes_each_figure_over_the_passes_and_none_is_no_figure():
    runs = [{"a": 3.0, "b": 1.0}, {"a": 1.0, "b": 5.0}, {"a": 2.0, "b": 2.0}]
    assert spreads(runs, ["a", "b"]) == {
        "a": 2.0,
        "a_min": 1.0,
        "a_max": 3.0,
        "b": 2.0,
        "b_min": 1.0,
        "b_max": 5.0,
    }
    with pytest.raises(ValueError, match="no measurement"):
        spread("x", [])


def test_the_bench_table_shows_the_median_and_the_range_beside_it(monkeypatch, capsys):
    import vsqp_link.bench as bench
    from vsqp_link.cli import main

    figures = {"kernel": "compiled", **spread("sim_x_realtime", [400.0, 410.0, 380.0])}
    monkeypatch.setattr(bench, "run_all", lambda **_: figures)
    assert main(["bench", "--only", "loop"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if "sim_x_realtime" in line]
    assert len(rows) == 1 and "400" in rows[0] and "380 - 410" in rows[0]
