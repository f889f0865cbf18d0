"""The tube (paper Problem 2): neighbours obeying the rate bound (19f) never leave it."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.dynamics import discretize
from agents.tube import (
    Tube,
    free_reach,
    half_widths,
    input_deviation_bounds,
    position_response,
    support,
)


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


@given(
    seed=st.integers(0, 2**32 - 1),
    damping=st.floats(0.0, 2.0),
    H=st.integers(3, 20),
    age=st.integers(0, 10),
    mu=st.floats(0.05, 1.0),
)
@settings(max_examples=60, deadline=None)
def test_a_newer_plan_and_its_tube_lie_inside_the_older_plans_tube(
    seed: int, damping: float, H: int, age: int, mu: float
) -> None:
    """The nesting the controller's hardened rows rest on (``agents.row_rules.harden_rows``):
    when the neighbour replans once under (19f), the newer plan's prediction grown by its tube
    (one step younger) stays inside the older plan's prediction grown by its tube, at every
    absolute step both plans cover. A row our plan keeps against the older box it therefore
    keeps against the newer one. (While ``(s - m) mu`` stays below its cap, the full range
    ``2 u_max``: the capped bound is still valid but no longer nested; with the scenarios'
    mu = 0.3 and u_max = 3 that is 20 steps after the plan, beyond every executed step.)"""
    rng = np.random.default_rng(seed)
    model = discretize(damping, 0.1, 2.0, 50.0)
    mu = min(mu, 2.0 * model.u_max / (H + 1))  # below the cap
    old = rng.uniform(-model.u_max, model.u_max, size=(H, 2))  # plan m (absolute steps m..)
    x_m = np.concatenate([rng.uniform(-10, 10, 2), rng.uniform(-2, 2, 2)])
    # plan m + 1: from the state plan m predicts (its first input was applied), every later
    # input moved by at most mu, one new input at the end
    moves = rng.choice([-1.0, 1.0, 0.0, rng.uniform(-1, 1)], size=(H - 1, 2)) * mu
    new = np.vstack([old[1:] + moves, rng.uniform(-model.u_max, model.u_max, size=(1, 2))])
    p_old = model.rollout(x_m, old)[:, :2]  # absolute steps m .. m+H
    p_new = model.rollout(model.step(x_m, old[0]), new)[:, :2]  # m+1 .. m+H+1
    g = position_response(model, 2 * H + 4)
    full = np.full(2, 2.0 * model.u_max)
    h_old = half_widths(g, input_deviation_bounds(H, H, np.full(2, mu), full))  # m .. m+H
    h_new = half_widths(g, input_deviation_bounds(H, H, np.full(2, mu), full))  # m+1 ..
    # absolute steps m+1 .. m+H: index n - m in the old arrays, n - m - 1 in the new ones
    grown = np.abs(p_new[:H] - p_old[1:]) + h_new[:H]
    assert np.all(grown <= h_old[1:] + 1e-9)
    # and so at every age: the tube our rows use is the same function of the plan's step
    tube = Tube(model, H, np.full(2, mu))
    n = min(H - age - 1, H)
    if n > 0:
        np.testing.assert_allclose(tube.over_horizon(age + 1)[:n], h_old[age + 2 : age + 2 + n])


@given(
    seed=st.integers(0, 2**32 - 1),
    damping=st.floats(0.0, 2.0),
    steps=st.integers(1, 40),
    v_max=st.floats(0.5, 8.0),
)
@settings(max_examples=60, deadline=None)
def test_free_reach_holds_every_admissible_input_sequence(
    seed: int, damping: float, steps: int, v_max: float
) -> None:
    """A plan made without the rate limit (19f) bounds nothing of its sender's later inputs:
    its box is every position the box of inputs and velocities lets the neighbour reach from
    the plan's measured state. Random, extreme and bang-bang sequences never leave it."""
    rng = np.random.default_rng(seed)
    model = discretize(damping, 0.1, 3.0, v_max)
    x = np.concatenate([rng.uniform(-10, 10, 2), rng.uniform(-v_max, v_max, 2)])
    lo, hi = free_reach(model, x, steps)
    a_vv, b_v = float(model.A[2, 2]), float(model.B[2, 0])
    kind = rng.integers(3)
    for n in range(steps):
        if kind == 0:
            u = rng.uniform(-model.u_max, model.u_max, 2)
        elif kind == 1:
            u = rng.choice([-model.u_max, model.u_max], 2)
        else:
            u = np.full(2, model.u_max if n < steps // 2 else -model.u_max)
        # the controller's velocity box: the input is clipped to keep |v| <= v_max
        v_lo = (-v_max - a_vv * x[2:]) / b_v
        v_hi = (v_max - a_vv * x[2:]) / b_v
        u = np.clip(u, np.minimum(v_lo, v_hi), np.maximum(v_lo, v_hi))
        x = model.step(x, np.clip(u, -model.u_max, model.u_max))
        assert np.all(x[:2] >= lo[n + 1] - 1e-9) and np.all(x[:2] <= hi[n + 1] + 1e-9)
