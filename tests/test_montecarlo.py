"""Monte Carlo sensitivity (paper section 7.1, Fig. 8), as one batch through the loop."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from helpers import INNER_ONLY, fly

from vsqp_link import studies
from vsqp_link.analysis.montecarlo import beliefs, draw_factors, parse_parameters
from vsqp_link.cli import main
from vsqp_link.control import Allocation, ControllerConfig, ControllerKind, LawConfig
from vsqp_link.hil import Bridge, LoopbackFlightController
from vsqp_link.hil.trace import OutputWindow
from vsqp_link.plans import builtin_timeline
from vsqp_link.studies import UNIT_YAW_STEP, monte_carlo


@pytest.fixture(scope="module")
def runs(vsqp):
    return {u: monte_carlo(vsqp, ["e2"], u, n=500, seed=8) for u in (0.05, 0.25)}


def test_a_quarter_error_in_e2_loses_andis_advantage_in_the_worst_case(runs):
    s = runs[0.25].summary
    assert s.indi_peak_az > 0.03
    assert abs(s.andi_nominal_peak_az) < 1e-6
    assert abs(s.andi_worst_peak_az) >= 0.9 * s.indi_peak_az  # the paper's conclusion


def test_five_percent_error_keeps_most_of_it(runs):
    s = runs[0.05].summary
    assert abs(s.andi_worst_peak_az) <= 0.3 * s.indi_peak_az
    assert s.fraction_worse_than_indi == 0.0


def test_percentiles_are_ordered_and_bounded_by_the_worst(runs):
    s = runs[0.25].summary
    values = [s.percentiles[k] for k in ("p5", "p25", "p50", "p75", "p95")]
    assert values == sorted(values) and values[-1] <= abs(s.andi_worst_peak_az)


def test_draws_are_seeded(vsqp):
    a = monte_carlo(vsqp, ["e2"], 0.25, n=20, seed=1).summary
    b = monte_carlo(vsqp, ["e2"], 0.25, n=20, seed=1).summary
    c = monte_carlo(vsqp, ["e2"], 0.25, n=20, seed=2).summary
    assert a == b and a.andi_worst_peak_az != c.andi_worst_peak_az


def test_each_realisations_a_z_is_its_own_flight_traced_alone(vsqp, monkeypatch):
    # the batches write a_z into the run's array as they fly; a Trace of each law and
    # of each realisation flown alone (its own beliefs, one vehicle) is the other way
    monkeypatch.setattr(studies, "MONTE_CARLO_LANES", 3)  # batches of 3 at most, on 2 workers
    run = monte_carlo(vsqp, ["e2", "k1"], 0.3, n=7, seed=5, workers=2)
    step = UNIT_YAW_STEP.steps[0]

    def traced(law: LawConfig) -> tuple[np.ndarray, np.ndarray]:
        _, trace = fly(vsqp, ControllerConfig(law, INNER_ONLY), UNIT_YAW_STEP)
        t, y = trace.window("outputs", step.start_s, step.end_s)
        return t - t[0], y[:, 0, 0] - y[0, 0, 0]

    t, indi = traced(LawConfig(kind=ControllerKind.INDI))
    np.testing.assert_array_equal(run.t_s, t)
    np.testing.assert_array_equal(run.indi_az, indi)
    np.testing.assert_array_equal(run.andi_nominal_az, traced(LawConfig())[1])
    parsed = parse_parameters(vsqp, ["e2", "k1"])
    believed = beliefs(vsqp, parsed, draw_factors(parsed, 0.3, 7, np.random.default_rng(5)))
    assert run.andi_az.shape == (len(t), 7)
    for j in (0, 3, 6):  # batches [0], [1, 2], [3, 4], [5, 6]: one alone, a first, a last
        law = LawConfig(
            inversion_eps_u=believed.eps_u[j],
            inversion_F_u=believed.F_u[j],
            inversion_F_udot=believed.F_udot[j],
        )
        np.testing.assert_allclose(run.andi_az[:, j], traced(law)[1], rtol=1e-12, atol=1e-12)


def test_the_batch_equals_single_vehicle_runs(vsqp):
    beliefs = np.array([[22.0, 29.0 * f, 22.0, 29.0 * f] for f in (0.8, 1.0, 1.2)])
    batch_law = LawConfig(kind=ControllerKind.ANDI, inversion_eps_u=beliefs)
    batch, _ = fly(vsqp, ControllerConfig(batch_law, INNER_ONLY), UNIT_YAW_STEP, batch=3)
    for i in range(3):
        law = LawConfig(kind=ControllerKind.ANDI, inversion_eps_u=beliefs[i])
        single, _ = fly(vsqp, ControllerConfig(law, INNER_ONLY), UNIT_YAW_STEP)
        assert batch.steps[i].peak_az == pytest.approx(single.steps[0].peak_az, abs=1e-12)


@pytest.mark.parametrize(
    ("kind", "allocation"),
    [
        (ControllerKind.INDI, Allocation.PINV),
        (ControllerKind.LL_INDI, Allocation.PINV),
        (ControllerKind.ANDI, Allocation.WLS),
    ],
)
def test_per_vehicle_actuator_beliefs_reach_every_part_of_the_tick(vsqp, kind, allocation):
    # the actuator model, LL-INDI's filter and ANDI's WLS problem all come from the
    # believed corner frequencies: a batch of different beliefs flies as its vehicles
    beliefs = np.array([[22.0 * f, 29.0, 22.0 * f, 29.0] for f in (0.9, 1.0, 1.15)])
    seq = builtin_timeline("yaw-step")

    def law(eps):
        return ControllerConfig(LawConfig(kind=kind, allocation=allocation, eps_u_model=eps))

    _, batch = fly(vsqp, law(beliefs), seq, batch=3)
    for i in range(3):
        _, single = fly(vsqp, law(beliefs[i]), seq)
        for name in ("outputs", "command"):
            np.testing.assert_allclose(
                batch.array(name)[:, i], single.array(name)[:, 0], rtol=1e-12, atol=1e-9
            )
    assert not np.allclose(batch.array("command")[:, 0], batch.array("command")[:, 2])


def test_several_parameters_at_once(vsqp):
    s = monte_carlo(vsqp, ["e2", "k1", "tau2"], 0.1, n=30, seed=3).summary
    assert s.parameters == ["e2", "k1", "tau2"] and s.n == 30
    assert abs(s.andi_worst_peak_az) > 0


def test_montecarlo_json_contract_and_plot(tmp_path, capsys):
    plot = tmp_path / "fig8.png"
    assert main(["montecarlo", "--n", "20", "--json", "--plot", str(plot)]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in (
        "indi_peak_az",
        "andi_nominal_peak_az",
        "andi_worst_peak_az",
        "fraction_worse_than_indi",
        "percentiles",
    ):
        assert key in data
    assert plot.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["montecarlo", "--uncertainty", "0"], "must be above 0"),
        (["montecarlo", "--uncertainty", "1.5"], "must be below 1"),
        (["montecarlo", "--n", "0"], "at least 1"),
        (["montecarlo", "--parameter", "mass"], "unknown parameter 'mass'"),
        (["montecarlo", "--parameter", "e3"], "2 motor type"),
        (["coupling", "--sweep", "e3/e1=1:4"], "--sweep"),
        (["coupling", "--rate", "-5"], "'--rate': must be above 0"),
        (["montecarlo", "--seed", "-1"], "Invalid value for '--seed'"),
    ],
    ids=[
        "zero-uncertainty",
        "large-uncertainty",
        "n",
        "parameter",
        "motor-type",
        "sweep",
        "rate",
        "seed",
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(argv, match, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err


def test_singular_effectiveness_is_refused(tmp_path, capsys):
    from vsqp_link.airframe import default_airframe_text

    text = default_airframe_text().replace(
        "position_m = [0.0, 0.38, 0.0]", "position_m = [0.0, 0.0, 0.0]"
    )
    text = text.replace("position_m = [0.0, -0.38, 0.0]", "position_m = [0.0, 0.0, 0.0]")
    path = tmp_path / "singular.toml"
    path.write_text(text)
    for cmd in ("coupling", "montecarlo"):
        assert main([cmd, "--airframe", str(path)]) == 2
        assert "rank-deficient" in capsys.readouterr().err


@pytest.mark.parametrize(
    "names", [["e2"], ["e1", "e2", "k1", "k2", "tau1", "tau2", "beta1", "beta2"], ["k2", "k2"]]
)
def test_the_batch_of_beliefs_is_each_realisations_airframe(vsqp, names):
    """Built in one call, each realisation's belief is, to the bit, that of the airframe
    its multipliers make, built on its own (its motors replaced one after the other)."""
    parsed = parse_parameters(vsqp, names)
    factors = draw_factors(parsed, 0.25, 50, np.random.default_rng(3))
    believed = beliefs(vsqp, parsed, factors)
    for b, row in enumerate(factors):
        motors = list(vsqp.motors)
        for (name, idx), f in zip(parsed, row, strict=True):
            for i in idx:
                motors[i] = replace(motors[i], **{name: getattr(motors[i], name) * f})
        alone = replace(vsqp, motors=tuple(motors))
        for batch, one in zip(
            (believed.eps_u, believed.F_u, believed.F_udot),
            (alone.eps_u, alone.F_u, alone.F_udot),
            strict=True,
        ):
            np.testing.assert_array_equal(batch[b], one)
            np.testing.assert_array_equal(np.signbit(batch[b]), np.signbit(one))


def test_a_belief_that_could_not_hover_is_refused_in_one_line(capsys):
    # thrust believed down to a twentieth: a trim of many times the motors' range
    argv = ["montecarlo", "-p", "k1", "-p", "k2", "--uncertainty", "0.95", "--n", "200"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot hover" in err


def test_plot_paths_a_user_can_get_wrong(tmp_path, capsys):
    # matplotlib writes "FOLDER.png" beside a folder and adds ".png" without a word
    for cmd in (["montecarlo", "--n", "3"], ["sequence", "show", "yaw-step"]):
        assert main([*cmd, "--plot", str(tmp_path)]) == 2, cmd
        assert "is a folder" in capsys.readouterr().err
        assert not tmp_path.with_suffix(".png").exists()
        bare = tmp_path / f"{cmd[0]}-figure"
        assert main([*cmd, "--plot", str(bare)]) == 0, cmd
        captured = capsys.readouterr()
        assert f"{bare}.png" in captured.out + captured.err
        assert bare.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"
    assert main(["montecarlo", "--n", "3", "--plot", str(tmp_path / "f.xyz")]) == 2
    assert "not supported" in capsys.readouterr().err


def test_a_batch_keeps_its_heap_between_ticks(vsqp):
    """A batch's tick frees the last tick's arrays and makes new ones of the same sizes:
    with the heap kept (``keep_freed_memory``), their pages are reused instead of given
    back to the kernel and faulted in again. Measured the benchmark's way (a single
    vehicle's flight between batch flights): without it, 15.6 faults a tick at 1000
    vehicles, flight after flight; with it, none after the first flight."""
    import resource

    from vsqp_link.hil.bridge import Bridge
    from vsqp_link.hil.loopback import LoopbackFlightController
    from vsqp_link.kernels import keep_freed_memory
    from vsqp_link.timeline import Step, Timeline

    if not keep_freed_memory():
        pytest.skip("not glibc: its malloc's trim threshold does not apply")
    cfg = {ControllerKind.ANDI: ControllerConfig(LawConfig(kind=ControllerKind.ANDI))}
    seq = Timeline("yaw", 0.4, (Step("r_dot", 1.0, 0.1, 0.3),))
    faults = []
    for _ in range(3):
        for n in (1, 1000):
            bridge = Bridge(vsqp, batch=n)
            before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            bridge.fly(LoopbackFlightController(vsqp, cfg), ControllerKind.ANDI, seq)
            after = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            faults.append((after - before) / bridge.timing.ticks)
    assert faults[-1] < 2.0, faults


def test_a_window_of_too_few_rows_is_an_error_not_a_short_envelope(vsqp):
    step = UNIT_YAW_STEP.steps[0]
    window = OutputWindow(np.zeros((3, 1)), slice(0, 1), 0, step.start_s, step.end_s)
    bridge = Bridge(vsqp, sinks=[window])
    fc = LoopbackFlightController(vsqp, {ControllerKind.ANDI: ControllerConfig(LawConfig())})
    with pytest.raises(RuntimeError, match="more ticks in the window than 3 rows"):
        bridge.fly(fc, ControllerKind.ANDI, UNIT_YAW_STEP)
