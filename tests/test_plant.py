"""The plant: rigid-body physics against closed forms, motors, ground, batches."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from helpers import fly, isa_pressure_hpa
from scipy.spatial.transform import Rotation

from vsqp_link.airframe import GRAVITY_M_S2
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.plans import builtin_timeline
from vsqp_link.plant import ActuatorModel, Imu, ImuConfig, Plant, PlantConfig, PlantState, Truth


def _run(plant, state, command, steps):
    for _ in range(steps):
        state = plant.step(state, command)
    return state


def test_hover_at_trim_is_an_equilibrium(vsqp):
    plant = Plant(vsqp)
    s0 = plant.hover_state()
    s = _run(plant, s0, s0.motors_pprz, 2000)
    np.testing.assert_allclose(s.position_ned_m, s0.position_ned_m, atol=1e-9)
    np.testing.assert_allclose(plant.truth(s).outputs, [[-GRAVITY_M_S2, 0, 0, 0]], atol=1e-9)


def test_free_fall_with_motors_off_follows_half_g_t_squared(vsqp):
    plant = Plant(vsqp)
    s0 = plant.hover_state()
    s0 = replace(s0, motors_pprz=np.zeros((1, 4)))
    s = _run(plant, s0, np.zeros((1, 4)), 1000)  # 1 s
    assert s.position_ned_m[0, 2] == pytest.approx(-10.0 + 0.5 * GRAVITY_M_S2, rel=1e-12)
    assert s.velocity_ned_m_s[0, 2] == pytest.approx(GRAVITY_M_S2, rel=1e-12)
    np.testing.assert_allclose(plant.truth(s).specific_force_m_s2, 0.0, atol=1e-12)


def test_motors_follow_the_exact_first_order_response(vsqp):
    plant = Plant(vsqp)
    s0 = plant.hover_state()
    command = np.array([[9000.0, 500.0, 9000.0, 500.0]])
    s = _run(plant, s0, command, 37)
    t = 37 * plant.dt
    expected = command + (s0.motors_pprz - command) * np.exp(-vsqp.eps_u * t)
    np.testing.assert_allclose(s.motors_pprz, expected, rtol=1e-12)


def test_commands_beyond_the_limits_saturate(vsqp):
    plant = Plant(vsqp)
    s = _run(plant, plant.hover_state(), np.array([[2e4, -5e3, 2e4, -5e3]]), 3000)
    np.testing.assert_allclose(s.motors_pprz, [[9600, 0, 9600, 0]], atol=1e-3)


def test_realistic_motors_spin_up_and_down_at_their_own_rates_within_a_rate_limit(vsqp):
    plant = Plant(vsqp, PlantConfig(actuators=ActuatorModel.REALISTIC))
    s0 = plant.hover_state()
    front = vsqp.motors[0]
    up = _run(plant, s0, s0.motors_pprz + 100.0, 20)  # small step: no rate limit
    down = _run(plant, s0, s0.motors_pprz - 100.0, 20)
    t = 20 * plant.dt
    assert up.motors_pprz[0, 0] - s0.motors_pprz[0, 0] == pytest.approx(
        100 * (1 - np.exp(-front.spin_up_rad_s * t)), rel=1e-9
    )
    assert s0.motors_pprz[0, 0] - down.motors_pprz[0, 0] == pytest.approx(
        100 * (1 - np.exp(-front.spin_down_rad_s * t)), rel=1e-9
    )
    # a large step: the change per step never exceeds the rate limit
    s, prev = s0, s0.motors_pprz
    for _ in range(50):
        s = plant.step(s, np.full((1, 4), 9600.0))
        rates = (s.motors_pprz - prev) / plant.dt
        limits = np.array([m.rate_limit_pprz_s for m in vsqp.motors])
        assert np.all(rates <= limits * (1 + 1e-12))
        prev = s.motors_pprz
    assert np.any(rates >= limits * 0.999)  # and it does bind


def test_torque_free_tumble_conserves_angular_momentum_and_energy(vsqp):
    plant = Plant(vsqp, PlantConfig(initial_altitude_m=100.0))  # no ground within 2 s
    s0 = plant.hover_state()
    s0 = replace(s0, motors_pprz=np.zeros((1, 4)), rates_rad_s=np.array([[0.3, 2.0, 0.4]]))
    inertia = vsqp.inertia_kg_m2

    def invariants(s):
        w = s.rates_rad_s[0]
        R = Rotation.from_quat(s.attitude[0], scalar_first=True)
        return R.apply(inertia * w), 0.5 * np.sum(inertia * w * w)

    L0, E0 = invariants(s0)
    s = _run(plant, s0, np.zeros((1, 4)), 2000)
    L1, E1 = invariants(s)
    assert np.linalg.norm(L1 - L0) < 2e-5 * np.linalg.norm(L0)
    assert E1 == pytest.approx(E0, rel=2e-5)
    # and the body really tumbled (the gyroscopic term is not trivially zero)
    assert np.abs(s.rates_rad_s[0] - s0.rates_rad_s[0]).max() > 0.1


def test_constant_body_rate_turns_the_attitude_by_rate_times_time(vsqp):
    plant = Plant(vsqp)
    # about a principal axis with no torque the rate stays constant
    s0 = replace(
        plant.hover_state(), motors_pprz=np.zeros((1, 4)), rates_rad_s=np.array([[0.0, 0.0, 1.3]])
    )
    s = _run(plant, s0, np.zeros((1, 4)), 1000)
    expected = Rotation.from_rotvec([0, 0, 1.3])
    got = Rotation.from_quat(s.attitude[0], scalar_first=True)
    assert (expected.inv() * got).magnitude() < 1e-10


def test_ground_stops_a_falling_vehicle_and_the_accelerometer_reads_gravity(vsqp):
    plant = Plant(vsqp, PlantConfig(initial_altitude_m=0.5))
    s0 = replace(plant.hover_state(), motors_pprz=np.zeros((1, 4)))
    s = _run(plant, s0, np.zeros((1, 4)), 1500)
    assert s.position_ned_m[0, 2] == 0.0 and s.on_ground[0]
    np.testing.assert_array_equal(s.velocity_ned_m_s, 0.0)
    np.testing.assert_allclose(
        plant.truth(s).specific_force_m_s2, [[0, 0, -GRAVITY_M_S2]], atol=1e-12
    )
    # full throttle lifts it off again
    s = _run(plant, s, np.full((1, 4), 9600.0), 500)
    assert s.position_ned_m[0, 2] < -0.01 and not s.on_ground[0]


def test_imu_noise_is_seeded(vsqp):
    plant = Plant(vsqp)
    s = plant.hover_state()
    truth = plant.truth(s)
    a = Imu(ImuConfig.noisy(seed=1)).sample(s, truth, 0).gyro
    b = Imu(ImuConfig.noisy(seed=1)).sample(s, truth, 0).gyro
    c = Imu(ImuConfig.noisy(seed=2)).sample(s, truth, 0).gyro
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_a_batch_of_three_equals_three_single_runs(vsqp):
    biases = np.array([[0.0, 0.0, 0.0], [0.02, -0.01, 0.0], [-0.01, 0.0, 0.03]])
    cfg = ControllerConfig(LawConfig(kind=ControllerKind.INDI))
    seq = builtin_timeline("yaw-step")
    _, batch = fly(vsqp, cfg, seq, imu_config=ImuConfig(gyro_bias_rad_s=biases), batch=3)
    for i in range(3):
        _, single = fly(vsqp, cfg, seq, imu_config=ImuConfig(gyro_bias_rad_s=tuple(biases[i])))
        for name in ("outputs", "attitude", "position", "command"):
            np.testing.assert_allclose(
                batch.array(name)[:, i], single.array(name)[:, 0], rtol=1e-12, atol=1e-12
            )


@pytest.mark.parametrize("actuators", list(ActuatorModel))
def test_a_vehicle_steps_alike_alone_and_in_a_batch(vsqp, actuators):
    """The kernel steps four vehicles at a time, one a lane: each vehicle's new state and
    truth are those it gets stepped alone, to the bit, whatever its neighbours do (on
    the ground, turning fast enough for the libm branch, commands beyond the motors'
    range, spinning up or down) and in a last block of fewer than four."""
    plant = Plant(vsqp, PlantConfig(actuators=actuators))
    rng = np.random.default_rng(21)
    n = 7
    base = plant.hover_state(n)
    position = rng.uniform(-5, 5, size=(n, 3))
    position[:, 2] = rng.uniform(-3.0, -0.5, size=n)
    position[[1, 4], 2] = 0.0  # two at rest on the ground
    rates = rng.normal(scale=2.0, size=(n, 3))
    rates[2] = [150.0, -90.0, 60.0]  # |w| dt / 2 past the series' range
    rates[[1, 4]] = 0.0
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[[1, 4]] = [1.0, 0.0, 0.0, 0.0]
    on_ground = np.zeros(n, dtype=bool)
    on_ground[[1, 4]] = True
    lo, hi = vsqp.u_min, vsqp.u_max
    state = replace(
        base,
        position_ned_m=position,
        velocity_ned_m_s=rng.normal(size=(n, 3)) * (~on_ground)[:, None],
        attitude=q,
        rates_rad_s=rates,
        motors_pprz=np.where(on_ground[:, None], lo, rng.uniform(lo, hi, size=(n, len(lo)))),
        on_ground=on_ground,
    )
    command = rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), size=(n, len(lo)))
    command[[1, 4]] = lo  # stopped: they stay on the ground
    together, truth = plant.advance(state, command, 2)
    for b in range(n):
        alone_state = PlantState(*(np.ascontiguousarray(getattr(state, f)[b : b + 1])
                                   for f in PlantState.__slots__))  # fmt: skip
        alone, alone_truth = plant.advance(alone_state, command[b : b + 1], 2)
        for f in Truth.__slots__:  # the truth of a state, as the run's first tick takes it
            np.testing.assert_array_equal(
                getattr(plant.truth(state), f)[b], getattr(plant.truth(alone_state), f)[0], f
            )
        for f in PlantState.__slots__:
            np.testing.assert_array_equal(getattr(together, f)[b], getattr(alone, f)[0], f)
        for f in Truth.__slots__:
            np.testing.assert_array_equal(getattr(truth, f)[b], getattr(alone_truth, f)[0], f)
    assert together.on_ground[[1, 4]].all() and not together.on_ground[[0, 2, 3, 5, 6]].any()
    np.testing.assert_array_equal(together.command_pprz, np.clip(command, lo, hi))


def test_a_fast_turn_is_the_rotation_of_its_mean_rate(vsqp):
    """Past the series' range (|w| dt / 2 above 0.05) the attitude step takes libm's
    sine and cosine: the same rotation by the step's mean body rate, as scipy says."""
    plant = Plant(vsqp)
    base = plant.hover_state(3)
    rng = np.random.default_rng(22)
    a = Rotation.random(3, random_state=rng)
    w = np.array([[150.0, -90.0, 60.0], [0.0, 0.0, 120.0], [99.0, 5.0, -2.0]])
    state = replace(base, attitude=a.as_quat(scalar_first=True), rates_rad_s=w)
    new = plant.step(state, base.command_pprz)
    turned = Rotation.from_quat(new.attitude, scalar_first=True)
    expected = a * Rotation.from_rotvec(0.5 * (w + new.rates_rad_s) * plant.dt)
    assert np.allclose((turned * expected.inv()).magnitude(), 0.0, atol=1e-12)


def test_a_plant_step_turns_and_pushes_as_scipy_rotations_say(vsqp):
    """One step of 64 vehicles at random attitudes and rates, motors held at trim: the
    attitude turns by the step's mean body rate (in body axes), and the velocity changes
    by gravity and the thrust along the body -z axis of the start."""
    rng = np.random.default_rng(12)
    a = Rotation.random(64, random_state=rng)
    plant = Plant(vsqp)
    base = plant.hover_state(64)
    w = rng.normal(scale=3.0, size=(64, 3))
    state = replace(base, attitude=a.as_quat(scalar_first=True), rates_rad_s=w)
    new = plant.step(state, base.command_pprz)
    dt = plant.dt
    turned = Rotation.from_quat(new.attitude, scalar_first=True)
    expected = a * Rotation.from_rotvec(0.5 * (w + new.rates_rad_s) * dt)
    assert np.allclose((turned * expected.inv()).magnitude(), 0.0, atol=1e-12)
    assert np.allclose(np.linalg.norm(new.attitude, axis=1), 1.0, atol=1e-14)
    thrust = sum(m.thrust_n_per_pprz * u for m, u in zip(vsqp.motors, vsqp.hover_trim, strict=True))
    accel = np.array([0.0, 0.0, GRAVITY_M_S2]) - a.apply([0.0, 0.0, 1.0]) * thrust / vsqp.mass_kg
    np.testing.assert_allclose(new.velocity_ned_m_s, accel * dt, rtol=1e-12, atol=1e-15)


def _random_states(plant, n, seed):
    rng = np.random.default_rng(seed)
    state = plant.hover_state(n)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return replace(
        state,
        attitude=q,
        position_ned_m=rng.uniform(-300, 300, size=(n, 3)) - [0, 0, 310],
        velocity_ned_m_s=rng.normal(size=(n, 3)),
    )


def test_navigation_sensors_without_noise_are_the_field_the_isa_and_the_map(vsqp):
    from vsqp_link.plant.sensors import HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG, MAG_NED_GAUSS

    state = _random_states(Plant(vsqp), 50, seed=5)
    nav = Imu(ImuConfig(navigation=True)).navigation(state)
    quat_xyzw = state.attitude[:, [1, 2, 3, 0]]
    field = Rotation.from_quat(quat_xyzw).inv().apply(MAG_NED_GAUSS)
    np.testing.assert_allclose(nav.mag_gauss, field, atol=1e-12)
    height = HOME_ALT_M - state.position_ned_m[:, 2]
    np.testing.assert_allclose(
        nav.pressure_hpa, isa_pressure_hpa(height), atol=2e-3
    )  # 2 cm of altitude
    np.testing.assert_allclose(nav.pressure_altitude_m, height)
    np.testing.assert_allclose(nav.temperature_c, 15.0 - 0.0065 * height)
    np.testing.assert_allclose(nav.gps_altitude_m, height)
    np.testing.assert_array_equal(nav.gps_velocity_ned_m_s, state.velocity_ned_m_s)
    # the fix is as far from home as the vehicle (haversine on the sphere), in its direction
    lat1, lon1 = np.radians(HOME_LAT_DEG), np.radians(HOME_LON_DEG)
    lat2, lon2 = np.radians(nav.latitude_deg), np.radians(nav.longitude_deg)
    a = (
        np.sin((lat2 - lat1) / 2) ** 2
        + np.cos(lat1) * np.cos(lat2) * np.sin((lon2 - lon1) / 2) ** 2
    )
    distance = 2 * 6_371_000.0 * np.arcsin(np.sqrt(a))
    np.testing.assert_allclose(distance, np.hypot(*state.position_ned_m[:, :2].T), atol=0.02)
    assert np.all((lat2 - lat1) * state.position_ned_m[:, 0] > 0)
    assert np.all((lon2 - lon1) * state.position_ned_m[:, 1] > 0)


def test_navigation_noise_is_seeded_and_leaves_the_imu_noise_as_it_was(vsqp):
    plant = Plant(vsqp)
    state = _random_states(plant, 4, seed=6)
    truth = plant.truth(state)
    config = ImuConfig.noisy(seed=9)
    without = Imu(config).sample(state, truth, 0)
    with_nav = Imu(replace(config, navigation=True)).sample(state, truth, 0)
    assert without.navigation is None
    np.testing.assert_array_equal(with_nav.accel, without.accel)
    np.testing.assert_array_equal(with_nav.gyro, without.gyro)
    again = Imu(replace(config, navigation=True)).sample(state, truth, 0).navigation
    other = Imu(replace(config, navigation=True, seed=10)).sample(state, truth, 0).navigation
    assert with_nav.navigation is not None and again is not None and other is not None
    np.testing.assert_array_equal(again.mag_gauss, with_nav.navigation.mag_gauss)
    assert not np.allclose(other.mag_gauss, again.mag_gauss)
    exact = Imu(ImuConfig(navigation=True)).navigation(state)
    assert 0 < np.abs(again.mag_gauss - exact.mag_gauss).max() < 6 * config.mag_noise_gauss


def test_at_rest_on_the_ground_nothing_moves_below_the_weight(vsqp):
    """Started on the ground with uneven motors pushing less than the weight (a net
    moment too), the vehicle neither sinks, bounces, drifts nor turns."""
    plant = Plant(vsqp, PlantConfig(initial_altitude_m=0.0))
    state = plant.initial_state()
    assert state.on_ground.all() and np.all(state.motors_pprz == vsqp.u_min)
    u = vsqp.hover_trim[None, :] * np.array([0.9, 0.3, 0.6, 0.2])  # below the weight
    for _ in range(5000):  # 5 s
        state = plant.step(state, u)
    assert state.on_ground.all()
    np.testing.assert_array_equal(state.position_ned_m, 0.0)
    np.testing.assert_array_equal(state.velocity_ned_m_s, 0.0)
    np.testing.assert_array_equal(state.rates_rad_s, 0.0)
    np.testing.assert_array_equal(state.attitude, [[1.0, 0.0, 0.0, 0.0]])


def test_thrust_above_the_weight_lifts_off_at_the_net_acceleration(vsqp):
    """Motors held at 1.2 times the hover trim from the start: the vehicle leaves the
    ground and climbs at (T - m g) / m, T the motors' summed thrust (closed form)."""
    plant = Plant(vsqp, PlantConfig(initial_altitude_m=0.0))
    u = 1.2 * vsqp.hover_trim[None, :]
    state = replace(plant.initial_state(), motors_pprz=u.copy(), command_pprz=u.copy())
    thrust = sum(m.thrust_n_per_pprz * x for m, x in zip(vsqp.motors, u[0], strict=True))
    a_up = thrust / vsqp.mass_kg - GRAVITY_M_S2
    for _ in range(1000):  # 1 s
        state = plant.step(state, u)
    assert not state.on_ground.any()
    assert -state.position_ned_m[0, 2] == pytest.approx(0.5 * a_up * 1.0**2, rel=1e-9)
    assert -state.velocity_ned_m_s[0, 2] == pytest.approx(a_up * 1.0, rel=1e-9)


@pytest.mark.parametrize(
    ("name", "part"),
    [
        ("vsqp_link.plant._kernel", "plant"),
        ("vsqp_link.control._kernel", "control"),
        ("vsqp_link._wire", "wire"),
        ("vsqp_link.analysis._kernel", "analysis"),
        ("vsqp_link.hil._crossing", "hil"),
    ],
)
def test_a_missing_kernel_is_said_in_one_line(monkeypatch, capsys, tmp_path, name, part):
    """Without a compiled extension, a command says so and how to rebuild; nothing runs."""
    import importlib
    import sys

    from vsqp_link.cli import main

    package, module = name.rsplit(".", 1)
    monkeypatch.setitem(sys.modules, name, None)  # its import fails
    monkeypatch.delattr(importlib.import_module(package), module, raising=False)
    assert main(["hil", "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"compiled {part} kernel is missing" in err
    assert "pip install -e ." in err and not (tmp_path / "x.mcap").exists()


def test_the_extremes_the_limits_read_agree_with_scipy_rotations(vsqp):
    """Plant.extremes: tilt, body rate, ground-relative acceleration, altitude of a batch."""
    rng = np.random.default_rng(4)
    plant = Plant(vsqp)
    rot = Rotation.random(50, random_state=rng)
    state = replace(
        plant.hover_state(50),
        attitude=rot.as_quat(scalar_first=True),
        rates_rad_s=rng.normal(size=(50, 3)),
        position_ned_m=rng.normal(size=(50, 3)) * 5.0,
    )
    force = rng.normal(size=(50, 3)) * 10.0
    truth = replace(plant.truth(state), specific_force_m_s2=force)
    tilt, rate, accel, altitude = plant.extremes(state, truth)
    body_z = rot.apply([0.0, 0.0, 1.0])  # body z in NED
    assert tilt == pytest.approx(np.max(np.arccos(np.clip(body_z[:, 2], -1, 1))), rel=1e-12)
    assert rate == np.max(np.abs(state.rates_rad_s))
    ground = rot.apply(force) + [0.0, 0.0, GRAVITY_M_S2]
    assert accel == pytest.approx(np.max(np.linalg.norm(ground, axis=1)), rel=1e-12)
    assert altitude == np.min(-state.position_ned_m[:, 2])
