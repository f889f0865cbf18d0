"""The vehicle model: exact ZOH discretization, Riccati terminal weight, braking."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.dynamics import Prediction, braking_input, discretize, terminal_weight, zoh_axis


def continuous(c: float) -> tuple[np.ndarray, np.ndarray]:
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 2] = A[3, 3] = -c
    B = np.zeros((4, 2))
    B[2, 0] = B[3, 1] = 1.0
    return A, B


@given(c=st.floats(0.0, 3.0), dt=st.floats(0.01, 0.5))
@settings(max_examples=60, deadline=None)
def test_zoh_equals_matrix_exponential(c: float, dt: float) -> None:
    Ac, Bc = continuous(c)
    M = np.zeros((6, 6))
    M[:4, :4], M[:4, 4:] = Ac * dt, Bc * dt
    E = scipy.linalg.expm(M)
    m = discretize(c, dt, 1.0, 1.0)
    np.testing.assert_allclose(m.A, E[:4, :4], atol=1e-7)
    np.testing.assert_allclose(m.B, E[:4, 4:], atol=1e-7)


def test_zero_damping_is_the_double_integrator_limit() -> None:
    assert zoh_axis(0.0, 0.1) == pytest.approx((0.1, 1.0, 0.005, 0.1))
    np.testing.assert_allclose(zoh_axis(1e-6, 0.1), zoh_axis(0.0, 0.1), atol=1e-8)


def test_invalid_parameters_are_rejected() -> None:
    with pytest.raises(ValueError, match="dt"):
        zoh_axis(0.5, -0.1)
    with pytest.raises(ValueError, match="damping"):
        zoh_axis(-1.0, 0.1)


def test_terminal_weight_solves_the_riccati_equation() -> None:
    m = discretize(0.5, 0.1, 3.0, 6.0)
    Q, R = np.diag([1.0, 1.0, 0.5, 0.5]), np.diag([0.1, 0.1])
    P = terminal_weight(m, Q, R)
    A, B = m.A, m.B
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    residual = A.T @ P @ A - P - A.T @ P @ B @ K + Q
    assert np.max(np.abs(residual)) < 1e-5
    assert np.all(np.linalg.eigvalsh(P) > 0)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0  # stabilizing


def test_rollout_matches_repeated_steps() -> None:
    m = discretize(0.5, 0.1, 3.0, 6.0)
    rng = np.random.default_rng(3)
    x0, u = rng.normal(size=4), rng.uniform(-3, 3, size=(7, 2))
    states = m.rollout(x0, u)
    x = x0
    for t in range(7):
        x = m.step(x, u[t])
        np.testing.assert_allclose(states[t + 1], x)


def test_braking_reaches_rest_within_the_box() -> None:
    m = discretize(0.5, 0.1, 3.0, 6.0)
    x = np.array([0.0, 0.0, 5.0, -4.0])
    for _ in range(40):
        u = braking_input(m, x[2:])
        assert np.all(np.abs(u) <= m.u_max + 1e-12)
        x = m.step(x, u)
    assert np.allclose(x[2:], 0.0, atol=1e-9)


@given(
    seed=st.integers(0, 2**32 - 1),
    c=st.floats(0.0, 2.0),
    n=st.integers(1, 30),
    m=st.integers(0, 30),
)
@settings(max_examples=60, deadline=None)
def test_prediction_is_the_rollout_in_one_product(seed: int, c: float, n: int, m: int) -> None:
    """``Prediction.states`` over the first ``m <= n`` steps equals step-by-step rollout."""
    m = min(m, n)
    model = discretize(c, 0.1, 3.0, 6.0)
    rng = np.random.default_rng(seed)
    x0, inputs = rng.normal(size=4) * 5.0, rng.uniform(-3.0, 3.0, (m, 2))
    got = Prediction.of(model, n).states(x0, inputs)
    assert got.shape == (m, 4)
    np.testing.assert_allclose(got, model.rollout(x0, inputs)[1:], rtol=1e-12, atol=1e-12)
