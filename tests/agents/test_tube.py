"""The tube (paper Problem 2): neighbours obeying the rate bound (19f) never leave it."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.dynamics import discretize
from agents.tube import Tube, half_widths, input_deviation_bounds, position_response, support


def chain_of_plans(
    rng: np.random.Generator, H: int, steps: int, mu: float, u_max: float, rate_limited: bool
) -> tuple[np.ndarray, np.ndarray]:
    """A stale plan's inputs (made at m = 0) and the inputs the neighbour really applied at
    absolute steps 0..steps-1, each replan changing any overlapping input by at most mu."""
    plan = rng.uniform(-u_max, u_max, size=(H, 2))
    stale = plan.copy()
    applied = np.empty((steps, 2))
    for s in range(steps):
        applied[s] = plan[0]
        # the next replan (made at s + 1): shift, move every overlapping input within +-mu
        nxt = np.empty_like(plan)
        if rate_limited:
            moves = rng.choice([-1.0, 1.0, 0.0, rng.uniform(-1, 1)], size=(H - 1, 2))
            nxt[:-1] = np.clip(plan[1:] + moves * mu, -u_max, u_max)
        else:
            nxt[:-1] = rng.uniform(-u_max, u_max, size=(H - 1, 2))
        nxt[-1] = rng.uniform(-u_max, u_max, size=2)
        plan = nxt
    return stale, applied


@given(
    seed=st.integers(0, 2**32 - 1),
    damping=st.floats(0.0, 2.0),
    H=st.integers(3, 25),
    age=st.integers(0, 12),
    mu=st.floats(0.05, 1.5),
    lost=st.booleans(),
)
@settings(max_examples=200, deadline=None)
def test_true_position_stays_in_the_tube(
    seed: int, damping: float, H: int, age: int, mu: float, lost: bool
) -> None:
    rng = np.random.default_rng(seed)
    model = discretize(damping, 0.1, 2.0, 50.0)
    steps = age + H
    stale_u, applied = chain_of_plans(rng, H, steps, mu, model.u_max, rate_limited=not lost)
    x0 = np.concatenate([rng.uniform(-10, 10, 2), rng.uniform(-2, 2, 2)])
    # the stale plan's prediction, extended past its end with zero input (as receivers do)
    stale_inputs = np.vstack([stale_u, np.zeros((steps - H, 2))])
    predicted = model.rollout(x0, stale_inputs)
    true = model.rollout(x0, applied)
    h = Tube(model, H, np.full(2, mu)).over_horizon(age, lost=lost)
    # our steps k+1..k+H are absolute steps age+1..age+H
    deviation = np.abs(true[age + 1 : age + 1 + H, :2] - predicted[age + 1 : age + 1 + H, :2])
    assert np.all(deviation <= h + 1e-9)


def test_the_tube_is_tight_for_an_extreme_sequence() -> None:
    """A neighbour pushing every input by +mu per replan reaches the bound exactly."""
    model = discretize(0.5, 0.1, 10.0, 50.0)
    H, mu = 10, 0.2
    g = position_response(model, 3 * H)
    bounds = input_deviation_bounds(H, H, np.full(2, mu), np.full(2, 20.0))
    h = half_widths(g, bounds)
    dev_inputs = bounds.copy()  # deviation s*mu at absolute step s
    dev = model.rollout(np.zeros(4), dev_inputs)
    np.testing.assert_allclose(dev[:, 0], h[:, 0], atol=1e-12)


def test_tube_grows_with_age_and_the_executed_step_matches_the_paper_bound() -> None:
    model = discretize(0.5, 0.1, 3.0, 6.0)
    tube = Tube(model, 20, np.full(2, 0.3))
    widths = [tube.over_horizon(a)[0, 0] for a in range(1, 8)]
    assert all(b > a for a, b in itertools.pairwise(widths))
    # at the executed step the input deviation bound is age * mu (paper eq. 17, d mu)
    bounds = input_deviation_bounds(6, 20, np.full(2, 0.3), np.full(2, 6.0))
    assert bounds[5, 0] == 5 * 0.3


def test_support_is_the_nearest_point_of_the_box() -> None:
    h = np.array([[1.0, 2.0]])
    n = np.array([[0.6, -0.8]])
    assert support(h, n)[0] == 0.6 * 1.0 + 0.8 * 2.0
    corners = np.array([[sx * 1.0, sy * 2.0] for sx in (-1, 1) for sy in (-1, 1)])
    assert max(-(corners @ n[0])) == support(h, n)[0]


def test_tube_is_cached_and_read_only() -> None:
    tube = Tube(discretize(0.5, 0.1, 3.0, 6.0), 20, np.full(2, 0.3))
    a = tube.over_horizon(5)
    assert tube.over_horizon(5) is a
    assert not a.flags.writeable
