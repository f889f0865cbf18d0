"""The controller: problem selection, rate limit (19f), fallback and failsafe."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.controller import Controller, HeldPlan, Problem, Situation
from agents.mission import Mission, mission_for
from orchestrator.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml"


@pytest.fixture
def mission() -> Mission:
    return mission_for(load_scenario(SCENARIO), 1)


def situation(
    m: Mission,
    k: int,
    plans: dict[int, HeldPlan | None],
    faulty: frozenset[int] = frozenset(),
    lost: frozenset[int] = frozenset(),
) -> Situation:
    H, L = m.controller.horizon, m.controller.tail_length
    return Situation(
        k=k,
        plans=plans,
        faulty=faulty,
        lost=lost,
        own_fault=False,
        target=m.targets(m.vid, k, H),
        offsets=m.offsets(k),
        neighbour_targets={j: m.targets(j, k, H + L) for j in m.neighbours},
    )


def hover_plan(m: Mission, position: tuple[float, float], step: int) -> HeldPlan:
    states = np.tile([position[0], position[1], 0.0, 0.0], (m.controller.horizon + 1, 1))
    return HeldPlan(step, states)


def test_naive_never_reconfigures(mission: Mission) -> None:
    ctl = Controller(mission.controller.__class__(**{**_fields(mission), "algorithm": "naive"}))
    x = mission.initial_state()
    plans = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 0)}
    d = ctl.step(x, situation(mission, 5, plans, faulty=frozenset({2})))
    assert d.problem == Problem.P1 and not d.rate_limited


def _fields(m: Mission) -> dict[str, object]:
    c = m.controller
    return {f: getattr(c, f) for f in c.__dataclass_fields__}


def test_reconfigured_inputs_obey_the_rate_limit(mission: Mission) -> None:
    ctl = Controller(mission.controller)
    x = mission.initial_state()
    mu = mission.controller.mu
    plans = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 0)}
    prev = ctl.step(x, situation(mission, 1, plans))
    assert prev.problem == Problem.P1
    for k in range(2, 8):
        x = mission.model.step(x, prev.applied)
        d = ctl.step(x, situation(mission, k, plans, faulty=frozenset({2})))
        assert d.problem == Problem.P3 and d.rate_limited
        # every input at an absolute time covered by both plans moved by at most mu
        assert np.all(np.abs(d.inputs[:-1] - prev.inputs[1:]) <= mu + 1e-6)
        assert d.ages == {2: k, 3: k}
        prev = d


def test_a_failed_solve_follows_the_shifted_plan_then_brakes(mission: Mission) -> None:
    ctl = Controller(mission.controller)
    x = mission.initial_state()
    plans = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 0)}
    first = ctl.step(x, situation(mission, 1, plans))
    # neighbour 2 now sits on top of us: the hard executed-step row cannot hold
    crash = {2: hover_plan(mission, (float(x[0]) + 0.5, float(x[1])), 1), 3: plans[3]}
    x1 = mission.model.step(x, first.applied)
    d = ctl.step(x1, situation(mission, 2, crash))
    assert d.problem == Problem.FALLBACK and ctl.qp_failures == 1
    np.testing.assert_allclose(d.inputs[:-1], first.inputs[1:])
    # after H failed steps the previous plan has run out: pure braking
    xs = x1
    for k in range(3, 3 + mission.controller.horizon + 1):
        xs = mission.model.step(xs, d.applied)
        d = ctl.step(xs, situation(mission, k, crash))
    assert d.problem == Problem.FALLBACK
    v = xs[2:]
    assert np.all(np.sign(d.applied) == -np.sign(v)) or np.allclose(v, 0, atol=1e-6)


def test_all_neighbours_lost_latches_the_failsafe(mission: Mission) -> None:
    ctl = Controller(mission.controller)
    x = mission.initial_state()
    plans = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 0)}
    d = ctl.step(x, situation(mission, 3, plans, lost=frozenset({2, 3})))
    assert d.problem == Problem.FAILSAFE and ctl.failsafe_latched
    d = ctl.step(mission.model.step(x, d.applied), situation(mission, 4, plans))
    assert d.problem == Problem.FAILSAFE  # latched until released


def test_non_finite_plans_never_leave_the_controller(mission: Mission) -> None:
    ctl = Controller(mission.controller)
    bad = HeldPlan(0, np.full((mission.controller.horizon + 1, 4), np.nan))
    plans = {2: bad, 3: hover_plan(mission, (5, 8.66), 0)}
    d = ctl.step(mission.initial_state(), situation(mission, 1, plans))
    assert d.problem == Problem.P1 and d.status == "solved"  # the bad plan was set aside
    assert np.all(np.isfinite(d.inputs)) and np.all(np.isfinite(d.states))


def test_the_qp_refuses_non_finite_data(mission: Mission) -> None:
    from agents.qp import DrhcQp, QpData, QpStructure

    qp = DrhcQp(mission.model, mission.controller.weights, QpStructure(5, 0))
    bad = QpData(
        np.array([0.0, np.nan, 0, 0]), np.zeros((5, 4)), -np.ones((5, 2)), np.ones((5, 2)), [], 4.0
    )
    with pytest.raises(ValueError, match="non-finite"):
        qp.update(bad)
