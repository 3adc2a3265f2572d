"""The airframe: effectiveness against the paper's closed forms, trim, validation."""

from __future__ import annotations

import numpy as np
import pytest

from vsqp_link.airframe import (
    GRAVITY_M_S2,
    default_airframe,
    default_airframe_text,
    parse_airframe,
)
from vsqp_link.errors import AirframeError

# docs/math.md, "The default airframe"
K1, K2 = 5.005e-3, 1.370e-3
TAU1, TAU2 = 0.150e-3, 0.258e-3
BETA1, BETA2 = 2.774e-5, 3.711e-6
E1, E2 = 22.0, 29.0
L1, L2 = 0.44, 0.38
M, IXX, IYY, IZZ = 6.5, 0.0338, 1.1245, 1.2842


def test_effectiveness_matches_paper_equations_11_to_13(vsqp):
    J = np.diag([1 / M, 1 / IXX, 1 / IYY, 1 / IZZ])
    F_u = J @ np.array(
        [
            [-K1, -K2, -K1, -K2],
            [0, -L2 * K2, 0, L2 * K2],
            [L1 * K1, 0, -L1 * K1, 0],
            [TAU1, -TAU2, TAU1, -TAU2],
        ]
    )
    F_udot = J @ np.array([[0] * 4, [0] * 4, [0] * 4, [BETA1, -BETA2, BETA1, -BETA2]])
    np.testing.assert_allclose(vsqp.F_u, F_u, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(vsqp.F_udot, F_udot, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(vsqp.eps_u, [E1, E2, E1, E2])


def test_eps_y_is_the_slowest_actuator_acting_on_each_output(vsqp):
    # rule (8): a_z and yaw use all four motors, roll only the fast, pitch only the slow
    np.testing.assert_array_equal(vsqp.eps_y, [E1, E2, E1, E1])


def test_hover_trim_carries_the_weight_with_yaw_balanced(vsqp):
    # yaw balance: tau1 u1 = tau2 u2; weight: 2 k1 u1 + 2 k2 u2 = m g
    u1 = M * GRAVITY_M_S2 / (2 * K1 + 2 * K2 * TAU1 / TAU2)
    u2 = u1 * TAU1 / TAU2
    np.testing.assert_allclose(vsqp.hover_trim, [u1, u2, u1, u2], rtol=1e-10)
    assert 5400 < u1 < 5600 and 3100 < u2 < 3300  # docs/math.md: about 5500 and 3200


def test_predicted_indi_coupling_peak_is_the_papers_formula(vsqp):
    # (26)-(27) with these parameters: 0.1242 at 25.26 rad/s (docs/math.md)
    K = IZZ * K1 * K2 * (E1 - E2) / (M * (K1 * TAU2 + K2 * TAU1))
    assert abs(K) / (E1 + E2) == pytest.approx(0.1242, abs=5e-5)
    # the same peak from the airframe's own matrices, G A(s) G^-1 on a frequency grid
    G = vsqp.F_u
    Ginv = np.linalg.inv(G)
    w = np.linspace(1, 100, 20001)
    T14 = np.array([(G @ np.diag(vsqp.eps_u / (1j * x + vsqp.eps_u)) @ Ginv)[0, 3] for x in w])
    i = np.argmax(np.abs(T14))
    assert np.abs(T14[i]) == pytest.approx(abs(K) / (E1 + E2), rel=1e-4)
    assert w[i] == pytest.approx(np.sqrt(E1 * E2), rel=1e-3)


def _edit(old: str, new: str) -> str:
    text = default_airframe_text()
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        pytest.param(
            _edit("mass_kg = 6.5", "mass_kg = -1"), "mass_kg must be positive", id="negative-mass"
        ),
        pytest.param(
            _edit("[0.0338, 1.1245, 1.2842]", "[0.0338, 0.0, 1.2842]"),
            "inertia_kg_m2 must be three positive",
            id="zero-inertia",
        ),
        pytest.param(
            _edit("mass_kg = 6.5", "mass_kg = 6.5\nmas_kg = 1"),
            "unknown key 'mas_kg' in the top level",
            id="unknown-top-key",
        ),
        pytest.param(
            _edit('name = "front"', 'name = "front"\ncolour = "red"'),
            r"unknown key 'colour' in motors\[0\]",
            id="unknown-motor-key",
        ),
        pytest.param(
            _edit("mass_kg = 6.5", "mass_kg = 60.0"),
            "hover trim of motor 'front' is .* outside its range",
            id="cannot-hover",
        ),
        pytest.param(
            _edit("position_m = [0.0, 0.38, 0.0]", "position_m = [0.0, 0.0, 0.0]").replace(
                "position_m = [0.0, -0.38, 0.0]", "position_m = [0.0, 0.0, 0.0]"
            ),
            "rank-deficient",
            id="no-roll-authority",
        ),
        pytest.param(
            _edit("yaw_sign = 1", "yaw_sign = 2"), "yaw_sign must be 1 or -1", id="bad-yaw-sign"
        ),
        pytest.param(
            _edit("corner_frequency_rad_s = 22.0", "corner_frequency_rad_s = 0"),
            "corner_frequency_rad_s must be positive",
            id="zero-corner-frequency",
        ),
        pytest.param(
            _edit("mass_kg = 6.5", 'mass_kg = "heavy"'),
            "mass_kg must be a number",
            id="mass-not-a-number",
        ),
        pytest.param(_edit("mass_kg = 6.5", "mass_kg 6.5"), "invalid TOML", id="bad-toml"),
        pytest.param(_edit("mass_kg = 6.5\n", ""), "missing key 'mass_kg'", id="missing-mass"),
        pytest.param(
            _edit('name = "back"', 'name = "front"'),
            "motor names must be unique",
            id="duplicate-motor",
        ),
        pytest.param(
            _edit("max_pprz = 9600.0", "max_pprz = inf"), "must be finite", id="infinite-limit"
        ),
        pytest.param(
            _edit("control_rate_hz = 500.0", "control_rate_hz = inf"),
            "control_rate_hz must be positive",
            id="infinite-rate",
        ),
    ],
)
def test_invalid_airframe_is_rejected_naming_the_field(text, match):
    with pytest.raises(AirframeError, match=match):
        parse_airframe(text, source="test.toml")


def test_errors_name_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(_edit("mass_kg = 6.5", "mass_kg = 0"))
    from vsqp_link.airframe import load_airframe

    with pytest.raises(AirframeError, match="broken.toml: mass_kg"):
        load_airframe(path)
    with pytest.raises(AirframeError, match="cannot read airframe file"):
        load_airframe(tmp_path / "missing.toml")


HEXA = """
name = "hexa"
mass_kg = 2.0
inertia_kg_m2 = [0.02, 0.02, 0.04]
""" + "".join(
    f"""
[[motors]]
name = "m{i}"
position_m = [{0.3 * np.cos(np.pi / 3 * i):.6f}, {0.3 * np.sin(np.pi / 3 * i):.6f}, 0.0]
yaw_sign = {1 if i % 2 else -1}
thrust_n_per_pprz = 1e-3
yaw_torque_nm_per_pprz = 2e-5
prop_inertia_nm_per_pprz_s = 1e-7
corner_frequency_rad_s = {20.0 + i}
"""
    for i in range(6)
)


def test_six_motors_give_a_4x6_effectiveness_and_a_minimum_norm_trim():
    hexa = parse_airframe(HEXA)
    assert hexa.F_u.shape == (4, 6)
    np.testing.assert_allclose(hexa.F_u @ hexa.hover_trim, [-GRAVITY_M_S2, 0, 0, 0], atol=1e-9)
    # minimum norm: the trim lies in the row space of F_u
    proj = np.linalg.pinv(hexa.F_u) @ hexa.F_u
    np.testing.assert_allclose(proj @ hexa.hover_trim, hexa.hover_trim, rtol=1e-9)
    assert hexa.eps_y[0] == 20.0


def test_authority_is_where_the_first_motor_reaches_a_limit(vsqp):
    # the smaller of the two directions: both feasible, one with a motor at its limit
    P = np.linalg.pinv(vsqp.F_u)
    for i, auth in enumerate(vsqp.authority):
        touches = []
        for sign in (1, -1):
            u = vsqp.hover_trim + P[:, i] * sign * auth
            assert np.all(u >= vsqp.u_min - 1e-6) and np.all(u <= vsqp.u_max + 1e-6)
            touches.append(
                bool(
                    np.any(
                        np.isclose(u, vsqp.u_min, atol=1e-6) | np.isclose(u, vsqp.u_max, atol=1e-6)
                    )
                )
            )
        assert any(touches)
    # yaw is the weak axis: the fast motors run out first (their trim is their
    # headroom), and the slow pair alone carries m g, r_dot = tau_1 m g / (k_1 Izz)
    slow = next(m for m in vsqp.motors if m.corner_frequency_rad_s == 22.0)
    closed = (slow.yaw_torque_nm_per_pprz * vsqp.mass_kg * GRAVITY_M_S2) / (
        slow.thrust_n_per_pprz * vsqp.inertia_kg_m2[2]
    )
    assert vsqp.authority[3] == pytest.approx(closed, rel=1e-9)


def test_one_vehicles_control_row_is_the_batch_arithmetic_to_the_bit():
    af = default_airframe()
    rng = np.random.default_rng(3)
    for u in rng.uniform(af.u_min - 500, af.u_max + 500, size=(200, af.n_actuators)):
        assert af.control_row(u.tolist()) == af.controls_from_pprz(u[None, :])[0].tolist()
