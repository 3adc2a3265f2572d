"""Coupling analysis against the paper's closed forms and the time-domain simulation."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import INNER_ONLY, fly
from scipy import signal

from vsqp_link.airframe import GRAVITY_M_S2, Airframe, Motor
from vsqp_link.analysis.coupling import (
    closed_form_peak,
    continuous_loop,
    coupling_report,
    discrete_loop,
    find_peak,
    heterogeneity_sweep,
)
from vsqp_link.cli import main
from vsqp_link.control import (
    ControllerConfig,
    ControllerKind,
    FilterForm,
    LawConfig,
    PipelineConfig,
)
from vsqp_link.errors import AirframeError
from vsqp_link.timeline import Step, Timeline

A_Z, R_DOT = 0, 3


def paper_k(k1, k2, tau1, tau2, e1, e2, m, izz):
    """(22): K = Izz k1 k2 (e1 - e2) / (m (k1 tau2 + k2 tau1)); peak (27) |K|/(e1+e2)."""
    return izz * k1 * k2 * (e1 - e2) / (m * (k1 * tau2 + k2 * tau1))


def test_vsqp_indi_yaw_to_az_peak_is_the_closed_form(vsqp):
    report = coupling_report(vsqp)
    peak = next(
        p
        for p in report.peaks
        if p.controller == "indi" and p.input == "r_dot" and p.output == "a_z"
    )
    K = paper_k(5.005e-3, 1.370e-3, 0.150e-3, 0.258e-3, 22.0, 29.0, 6.5, 1.2842)
    assert peak.magnitude == pytest.approx(abs(K) / 51.0, rel=5e-3)
    assert peak.frequency_rad_s == pytest.approx(np.sqrt(22.0 * 29.0), rel=5e-3)
    assert peak.magnitude == pytest.approx(0.1242, abs=1e-4)
    assert peak.predicted_magnitude == pytest.approx(peak.magnitude, rel=5e-3)
    assert report.strongest("indi") == peak
    for p in report.peaks:
        if p.controller in ("andi", "ll-indi"):
            assert p.decoupled and p.predicted_magnitude is None


def _random_vsqp_like(rng) -> tuple[Airframe, tuple] | None:
    k1, k2 = rng.uniform(1e-3, 1e-2), rng.uniform(3e-4, 5e-3)
    tau1, tau2 = k1 * rng.uniform(0.01, 0.1), k2 * rng.uniform(0.05, 0.4)
    beta1, beta2 = rng.uniform(0, 5e-5), rng.uniform(0, 5e-6)
    e1 = rng.uniform(8.0, 40.0)
    e2 = e1 * rng.uniform(1.05, 6.0)
    l1, l2 = rng.uniform(0.2, 0.7), rng.uniform(0.2, 0.7)
    u1 = rng.uniform(2000, 7000)
    u2 = u1 * tau1 / tau2
    mass = (2 * k1 * u1 + 2 * k2 * u2) / GRAVITY_M_S2
    inertia = rng.uniform(0.01, 2.0, 3)

    def motor(name, x, y, sign, k, tau, beta, e):
        return Motor(name, np.array([x, y, 0.0]), sign, k, tau, beta, e)

    motors = (
        motor("front", l1, 0, 1, k1, tau1, beta1, e1),
        motor("right", 0, l2, -1, k2, tau2, beta2, e2),
        motor("back", -l1, 0, 1, k1, tau1, beta1, e1),
        motor("left", 0, -l2, -1, k2, tau2, beta2, e2),
    )
    try:
        af = Airframe("random", mass, inertia, motors)
    except AirframeError:
        return None
    return af, (k1, k2, tau1, tau2, e1, e2, mass, inertia[2])


def test_numeric_peak_equals_closed_form_on_random_two_motor_type_airframes():
    rng = np.random.default_rng(26)
    checked = 0
    while checked < 300:
        drawn = _random_vsqp_like(rng)
        if drawn is None:
            continue
        af, (k1, k2, tau1, tau2, e1, e2, mass, izz) = drawn
        loop = continuous_loop(af, ControllerKind.INDI)
        K = paper_k(k1, k2, tau1, tau2, e1, e2, mass, izz)
        mag, freq = find_peak(loop, A_Z, R_DOT)
        assert mag == pytest.approx(abs(K) / (e1 + e2), rel=5e-3)
        assert freq == pytest.approx(np.sqrt(e1 * e2), rel=5e-3)
        # the generalised closed form on every other off-diagonal entry too
        for i in range(4):
            for j in range(4):
                pred = closed_form_peak(af, i, j)
                if i == j or pred is None or pred[0] < 1e-6 * abs(K):
                    continue
                mag, freq = find_peak(loop, i, j)
                assert mag == pytest.approx(pred[0], rel=5e-3)
                assert freq == pytest.approx(pred[1], rel=5e-3)
        checked += 1


def test_indi_diagonals_lie_between_first_orders_andi_keeps_eps_y(vsqp):
    report = coupling_report(vsqp)
    bw = {(b.controller, b.output): b for b in report.bandwidths}
    assert all(bw["indi", o].between_first_orders for o in ("a_z", "p_dot", "q_dot", "r_dot"))
    for out, e in zip(("a_z", "p_dot", "q_dot", "r_dot"), vsqp.eps_y, strict=True):
        assert bw["andi", out].bandwidth_rad_s == pytest.approx(e, rel=1e-6)
        assert bw["ll-indi", out].bandwidth_rad_s == pytest.approx(22.0, rel=1e-6)


STEP = Timeline("unit-yaw", 0.6, (Step("r_dot", 1.0, 0.1, 0.5),))


@pytest.mark.parametrize("kind", list(ControllerKind), ids=lambda k: k.value)
@pytest.mark.parametrize(
    "pipeline",
    [PipelineConfig(FilterForm.COMPLEMENTARY, 20.0), PipelineConfig(FilterForm.SYNCHRONOUS, 10.0)],
    ids=["complementary-20Hz", "synchronous-10Hz"],
)
def test_discrete_analysis_step_response_matches_the_simulation(vsqp, kind, pipeline):
    law = LawConfig(kind=kind, pipeline=pipeline)
    loop = discrete_loop(vsqp, law)
    _, trace = fly(vsqp, ControllerConfig(law, INNER_ONLY), STEP)
    y = trace.array("outputs")[:, 0, :]
    y = y[50:] - y[50]  # from the step tick on, deviation from hover
    _, (expected,) = signal.dstep(
        (loop.A, loop.B[:, [R_DOT]], loop.C, np.zeros((4, 1)), loop.dt), n=len(y)
    )
    np.testing.assert_allclose(y, expected, atol=1e-6)
    assert np.abs(y).max() > 0.5  # the step really moved the loop


def test_coupling_grows_with_actuator_heterogeneity(vsqp):
    rows = heterogeneity_sweep(vsqp, np.array([1.0, 1.5, 3.0, 10.0]))
    assert rows[0][1].decoupled
    peaks = [p.magnitude for _, p in rows]
    assert peaks[1] < peaks[2] < peaks[3]
    for _, p in rows[1:]:
        assert (p.input, p.output) == ("r_dot", "a_z")
        assert p.magnitude == pytest.approx(p.predicted_magnitude, rel=5e-3)


def test_coupling_json_contract(capsys):
    assert main(["coupling", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["airframe"] == "vsqp"
    keys = {
        "controller",
        "input",
        "output",
        "magnitude",
        "frequency_rad_s",
        "predicted_magnitude",
        "predicted_frequency_rad_s",
    }
    assert all(set(p) == keys for p in data["peaks"])
    assert {p["output"] for p in data["peaks"]} == {"a_z", "p_dot", "q_dot", "r_dot"}
    assert len(data["peaks"]) == 3 * 12 and len(data["bandwidths"]) == 3 * 4


@pytest.mark.slow
def test_coupling_plots_are_written_and_named(tmp_path, capsys):
    assert main(["coupling", "--plot", str(tmp_path)]) == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {
        "bode-indi.png",
        "bode-andi.png",
        "bode-ll-indi.png",
        "fig4-diagonal.png",
        "fig5-coupling.png",
    }
    assert (tmp_path / "fig5-coupling.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    told = capsys.readouterr().err
    assert str(tmp_path) in told and all(n in told for n in names)
    # a file name where a folder goes: refused, nothing made
    assert main(["coupling", "--plot", str(tmp_path / "c.png")]) == 2
    assert "a folder for the figures" in capsys.readouterr().err
    assert not (tmp_path / "c.png").exists()


def test_no_figure_of_coupling_plot_shows_a_literal_backslash_n(vsqp):
    """`coupling --plot`'s figures, as the command makes them: every text on them (the
    Bode matrix's axis labels break onto two lines), none with the two characters
    backslash and n."""
    from matplotlib.text import Text

    from vsqp_link.airframe import OUTPUTS
    from vsqp_link.analysis import plots

    report = coupling_report(vsqp)
    loop = report.loops["indi"]
    strongest = report.strongest("indi")
    band = next(
        b for b in report.bandwidths if b.controller == "indi" and b.output == strongest.input
    )
    figures = [plots.bode_matrix(lp, name) for name, lp in report.loops.items()]
    figures += [
        plots.diagonal_vs_first_orders(
            loop,
            OUTPUTS.index(strongest.input),
            band.slowest_actuator_rad_s,
            band.fastest_actuator_rad_s,
            "fig4",
        ),
        plots.off_diagonal_peak(loop, strongest, "fig5"),
    ]
    for fig in figures:
        texts = [t.get_text() for t in fig.findobj(Text)]
        assert texts and not [t for t in texts if "\\n" in t]
    bode = figures[0]
    assert sorted(a.get_xlabel() for a in bode.axes if a.get_xlabel()) == sorted(
        f"rad/s\ninput {o}" for o in OUTPUTS
    )
    assert sorted(a.get_ylabel() for a in bode.axes if a.get_ylabel()) == sorted(
        f"{o}\ndB" for o in OUTPUTS
    )
