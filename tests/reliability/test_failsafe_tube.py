"""The bounded tube of a lost neighbour (agents/tube.py: latch_offset, lost_reach).

A lost neighbour may apply any input in its box until it latches the failsafe, then it brakes
with agents.dynamics.braking_input. The property test drives such neighbours with random and
extreme inputs (latching at the bound or earlier) and checks that they never leave the box.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.dynamics import braking_input, discretize
from agents.tube import latch_offset, lost_reach


def drive(model, x0: np.ndarray, raw: np.ndarray, latch: int, steps: int) -> np.ndarray:
    """Positions (steps + 1, 2) of a neighbour applying ``raw`` inputs (clipped to the box and to
    what keeps |v| <= v_max, as its controller does) until ``latch``, then braking."""
    a_vv, b_v = model.A[2, 2], model.B[2, 0]
    x = x0.copy()
    out = [x[:2].copy()]
    for n in range(steps):
        if n < latch:
            v = x[2:]
            lo = np.maximum(-model.u_max, (-model.v_max - a_vv * v) / b_v)
            hi = np.minimum(model.u_max, (model.v_max - a_vv * v) / b_v)
            u = np.clip(raw[n], lo, hi)
        else:
            u = braking_input(model, x[2:])
        x = model.step(x, u)
        out.append(x[:2].copy())
    return np.array(out)


@given(
    seed=st.integers(0, 2**32 - 1),
    damping=st.floats(0.0, 2.0),
    dt=st.sampled_from([0.05, 0.1, 0.2]),
    latch=st.integers(0, 30),
    earlier=st.integers(0, 30),
    style=st.sampled_from(["uniform", "bang", "switching"]),
)
@settings(max_examples=300, deadline=None)
def test_a_lost_neighbour_never_leaves_its_bounded_tube(
    seed: int, damping: float, dt: float, latch: int, earlier: int, style: str
) -> None:
    rng = np.random.default_rng(seed)
    model = discretize(damping, dt, 3.0, 6.0)
    steps = latch + 60
    x0 = np.concatenate([rng.uniform(-10, 10, 2), rng.uniform(-6, 6, 2)])
    if style == "uniform":
        raw = rng.uniform(-3.0, 3.0, size=(steps, 2))
    elif style == "bang":
        raw = np.tile(rng.choice([-3.0, 3.0], size=2), (steps, 1))
    else:  # bang-bang with random switching times
        raw = rng.choice([-3.0, 3.0], size=(steps, 2))
    lo, hi = lost_reach(model, x0, latch, steps)
    # the neighbour latches at the bound or at any earlier step
    own_latch = max(0, latch - earlier)
    p = drive(model, x0, raw, own_latch, steps)
    assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)


def test_the_bound_is_tight_and_stops_growing() -> None:
    model = discretize(0.5, 0.1, 3.0, 6.0)
    x0 = np.array([8.0, 8.0, 0.5, -0.2])
    latch = latch_offset(1.5, 0.1)
    lo, hi = lost_reach(model, x0, latch, 200)
    # full throttle until the latch, then braking, reaches the bound exactly
    up = drive(model, x0, np.full((200, 2), 3.0), latch, 200)
    down = drive(model, x0, np.full((200, 2), -3.0), latch, 200)
    np.testing.assert_allclose(up, hi, atol=1e-12)
    np.testing.assert_allclose(down, lo, atol=1e-12)
    # once braked to rest it is constant: the tube no longer grows
    np.testing.assert_array_equal(hi[100], hi[-1])
    np.testing.assert_array_equal(lo[100], lo[-1])
    half = (hi[-1] - lo[-1]) / 2
    assert np.all(half < 6.0)  # bounded (about 4.8 m per axis here)


def test_latch_offset_is_lost_after_plus_two_steps() -> None:
    # lost_after 1.5 s at 0.1 s: 15 steps of silence + the step it ran out + the latching step
    assert latch_offset(1.5, 0.1) == 17
    assert latch_offset(1.55, 0.1) == 17
    assert latch_offset(1.5, 0.1, extra_delay=0.45) == 21
