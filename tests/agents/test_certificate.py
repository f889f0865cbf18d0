"""The feasibility certificate of Algorithm 2: on random fleets and plans, the shifted previous
plan is a feasible point of the next QP (every hard row, the 19f input box, the velocity box, the
dynamics and, in Problems 1 and 3, the rows that end the plan at rest), in Problems 1 and 3 and
the failsafe QP and across the switches between them, while the neighbours replan under 19f."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.controller import Controller, HeldPlan
from agents.dynamics import DiscreteModel
from agents.mission import Mission, mission_for
from agents.plans import shifted
from agents.qp import DrhcQp
from agents.scenario import load_scenario
from tests.controller_support import situation

FloatArray = npt.NDArray[np.float64]
SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml"
TOL = 1e-7  # m (rows), m/s^2 and m/s (boxes): the solver's accuracy is about 1e-8


@pytest.fixture(scope="module")
def mission() -> Mission:
    return mission_for(load_scenario(SCENARIO), 1)


def rollout(model: DiscreteModel, x0: FloatArray, inputs: FloatArray) -> FloatArray:
    states = [np.asarray(x0, dtype=np.float64)]
    for u in inputs:
        states.append(model.step(states[-1], u))
    return np.array(states)


def candidate_violations(qp: DrhcQp, states: FloatArray, inputs: FloatArray) -> dict[str, float]:
    """How far the candidate (states (H+1, 4), inputs (H, 2)) is from feasible in ``qp``: the
    worst violation of the dynamics, the boxes and the hard rows (soft rows get their slack),
    and how many rows are hard."""
    problem = qp.problem()
    z = np.zeros(problem.n)
    z[qp.layout.iu : qp.layout.ix] = inputs.ravel()
    z[qp.layout.ix : qp.layout.isl] = states[1:].ravel()
    G = sp.csr_matrix(problem.G)
    h_l = problem.h_l
    H = qp.H
    rows = (G @ z - h_l).reshape(qp.N, H)
    hard = np.ones((qp.N, H), dtype=bool)
    for j in range(qp.N):
        for h in range(1, H):
            col = qp.layout.slack_index(j, h + 1)
            coefficient = G[j * H + h, col]
            if coefficient != 0.0:
                hard[j, h] = False
    A, b = sp.csr_matrix(problem.A), problem.b
    for slot in range(len(qp.structure.tails)):
        # a faulty neighbour's tail with zero inputs: its dynamics alone (the rows are soft)
        row = qp.layout.tail_rows[slot]
        y = b[row : row + 4].copy()
        for q in range(1, qp.L + 1):
            z[qp.layout.y_index(slot, q) : qp.layout.y_index(slot, q) + 4] = y
            y = qp.model.A @ y
    rows = (G @ z - h_l).reshape(qp.N, H)
    for j in range(qp.N):
        for h in range(1, H):
            col = qp.layout.slack_index(j, h + 1)
            if not hard[j, h]:
                z[col] = max(0.0, -rows[j, h] / G[j * H + h, col])
    x_l, x_u = problem.x_l, problem.x_u
    return {
        "dynamics": float(np.max(np.abs(A @ z - b))),
        "box": float(max(np.max(x_l - z), np.max(z - x_u), 0.0)),
        "hard rows": float(max(np.max(-rows[hard]), 0.0)),
        "hard row count": float(hard.sum()),
    }


neighbour = st.tuples(
    st.floats(5.5, 12.0),  # m from us
    st.floats(-np.pi, np.pi),  # bearing
    st.floats(-1.5, 1.5),  # m/s
    st.floats(-1.5, 1.5),
)


@settings(max_examples=80, deadline=None)
@given(
    n2=neighbour,
    n3=neighbour,
    own_v=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)),
    modes=st.sampled_from(
        [
            "P1->P1",
            "P1->P3",
            "P3->P3",
            "P3->P1",
            "P1->failsafe",
            "P3->failsafe",
            "failsafe->failsafe",
            "failsafe->P1",
        ]
    ),
    seed=st.integers(0, 2**31 - 1),
)
def test_the_shifted_previous_plan_is_feasible_for_the_next_qp(
    mission: Mission,
    n2: tuple[float, float, float, float],
    n3: tuple[float, float, float, float],
    own_v: tuple[float, float],
    modes: str,
    seed: int,
) -> None:
    rng = np.random.default_rng(seed)
    m, model = mission, mission.model
    H, mu = m.controller.horizon, m.controller.mu
    ctl = Controller(m.controller)
    x = np.array([0.0, 0.0, own_v[0], own_v[1]])
    before, after = modes.split("->")
    # P3: neighbour 2 is faulty (its plan goes stale); failsafe: 2 is lost
    faulty_before = frozenset({2}) if before != "P1" else frozenset()
    faulty_after = frozenset({2}) if after != "P1" else frozenset()
    lost_before = frozenset({2}) if before == "failsafe" else frozenset()
    lost_after = frozenset({2}) if after == "failsafe" else frozenset()
    # neighbours' true states and plans (stamp k - 1), inputs drawn in the box
    true_states, inputs = {}, {}
    for j, (r, bearing, vx, vy) in ((2, n2), (3, n3)):
        true_states[j] = np.array([r * np.cos(bearing), r * np.sin(bearing), vx, vy])
        inputs[j] = rng.uniform(-0.5, 0.5, size=(H, 2))
    k = 30
    # a first step to have a previous plan, then the step whose plan the certificate shifts
    for step in (k - 1, k):
        plans = {}
        for j in (2, 3):
            plans[j] = HeldPlan(step - 1, rollout(model, true_states[j], inputs[j]), True)
        faulty, lost = (faulty_before, lost_before) if step == k else (frozenset(), frozenset())
        d = ctl.step(x, situation(m, step, plans, faulty, lost))
        # every neighbour replans under 19f: its input at each step moves by at most mu
        for j in (2, 3):
            true_states[j] = model.step(true_states[j], inputs[j][0])
            nxt = np.vstack([inputs[j][1:], inputs[j][-1:]])
            nxt[:-1] += rng.uniform(-mu, mu, size=(H - 1, 2))
            inputs[j] = np.clip(nxt, -model.u_max, model.u_max)
        x = model.step(x, d.applied)
    assert d.status.startswith("solved")
    # the next step: the QP this certificate is about
    fresh = {j: HeldPlan(k, rollout(model, true_states[j], inputs[j]), True) for j in (2, 3)}
    if faulty_after:
        fresh[2] = plans[2]  # a faulty neighbour's plan is not refreshed: one step older
    ctl.step(x, situation(m, k + 1, fresh, faulty_after, lost_after))
    assert ctl.last_qp is not None
    states, cand_inputs, _ = shifted(model, x, d.inputs, 1, H)
    worst = candidate_violations(ctl.last_qp, states, cand_inputs)
    assert worst["dynamics"] < 1e-9, worst
    assert worst["box"] < TOL, worst
    assert worst["hard rows"] < TOL, worst
    assert worst["hard row count"] > 2 * ctl.last_qp.N, worst  # rows beyond the executed ones
    # Problems 1 and 3 end at rest after a plan that did (the dynamics residual above covers
    # those two rows); the failsafe QP does not ask it
    if after == "failsafe":
        assert not ctl.last_qp.structure.terminal_rest
    elif before != "failsafe":
        assert ctl.last_qp.structure.terminal_rest, modes
