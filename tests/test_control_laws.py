"""The three laws in closed loop with the plant, against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import fly, ideal_inner_loop
from scipy import signal

from vsqp_link.airframe import GRAVITY_M_S2
from vsqp_link.control import ActuatorGain, Allocation, ControllerConfig, ControllerKind, LawConfig
from vsqp_link.plans import builtin_timeline
from vsqp_link.plant import ImuConfig
from vsqp_link.studies import attainable_output, filtering_study, saturation_study
from vsqp_link.timeline import Step, Timeline

STEP = Timeline("unit-yaw", 0.6, (Step("r_dot", 1.0, 0.1, 0.5),))
STEP_TICK = 50  # 0.1 s at 500 Hz


@pytest.fixture(scope="module")
def no_prop_inertia(vsqp):
    return vsqp.with_prop_inertia(0.0)


def _response(trace, output):
    y = trace.array("outputs")[:, 0, output]
    t = trace.array("time_s")
    return t[STEP_TICK:] - t[STEP_TICK], y[STEP_TICK:] - y[STEP_TICK]


def test_indi_yaw_to_az_response_is_that_of_G_A_Ginv(no_prop_inertia):
    # continuous closed loop of INDI, F_udot = 0, no filters: T(s) = G A(s) G^-1
    af = no_prop_inertia
    G, e = af.F_u, af.eps_u
    Ginv = np.linalg.inv(G)
    _, trace = fly(af, ideal_inner_loop(ControllerKind.INDI), STEP)
    for out in (0, 3):  # a_z (coupling) and r_dot (the demanded axis)
        sys = signal.StateSpace(-np.diag(e), (np.diag(e) @ Ginv)[:, [3]], G[[out], :], [[0.0]])
        tau, y = _response(trace, out)
        _, expected = signal.step(sys, T=tau)
        np.testing.assert_allclose(y, expected, atol=1e-9)
    assert np.max(_response(trace, 0)[1]) > 0.05  # the coupling is really there


def test_andi_decouples_yaw_from_az_exactly_at_the_samples(no_prop_inertia):
    af = no_prop_inertia
    _, trace = fly(af, ideal_inner_loop(ControllerKind.ANDI), STEP)
    for out in (0, 1, 2):
        _, y = _response(trace, out)
        assert np.max(np.abs(y)) < 1e-9
    # yaw follows y[k+1] = y[k] + e1 dt (y_d - y[k]): v = eps_y (y_d - y), eps_y = e1
    tau, y = _response(trace, 3)
    k = np.arange(len(y))
    np.testing.assert_allclose(y, 1.0 - (1.0 - 22.0 / 500.0) ** k, atol=1e-9)


def test_andi_with_the_paper_literal_gain_leaves_a_discretisation_residual(no_prop_inertia):
    cfg = ideal_inner_loop(ControllerKind.ANDI, andi_gain=ActuatorGain.CONTINUOUS)
    _, trace = fly(no_prop_inertia, cfg, STEP)
    _, az = _response(trace, 0)
    _, trace_indi = fly(no_prop_inertia, ideal_inner_loop(ControllerKind.INDI), STEP)
    _, az_indi = _response(trace_indi, 0)
    ratio = np.max(np.abs(az)) / np.max(np.abs(az_indi))
    assert 0.005 < ratio < 0.05  # an independent script: about 0.025 (docs/control.md)


def test_ll_indi_decouples_by_slowing_every_axis_to_the_slow_motors(no_prop_inertia):
    _, trace = fly(no_prop_inertia, ideal_inner_loop(ControllerKind.LL_INDI), STEP)
    _, az = _response(trace, 0)
    assert np.max(np.abs(az)) < 1e-9
    # T(s) = e1/(s + e1) on yaw, exact at the samples for the ZOH actuators
    tau, y = _response(trace, 3)
    np.testing.assert_allclose(y, 1.0 - np.exp(-22.0 * tau), atol=1e-9)


# -- the paper's simulation results (section 7), default settings ---------------------


def test_yaw_step_indi_couples_into_az_andi_and_ll_indi_do_not(paper_runs):
    indi = paper_runs["yaw-step", ControllerKind.INDI].peak_az
    assert indi > 0.03  # a clear positive (downward) a_z peak
    for kind in (ControllerKind.ANDI, ControllerKind.LL_INDI):
        assert abs(paper_runs["yaw-step", kind].peak_az) <= 0.1 * indi


def test_yaw_step_all_three_reach_the_demand_in_similar_time(paper_runs):
    rise = [paper_runs["yaw-step", k].rise_time_s for k in ControllerKind]
    assert all(r is not None for r in rise)
    assert max(rise) / min(rise) < 1.3
    # bounded by the first-order responses of the slow and the fast motors (Fig. 4)
    assert 1 / 29.0 * 0.95 < min(rise) and max(rise) < 1 / 22.0 * 1.1


def test_roll_step_andi_and_indi_follow_the_fast_motors_ll_indi_lags(paper_runs):
    andi = paper_runs["roll-step", ControllerKind.ANDI].rise_time_s
    indi = paper_runs["roll-step", ControllerKind.INDI].rise_time_s
    ll = paper_runs["roll-step", ControllerKind.LL_INDI].rise_time_s
    assert abs(andi - indi) / andi < 0.10
    assert ll >= 1.2 * andi
    assert andi == pytest.approx(1 / 29.0, rel=0.1)  # one time constant of the fast motors


@pytest.mark.parametrize("noise", [False, True], ids=["nominal", "noisy-imu"])
def test_hover_holds_attitude_and_altitude_for_ten_seconds(vsqp, noise):
    imu = ImuConfig.noisy(seed=3) if noise else ImuConfig()
    _, trace = fly(
        vsqp,
        ControllerConfig(LawConfig(kind=ControllerKind.ANDI)),
        builtin_timeline("hover"),
        imu_config=imu,
    )
    q = trace.array("attitude")[:, 0]
    tilt_and_heading = 2 * np.degrees(np.abs(q[:, 1:]))  # small-angle rotation vector
    assert tilt_and_heading.max() < 0.5
    z = trace.array("position")[:, 0, 2]
    assert np.abs(z - z[0]).max() < 0.05


def test_filtering_report_synchronous_degrades_andi_complementary_does_not(vsqp):
    rows = {(r.form, r.cutoff_hz): r for r in filtering_study(vsqp, (5.0, 20.0, 50.0))}
    sync = [rows["synchronous", c].ratio for c in (5.0, 20.0, 50.0)]
    assert sync[0] > sync[1] > sync[2] > 0.05  # an independent script: 0.95, 0.30, 0.13
    assert sync[0] == pytest.approx(0.95, abs=0.15)
    assert sync[1] == pytest.approx(0.30, abs=0.05)
    assert sync[2] == pytest.approx(0.13, abs=0.05)
    for c in (5.0, 20.0, 50.0):
        assert rows["complementary", c].ratio < 1e-6
    # for INDI the synchronous filter cancels out: its coupling does not depend on it
    indi = [r.indi_peak_az for r in rows.values()]
    assert max(indi) / min(indi) < 1.01


def test_attainable_yaw_is_the_slow_motors_alone_carrying_the_weight(vsqp):
    # the closed form for the VSQP: fast motors off, the slow pair carrying m g,
    # r_dot = 2 tau_1 u_1 / Izz with 2 k_1 u_1 = m g
    slow = next(m for m in vsqp.motors if m.corner_frequency_rad_s == 22.0)
    closed = (slow.yaw_torque_nm_per_pprz * vsqp.mass_kg * 9.80665) / (
        slow.thrust_n_per_pprz * vsqp.inertia_kg_m2[2]
    )
    assert attainable_output(vsqp, 3, +1.0) == pytest.approx(closed, rel=1e-9)
    # the other way the slow motors stop first; a_z and roll, pitch held at hover
    down = attainable_output(vsqp, 3, -1.0)
    assert down < -closed < 0
    # steps are from hover: a_z can rise by g at most (all motors off, free fall)
    assert attainable_output(vsqp, 0, +1.0) == pytest.approx(GRAVITY_M_S2, rel=1e-9)


def test_saturating_yaw_step_wls_keeps_az_with_andi(vsqp):
    result = saturation_study(vsqp)
    assert result.saturated_fraction["andi"] > 0.5  # the fast motors really sit at a limit
    assert result.max_az_error["andi"] < 1e-3
    assert result.max_az_error["indi"] > 100 * result.max_az_error["andi"]
    # LL-INDI keeps a_z too: its filter only ever blends allocated, feasible commands
    assert result.max_az_error["ll-indi"] < 1e-3
    # but it is slow to use what the motors allow (the paper's section 6): the
    # allocation does not know the lag it commands through
    attained = result.time_to_attain_s
    assert result.attainable < result.amplitude
    assert attained["ll-indi"] > 1.5 * attained["andi"] > 0
    assert attained["indi"] <= attained["andi"]  # INDI pays for its speed with a_z
    # a step the motors can follow: the same step shape, ANDI and LL-INDI alike
    within = Timeline("within", 3.0, (Step("r_dot", 1.0, 1.0, 0.5),))
    linear = saturation_study(vsqp, within).time_to_attain_s
    assert linear["ll-indi"] == pytest.approx(linear["andi"], rel=0.1)


def test_pseudo_inverse_in_saturation_loses_az(vsqp):
    cfg = ControllerConfig(LawConfig(kind=ControllerKind.ANDI, allocation=Allocation.PINV))
    outcome, trace = fly(vsqp, cfg, builtin_timeline("yaw-step-large"))
    _, y = trace.window("outputs", 1.0, 1.5)
    _, yd = trace.window("y_desired", 1.0, 1.5)
    assert np.abs(y[:, 0, 0] - yd[:, 0, 0]).max() > 0.1


def test_holding_hover_after_a_yaw_step_saturates_nothing(vsqp):
    _, trace = fly(
        vsqp, ControllerConfig(LawConfig(kind=ControllerKind.ANDI)), builtin_timeline("yaw-step")
    )
    _, y = trace.window("outputs", 2.0, 4.0)
    _, cmd = trace.window("command", 2.0, 4.0)
    assert np.all((cmd > vsqp.u_min + 1.0) & (cmd < vsqp.u_max - 1.0))
    assert np.abs(y[:, 0, 0] - y[0, 0, 0]).max() < 1e-3  # ANDI keeps a_z while braking
    _, yd = trace.window("y_desired", 2.0, 4.0)
    assert np.abs(yd[:, 0, 3]).max() <= 0.5 * vsqp.authority[3] + 1e-9


def test_after_a_yaw_step_the_vehicle_brakes_and_holds_the_heading_where_it_stops(vsqp):
    # the yaw-step leaves the vehicle turning at about 1 rad/s. Reduced model of what
    # follows: ANDI makes r_dot a first order at eps_y[r_dot] of the demand, which is the
    # attitude loop's rate damping clipped to half the authority until |r| < 0.05 rad/s,
    # then its heading hold at the heading reached (scipy's integrator, not the loop)
    from scipy.integrate import solve_ivp
    from scipy.spatial.transform import Rotation

    from vsqp_link.control import OuterLoopConfig

    _, trace = fly(
        vsqp, ControllerConfig(LawConfig(kind=ControllerKind.ANDI)), builtin_timeline("yaw-step")
    )
    t, r = trace.array("time_s"), trace.array("rates")[:, 0, 2]
    r_dot = trace.array("outputs")[:, 0, 3]
    attitude = Rotation.from_quat(trace.array("attitude")[:, 0], scalar_first=True)
    heading = np.unwrap(attitude.as_euler("ZYX")[:, 0])
    end = np.searchsorted(t, 2.0)  # the step ends
    cfg = OuterLoopConfig()
    kp, kd = cfg.yaw_w_n_rad_s**2, 2 * cfg.damping * cfg.yaw_w_n_rad_s
    a, eps = cfg.authority_fraction * vsqp.authority[3], vsqp.eps_y[3]

    def braking(_, x):  # heading, rate, r_dot
        return [x[1], x[2], eps * (np.clip(-kd * x[1], -a, a) - x[2])]

    def slow(_, x):
        return abs(x[1]) - cfg.yaw_capture_rate_rad_s

    slow.terminal, slow.direction = True, -1
    first = solve_ivp(braking, (0, 3), [0.0, r[end], r_dot[end]], events=slow, max_step=1e-3)
    t_stop, travel = first.t[-1], first.y[0, -1]
    stopped = end + np.flatnonzero(np.abs(r[end:]) < cfg.yaw_capture_rate_rad_s)[0]
    assert t[stopped] - t[end] == pytest.approx(t_stop, rel=0.05)
    turned = heading[stopped:] - heading[end]
    assert turned[0] == pytest.approx(travel, rel=0.05)

    def hold(_, x):
        return [x[1], x[2], eps * (np.clip(-kp * (x[0] - travel) - kd * x[1], -a, a) - x[2])]

    second = solve_ivp(hold, (0, 2), first.y[:, -1], max_step=1e-3)
    assert turned[-1] == pytest.approx(second.y[0, -1], rel=0.05)
    # no turn back through the overshoot: what held the heading of the step's end did
    assert np.abs(turned - turned[0]).max() < 0.02
    assert np.abs(r[-50:]).max() < 0.01


def test_a_controller_built_again_shares_its_design_not_its_state(vsqp):
    """A controller of the same airframe and configuration reuses the last one's design
    (its filters, pseudo-inverse, gains) and starts from its own initial state: after
    one has flown, the next answers what the first did from the start, and what a
    controller of an equal airframe, designed anew, answers."""
    from dataclasses import replace

    from vsqp_link.control import Controller
    from vsqp_link.signals import Reference, SensorPacket

    rng = np.random.default_rng(3)
    ticks = []
    for t in range(80):
        q = np.array([1.0, 0.0, 0.0, 0.0]) + 0.02 * rng.standard_normal(4)
        values, active = vsqp.hover_outputs.copy(), np.zeros(4, dtype=bool)
        if t >= 20:
            values[3], active[3] = 2.0, True
        packet = SensorPacket(
            t * 2000,
            np.array([[0.0, 0.0, -GRAVITY_M_S2]]) + 0.3 * rng.standard_normal((1, 3)),
            0.1 * rng.standard_normal((1, 3)),
            (q / np.linalg.norm(q))[None, :],
            0.1 * rng.standard_normal((1, 3)),
            0.1 * rng.standard_normal((1, 3)),
        )
        ticks.append((packet, Reference(values, active)))

    def flown(controller):
        return np.array([controller.update(p, r).u_pprz[0].copy() for p, r in ticks])

    for kind in ControllerKind:  # (LL-INDI: the lead-lag's state too)
        cfg = ControllerConfig(LawConfig(kind=kind))
        first = Controller(vsqp, cfg)
        commands = flown(first)
        again = Controller(vsqp, cfg)
        assert again.inner is first.inner  # the design kept
        np.testing.assert_array_equal(flown(again), commands)
        anew = Controller(replace(vsqp), cfg)  # an equal airframe, another object
        assert anew.inner is not first.inner
        np.testing.assert_array_equal(flown(anew), commands)
