"""Filters stepped one sample at a time, against scipy's batch implementations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, signal

from vsqp_link.control.filters import Butterworth2, FirstOrderActuatorModel, LeadLag

FS = 500.0


def test_butterworth_equals_scipy_sosfilt_from_rest():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 1, 3))
    f = Butterworth2(20.0, FS)
    f.reset(np.zeros((1, 3)))
    y = np.stack([f.step(xi) for xi in x])
    sos = signal.butter(2, 20.0, fs=FS, output="sos")
    np.testing.assert_allclose(y[:, 0, :], signal.sosfilt(sos, x[:, 0, :], axis=0), atol=1e-12)


@pytest.mark.parametrize("fs_hz", [100.0, 250.0, 333.3, 500.0, 1000.0, 8000.0])
def test_butterworth_design_is_scipys_to_the_bit(fs_hz):
    """Designed without importing scipy.signal, the section is scipy's own, bit for bit,
    at cut-offs spread over the band and drawn at random."""
    rng = np.random.default_rng(int(fs_hz))
    cutoffs = [20.0, *np.linspace(1e-4, 0.4999, 200) * fs_hz, *rng.uniform(0, 0.5, 200) * fs_hz]
    for cutoff in cutoffs:
        f = Butterworth2(cutoff, fs_hz)
        ours = np.array([*f.b, *f.a])
        theirs = signal.butter(2, cutoff, fs=fs_hz, output="sos")[0]
        assert ours.tobytes() == theirs.tobytes(), cutoff


def test_butterworth_started_at_a_value_stays_there():
    f = Butterworth2(5.0, FS)
    x0 = np.array([[-9.81, 3.0]])
    f.reset(x0)
    for _ in range(50):
        np.testing.assert_allclose(f.step(x0), x0, rtol=1e-10)


def test_butterworth_cutoff_must_be_below_nyquist():
    with pytest.raises(ValueError, match="cut-off"):
        Butterworth2(300.0, FS)


def test_actuator_model_is_the_zoh_discretisation_of_a_first_order_lag():
    e = np.array([22.0, 29.0])
    model = FirstOrderActuatorModel(e, FS, np.zeros((1, 2)))
    rng = np.random.default_rng(1)
    u_c = rng.uniform(0, 9600, size=(100, 2))
    states = []
    for uc in u_c:
        states.append(model.u[0].copy())
        model.update(uc[None])
    for j, ej in enumerate(e):
        Ad, Bd, Cd, Dd, _ = signal.cont2discrete(
            tuple(np.array([[v]]) for v in (-ej, ej, 1.0, 0.0)), 1 / FS
        )
        _, y, _ = signal.dlsim((Ad, Bd, Cd, Dd, 1 / FS), u_c[:, j])
        np.testing.assert_allclose(np.array(states)[:, j], y[:, 0], rtol=1e-10, atol=1e-8)


def test_interval_mean_of_the_model_is_the_integral_of_the_exponential():
    e = np.array([22.0])
    model = FirstOrderActuatorModel(e, FS, np.array([[1000.0]]))
    model.update(np.array([[5000.0]]))
    dt = 1 / FS
    exact, _ = integrate.quad(lambda t: 5000 + (1000 - 5000) * np.exp(-22 * t), 0, dt)
    assert model.u_mean_last_interval[0, 0] == pytest.approx(exact / dt, rel=1e-12)


def test_lead_lag_makes_a_fast_zoh_actuator_move_as_the_slow_one():
    # (28): H(z) A_fast(z) = A_slow(z) at the samples
    e = np.array([22.0, 29.0])
    rng = np.random.default_rng(3)
    u_c = rng.uniform(0, 9600, size=(300, 1, 2))
    ll = LeadLag(e, FS, u_c[0])
    filtered = np.stack([ll.step(x) for x in u_c])[:, 0, :]

    def zoh(e):  # e/(s + e) as state space, sampled with a zero-order hold
        return signal.cont2discrete(tuple(np.array([[v]]) for v in (-e, e, 1.0, 0.0)), 1 / FS)[:4]

    x0 = u_c[0, 0, 1]
    _, y_fast, _ = signal.dlsim((*zoh(29.0), 1 / FS), filtered[:, 1] - x0)
    _, y_slow, _ = signal.dlsim((*zoh(22.0), 1 / FS), u_c[:, 0, 1] - x0)
    np.testing.assert_allclose(y_fast, y_slow, atol=1e-8)
    # the slow actuator is not filtered
    np.testing.assert_allclose(filtered[:, 0], u_c[:, 0, 0])


def test_lead_lag_output_never_leaves_the_range_of_its_inputs():
    # its impulse response is positive and sums to one: a convex combination of inputs
    ll = LeadLag(np.array([22.0, 29.0]), FS, np.array([[5000.0, 5000.0]]))
    rng = np.random.default_rng(5)
    for _ in range(2000):
        y = ll.step(rng.choice([0.0, 9600.0], size=(1, 2)))
        assert np.all(y >= -1e-9) and np.all(y <= 9600 + 1e-9)
