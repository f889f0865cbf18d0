"""Plans in time: a shifted plan rolled out in one product equals the step-by-step one."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.dynamics import Prediction, discretize
from agents.plans import align, shifted

MODEL = discretize(0.5, 0.1, 3.0, 6.0)


@given(seed=st.integers(0, 2**32 - 1), shift=st.integers(0, 25), H=st.integers(2, 20))
@settings(max_examples=80, deadline=None)
def test_shifted_with_a_prediction_is_the_loop(seed: int, shift: int, H: int) -> None:
    """The kept inputs rolled out by :class:`Prediction`, the braking tail after them: the
    same plan (to rounding) as the loop, and the same count of kept inputs."""
    rng = np.random.default_rng(seed)
    x0 = np.concatenate([rng.normal(size=2) * 5.0, rng.uniform(-4.0, 4.0, 2)])
    inputs = rng.uniform(-3.0, 3.0, (H, 2))
    want = shifted(MODEL, x0, inputs, shift, H)
    got = shifted(MODEL, x0, inputs, shift, H, Prediction.of(MODEL, H))
    assert got[2] == want[2] == max(0, H - shift)
    np.testing.assert_array_equal(got[1][: got[2]], inputs[shift:])
    np.testing.assert_allclose(got[0], want[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-12, atol=1e-12)


@given(
    seed=st.integers(0, 2**32 - 1),
    age=st.integers(0, 40),
    H=st.integers(2, 20),
    hp=st.integers(1, 20),
    reach=st.integers(1, 60),
)
@settings(max_examples=120, deadline=None)
def test_align_extrapolates_the_same_with_a_prediction(
    seed: int, age: int, H: int, hp: int, reach: int
) -> None:
    """Zero-input extrapolation past the plan's end by the stacked powers of A equals the
    loop (a prediction too short for it falls back to the loop)."""
    rng = np.random.default_rng(seed)
    states = rng.normal(size=(hp + 1, 4)) * 5.0
    want = align(MODEL, states, age, H)
    got = align(MODEL, states, age, H, None, Prediction.of(MODEL, reach))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
