"""Allocation: active-set WLS against scipy, the pseudo-inverse, and the bounds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from vsqp_link.control.allocation import (
    PseudoInverse,
    WeightedLeastSquares,
    WlsWeights,
    wls_solve,
)


def _random_problem(rng, k=None, n=None):
    n = n or int(rng.integers(2, 7))
    k = k or int(rng.integers(n, n + 6))
    A = rng.normal(size=(k, n)) * rng.uniform(0.1, 10, size=(1, n))
    b = rng.normal(size=k) * rng.uniform(0.5, 5)
    lower = -rng.uniform(0.05, 1.0, n)
    upper = rng.uniform(0.05, 1.0, n)
    return A, b, lower, upper


def test_active_set_matches_scipy_lsq_linear_on_random_bounded_problems():
    rng = np.random.default_rng(2024)
    for _ in range(300):
        A, b, lower, upper = _random_problem(rng)
        x, _ = wls_solve(A, b, lower, upper)
        ref = lsq_linear(A, b, bounds=(lower, upper), method="bvls", tol=1e-14, max_iter=10_000).x
        cost = np.sum((A @ x - b) ** 2)
        cost_ref = np.sum((A @ ref - b) ** 2)
        assert cost <= cost_ref * (1 + 1e-9) + 1e-12
        np.testing.assert_allclose(x, ref, atol=1e-7)


def test_wls_minimises_its_documented_objective():
    rng = np.random.default_rng(7)
    for _ in range(100):
        B = rng.normal(size=(4, 4)) * 1e-3
        alloc = WeightedLeastSquares(B, WlsWeights(output=(100, 10, 10, 1), gamma=30.0))
        rhs = rng.normal(size=(1, 4))
        lower, upper = -rng.uniform(100, 3000, (1, 4)), rng.uniform(100, 3000, (1, 4))
        du = alloc.allocate(rhs, lower, upper)[0]
        # ||Wv (B du - rhs)||^2 + ||Wu du||^2, stacked, solved by scipy
        A = np.vstack([alloc.Wv[:, None] * B, np.diag(alloc.Wu)])
        b = np.concatenate([alloc.Wv * rhs[0], np.zeros(4)])
        ref = lsq_linear(
            A, b, bounds=(lower[0], upper[0]), method="bvls", tol=1e-15, max_iter=10_000
        ).x
        np.testing.assert_allclose(du, ref, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("n_actuators", [4, 6], ids=["square", "over-actuated"])
def test_wls_equals_pseudo_inverse_when_no_limit_binds(n_actuators):
    rng = np.random.default_rng(n_actuators)
    for _ in range(50):
        B = rng.normal(size=(4, n_actuators)) * rng.uniform(1e-4, 1e-2, size=(4, 1))
        rhs = rng.normal(size=(1, 4))
        expected = PseudoInverse(B).allocate(rhs, None, None)  # type: ignore[arg-type]
        wide = np.full((1, n_actuators), 1e9)
        # gamma sets how closely WLS approaches the exact solution: deviation ~ 1/gamma^2
        du = WeightedLeastSquares(B, WlsWeights(gamma=1e6)).allocate(rhs, -wide, wide)
        np.testing.assert_allclose(du, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())


def test_wls_never_violates_a_limit_even_when_the_demand_is_infeasible():
    rng = np.random.default_rng(11)
    B = np.array(
        [
            [-7.7e-4, -2.1e-4, -7.7e-4, -2.1e-4],
            [0, -1.5e-2, 0, 1.5e-2],
            [2.0e-3, 0, -2.0e-3, 0],
            [1.2e-4, -2.0e-4, 1.2e-4, -2.0e-4],
        ]
    )
    alloc = WeightedLeastSquares(B)
    for _ in range(200):
        rhs = rng.normal(size=(3, 4)) * 50.0  # far beyond what the motors can give
        u = rng.uniform(0, 9600, size=(3, 4))
        lower, upper = 0 - u, 9600 - u
        du = alloc.allocate(rhs, lower, upper)
        assert np.all(du >= lower - 1e-9) and np.all(du <= upper + 1e-9)


def test_wls_gives_up_the_least_weighted_output_first():
    # both outputs want +2 through one shared budget: only the first is kept
    B2 = np.array([[1.0, 1.0], [1.0, -1.0]])
    alloc = WeightedLeastSquares(B2, WlsWeights(output=(100.0, 1.0), actuator=(1.0, 1.0)))
    du = alloc.allocate(np.array([[2.0, 2.0]]), np.array([[-1.0, -1.0]]), np.array([[1.0, 1.0]]))
    y = B2 @ du[0]
    assert y[0] == pytest.approx(2.0, abs=1e-3)
    assert abs(y[1] - 2.0) > 1.0


def test_a_pseudo_inverse_is_numpys_for_each_matrix_computed_once_for_its_values():
    rng = np.random.default_rng(11)
    B = rng.normal(size=(4, 4))
    first, again = PseudoInverse(B), PseudoInverse(B.copy())
    np.testing.assert_array_equal(first.P, np.linalg.pinv(B))  # the same bits
    assert again.P is first.P and not first.P.flags.writeable  # (shared: read only)
    other = B.copy()
    other[2, 3] = np.nextafter(other[2, 3], np.inf)  # one bit apart: its own
    np.testing.assert_array_equal(PseudoInverse(other).P, np.linalg.pinv(other))
    assert PseudoInverse(other).P is not first.P
    beliefs = rng.normal(size=(5, 4, 4))  # a batch of beliefs: numpy's, in one call
    np.testing.assert_array_equal(PseudoInverse(beliefs).P, np.linalg.pinv(beliefs))
