"""The controller: problem selection, rate limit (19f), fallback and failsafe."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.controller import Controller, HeldPlan, Problem
from agents.dynamics import braking_input
from agents.mission import Mission, mission_for
from agents.row_rules import HEALTHY_ROW_CAP, SILENT_ROW_CAP, rated_neighbours, row_caps
from agents.scenario import load_scenario
from tests.controller_support import hover_plan, situation

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml"


@pytest.fixture
def mission() -> Mission:
    return mission_for(load_scenario(SCENARIO), 1)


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


def test_a_failed_solve_follows_the_shifted_plan_then_the_failsafe(mission: Mission) -> None:
    ctl = Controller(mission.controller)
    H = mission.controller.horizon
    x = mission.initial_state()
    plans = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 0)}
    first = ctl.step(x, situation(mission, 1, plans))
    # neighbour 2 now sits on top of us: the hard executed-step row cannot hold
    crash = {2: hover_plan(mission, (float(x[0]) + 0.5, float(x[1])), 1), 3: plans[3]}
    xs = mission.model.step(x, first.applied)
    d = ctl.step(xs, situation(mission, 2, crash))
    assert d.problem == Problem.FALLBACK and ctl.qp_failures == 1 and d.degraded
    assert d.rejected is not None and not d.rejected.ok  # kept for diagnostics only
    np.testing.assert_allclose(d.inputs[:-1], first.inputs[1:])
    # the last solved plan (made at k = 1) lasts H - 1 more steps: k = 2 .. H
    for k in range(3, H + 1):
        xs = mission.model.step(xs, d.applied)
        d = ctl.step(xs, situation(mission, k, crash))
        assert d.problem == Problem.FALLBACK, k
        np.testing.assert_allclose(d.inputs[: H - k + 1], first.inputs[k - 1 :])
    # it has run out: the failsafe QP, not latched; no input can hold the executed-step row, so
    # that row is relaxed and the QP retreats from the obstacle instead of braking blindly
    obstacle = crash[2].states[0, :2]
    gaps = []
    for k in range(H + 1, H + 16):
        xs = mission.model.step(xs, d.applied)
        d = ctl.step(xs, situation(mission, k, crash))
        assert d.problem == Problem.FAILSAFE and d.degraded and not d.latched, k
        assert d.status == "solved:retreat", k
        assert not ctl.failsafe_latched
        gaps.append(float(np.linalg.norm(xs[:2] - obstacle)))
    assert gaps[-1] > gaps[0] + 0.5 and all(b > a for a, b in itertools.pairwise(gaps[5:]))
    # the obstacle goes (fresh plans: a plan 35 steps old would have a tube wider than the
    # fleet): the very next step solves the normal problem again
    xs = mission.model.step(xs, d.applied)
    fresh = {j: hover_plan(mission, tuple(p.states[0, :2]), H + 15) for j, p in plans.items()}
    d = ctl.step(xs, situation(mission, H + 16, fresh))
    assert d.problem == Problem.P1 and d.status == "solved" and not d.degraded


def test_all_neighbours_lost_latches_the_failsafe(mission: Mission) -> None:
    ctl = Controller(mission.controller)
    x = mission.initial_state()
    x[2:] = [1.0, -0.5]
    plans = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 0)}
    every = frozenset({2, 3})
    d = ctl.step(x, situation(mission, 3, plans, faulty=every, lost=every))
    assert d.problem == Problem.FAILSAFE and ctl.failsafe_latched and d.latched
    # the vehicle that lost everyone brakes: the contract its neighbours' tubes rely on
    assert d.status == "braking"
    np.testing.assert_allclose(d.applied, braking_input(mission.model, x[2:]))
    x = mission.model.step(x, d.applied)
    d = ctl.step(x, situation(mission, 4, plans, faulty=every))
    assert d.problem == Problem.FAILSAFE and d.latched  # latched until the detector is normal
    x = mission.model.step(x, d.applied)
    d = ctl.step(x, situation(mission, 5, plans))
    assert d.problem == Problem.P1 and not ctl.failsafe_latched


def test_a_neighbour_of_a_lost_vehicle_latches_the_failsafe_qp(mission: Mission) -> None:
    ctl = Controller(mission.controller)
    x = mission.initial_state()
    x[2:] = [0.8, 0.4]
    plans = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 20)}
    lost = frozenset({2})
    d = ctl.step(x, situation(mission, 21, plans, faulty=lost, lost=lost))
    assert d.problem == Problem.FAILSAFE and d.latched and d.status == "solved"
    assert not d.rate_limited  # the first step: no previous plan to stay close to
    assert not d.degraded
    # it comes to rest near where braking would stop, and stays latched while 2 is lost;
    # every later plan obeys 19f (the compatibility constraint of every mode); 3 stays fresh
    for k in range(22, 70):
        x = mission.model.step(x, d.applied)
        plans[3] = hover_plan(mission, (5, 8.66), k - 1)
        d = ctl.step(x, situation(mission, k, plans, faulty=lost, lost=lost))
        assert d.problem == Problem.FAILSAFE and d.status == "solved", k
        assert d.rate_limited
    assert np.hypot(*x[2:]) < 1e-2
    # 2 is heard again (slow channel, age 5) but still in V_F (the detector's hysteresis);
    # 3, healthy, is heard fresh as ever
    heard = {2: hover_plan(mission, (10, 0), 65), 3: hover_plan(mission, (5, 8.66), 69)}
    x = mission.model.step(x, d.applied)
    d = ctl.step(x, situation(mission, 70, heard, faulty=lost))
    assert d.problem == Problem.FAILSAFE and d.latched and d.status == "solved"
    assert d.rate_limited  # 2 may now be predicting us from a stale plan: 19f applies
    x = mission.model.step(x, d.applied)
    d = ctl.step(x, situation(mission, 71, heard))
    assert d.problem == Problem.P1 and not d.latched


def test_the_failsafe_keeps_clear_of_the_bounded_tube_of_a_lost_neighbour(
    mission: Mission,
) -> None:
    """The lost tube stops growing: the executed-step margin is the same at any later age."""
    ctl = Controller(mission.controller)
    x = mission.initial_state()
    far = (float(x[0]) - 30.0, float(x[1]))
    lost = frozenset({2})
    margins = []
    for age in (30, 60, 120):
        plans = {2: hover_plan(mission, far, 0), 3: hover_plan(mission, (5, 8.66), age - 1)}
        terms = ctl._terms(x, situation(mission, age, plans, lost=lost), lost, ())
        margins.append(terms[0].margins.copy())
        assert np.allclose(terms[0].predicted[:, :2], far, atol=1e-9)  # centred, at rest
    np.testing.assert_allclose(margins[0], margins[1])
    np.testing.assert_allclose(margins[1], margins[2])
    assert 3.0 < margins[0][0] < 8.0  # about 4.8 m per axis: full range 1.7 s, then braking


def test_naive_latches_only_when_everyone_is_lost(mission: Mission) -> None:
    ctl = Controller(mission.controller.__class__(**{**_fields(mission), "algorithm": "naive"}))
    x = mission.initial_state()
    plans = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 0)}
    d = ctl.step(x, situation(mission, 3, plans, faulty=frozenset({2}), lost=frozenset({2})))
    assert d.problem == Problem.P1 and not ctl.failsafe_latched


def test_non_finite_plans_never_leave_the_controller(mission: Mission) -> None:
    ctl = Controller(mission.controller)
    bad = HeldPlan(0, np.full((mission.controller.horizon + 1, 4), np.nan))
    plans = {2: bad, 3: hover_plan(mission, (5, 8.66), 0)}
    d = ctl.step(mission.initial_state(), situation(mission, 1, plans))
    assert d.problem == Problem.P1 and d.status == "solved"  # the bad plan was set aside
    assert np.all(np.isfinite(d.inputs)) and np.all(np.isfinite(d.states))


def test_the_qp_refuses_non_finite_data(mission: Mission) -> None:
    from agents.qp import DrhcQp
    from agents.qp_data import Neighbours, QpData, QpStructure

    qp = DrhcQp(mission.model, mission.controller.weights, QpStructure(5, 0))
    x0 = np.array([0.0, np.nan, 0, 0])
    box = np.ones((5, 2))
    bad = QpData(x0, np.zeros((5, 4)), -box, box, Neighbours.of([], 5), 4.0)
    with pytest.raises(ValueError, match="non-finite"):
        qp.update(bad)


def test_normals_of_stacked_neighbours_equal_each_neighbour_alone() -> None:
    from agents.neighbour_terms import _normals

    rng = np.random.default_rng(3)
    H = 12
    x = np.array([0.5, -0.2, 1.0, 0.0])
    own = rng.normal(size=(H, 2)) * 5.0
    preds = rng.normal(size=(3, H, 4)) * 5.0
    preds[1, 4, :2] = own[4]  # one row where the neighbour sits on our previous plan
    stacked = _normals(own - preds[:, :, :2], x, preds)
    for i in range(3):
        alone = _normals(own - preds[i, :, :2], x, preds[i])
        np.testing.assert_array_equal(stacked[i], alone)  # bit for bit
        np.testing.assert_allclose(np.linalg.norm(alone, axis=1), 1.0)
    # the coincident row takes the direction from the neighbour's first position to us
    fb = x[:2] - preds[1, 0, :2]
    np.testing.assert_allclose(stacked[1, 4], fb / np.linalg.norm(fb))
    # away from it, the plain definition: (ours - theirs) / |ours - theirs|
    d = own - preds[0, :, :2]
    np.testing.assert_array_equal(stacked[0], d / np.linalg.norm(d, axis=1, keepdims=True))


def test_the_published_plan_is_the_solved_plan(mission: Mission) -> None:
    ctl = Controller(mission.controller)
    x = mission.initial_state()
    plans = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 0)}
    for k, faulty in ((1, frozenset()), (2, frozenset({2})), (3, frozenset({2}))):
        d = ctl.step(x, situation(mission, k, plans, faulty=faulty))
        res = ctl.last_result
        assert res is not None and res.ok and ctl.last_qp is not None
        np.testing.assert_array_equal(d.states, res.states)
        np.testing.assert_array_equal(d.inputs, res.inputs)
        np.testing.assert_array_equal(d.states[0], x)
        np.testing.assert_array_equal(d.applied, d.inputs[0])
        # the plan is the model's rollout of its inputs (extraction kept states and inputs apart)
        np.testing.assert_allclose(mission.model.rollout(x, d.inputs), d.states, atol=1e-6)
        assert d.solver_ms >= 0.0 and d.solver_update_ms >= 0.0
        x = mission.model.step(x, d.applied)
    assert d.problem == Problem.P3


def test_a_neighbour_without_a_plan_leaves_the_others_normals_unchanged(mission: Mission) -> None:
    both = {2: hover_plan(mission, (10, 0), 0), 3: hover_plan(mission, (5, 8.66), 0)}
    one: dict[int, HeldPlan | None] = {2: None, 3: both[3]}
    x = mission.initial_state()
    terms = Controller(mission.controller)._terms(x, situation(mission, 1, both), frozenset(), ())
    lone = Controller(mission.controller)._terms(x, situation(mission, 1, one), frozenset(), ())
    assert not lone[0].active and lone[1].active
    np.testing.assert_array_equal(lone[1].normals, terms[1].normals)
    np.testing.assert_array_equal(lone[1].predicted, terms[1].predicted)


def test_a_healthy_rate_limited_neighbour_gets_the_19f_tube_of_its_age(mission: Mission) -> None:
    """While we reconfigure, a healthy neighbour's fresh plan is not what it will fly either:
    it replans by up to mu per input (19f), which its tube covers; a plan that says it was
    made without 19f gets none (the nominal Problem 1 assumption), nor does anyone in P1."""
    from agents.tube import support

    ctl = Controller(mission.controller)
    x = mission.initial_state()
    faulty = frozenset({2})
    for flag in (True, None, False):
        plans = {
            2: hover_plan(mission, (10, 0), 3),
            3: HeldPlan(9, hover_plan(mission, (5, 8.66), 9).states, rate_limited=flag),
        }
        s = situation(mission, 10, plans, faulty=faulty)
        rated = rated_neighbours(ctl.config, s, faulty, rate_limited=True)
        terms = ctl._terms(x, s, faulty, (0,), rated)
        if flag is False:
            assert rated == frozenset() and not terms[1].margins.any()
        else:
            assert rated == {3}
            want = support(ctl._tube.over_horizon(1), terms[1].normals)
            np.testing.assert_allclose(terms[1].margins, want)
            assert terms[1].tail_age == 0  # a tube, no tail: its plan is fresh
    assert rated_neighbours(ctl.config, s, frozenset(), rate_limited=False) == frozenset()


def test_a_faulty_plan_made_without_19f_gets_the_reach_box_not_the_tube(mission: Mission) -> None:
    """The detection window: a faulty neighbour's plan from before its own detection (its
    ``r`` flag off) bounds nothing of its replans since; its rows keep d_min from the box of
    everything its input box lets it reach from the plan's state (``agents.tube.free_reach``),
    the prediction (and the formation cost) stays its plan, and it gets no optimistic tail."""
    from agents.tube import free_reach, support

    ctl = Controller(mission.controller)
    x = mission.initial_state()
    faulty = frozenset({2})
    k, m = 10, 6
    states = hover_plan(mission, (10, 0), m).states.copy()
    states[:, 2] = -0.5  # drifting towards us
    states[:, 0] += -0.5 * mission.dt * np.arange(states.shape[0])
    margins = {}
    for flag in (True, False):
        plans = {2: HeldPlan(m, states, rate_limited=flag), 3: hover_plan(mission, (5, 8.66), 9)}
        term = ctl._terms(x, situation(mission, k, plans, faulty=faulty), faulty, (0,))[0]
        margins[flag] = term.margins.copy()
        if flag is False:
            H, age = mission.controller.horizon, k - m
            lo, hi = free_reach(mission.model, states[0], age + H)
            centre, half = (lo + hi)[age + 1 :] / 2, (hi - lo)[age + 1 :] / 2
            n = term.normals
            # the row's right-hand side: d_min from the nearest point of the reach box
            rhs = np.einsum("ij,ij->i", n, term.predicted[:, :2]) + term.margins
            np.testing.assert_allclose(rhs, np.einsum("ij,ij->i", n, centre) + support(half, n))
            covered = states.shape[0] - age - 1  # the plan's own states (then extrapolated)
            np.testing.assert_allclose(term.predicted[:covered], states[age + 1 :])
            assert term.tail_age == 0
        else:
            assert term.tail_age == k - m
    assert np.all(margins[False] > margins[True])


@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.floats(0.01, 3.0),
)
@settings(max_examples=80, deadline=None)
def test_normals_from_the_nearest_point_of_a_box_give_its_exact_distance(
    seed: int, scale: float
) -> None:
    """Our rows linearize at the nearest point of a neighbour's box: the row's value at our
    previous plan is then the exact distance from that plan to the box, the largest value any
    direction gives -- so a newer box nested in the old one cannot make a row our previous
    plan kept fail (the induction of ``agents.row_rules.harden_rows``)."""
    from agents.neighbour_terms import _from_box, _normals
    from agents.tube import support

    rng = np.random.default_rng(seed)
    H = 6
    centre = rng.normal(size=(H, 2)) * 3.0
    half = rng.uniform(0.0, scale, size=(H, 2))
    own = centre + rng.normal(size=(H, 2)) * 4.0
    own = np.where(np.abs(own - centre) <= half, centre + 1.5 * half + 0.01, own)  # outside
    diff = own - centre
    _from_box(diff, half)
    n = _normals(diff, np.zeros(4), np.hstack([centre, np.zeros((H, 2))]))
    value = np.einsum("ij,ij->i", n, own - centre) - support(half, n)
    nearest = np.clip(own, centre - half, centre + half)
    np.testing.assert_allclose(value, np.linalg.norm(own - nearest, axis=1), atol=1e-9)
    for _ in range(20):  # no other unit direction separates better
        angle = rng.uniform(0, 2 * np.pi, H)
        other = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        other_value = np.einsum("ij,ij->i", other, own - centre) - support(half, other)
        assert np.all(other_value <= value + 1e-9)


def test_rows_the_previous_plan_keeps_are_hard_and_stay_kept(mission: Mission) -> None:
    """While rate-limited, every row the previous plan (the rate box's centre) keeps is made
    hard, so the solution never trades it for formation cost; steps later the plan still
    keeps every hard row (the certificate carries over)."""
    ctl = Controller(mission.controller)
    x = mission.initial_state()
    x[2:] = [1.0, 0.0]
    faulty = frozenset({2})
    seen_hard = 0
    for k in range(1, 25):
        plans = {
            2: HeldPlan(max(0, k - 4), hover_plan(mission, (10.0, 0), 0).states, True),
            3: HeldPlan(k - 1, hover_plan(mission, (5, 8.66), 0).states, True),
        }
        s = situation(mission, k, plans, faulty=faulty if k > 1 else frozenset())
        d = ctl.step(x, s)
        assert d.status == "solved", k
        qp, res = ctl.last_qp, ctl.last_result
        assert qp is not None and res is not None
        if k > 1:
            assert d.problem == Problem.P3
            # the hard rows carry no slack in the solution
            z = qp.solver.result.x
            H = qp.H
            for j in range(qp.N):
                hard = np.flatnonzero(qp._g_slack[j] == 0.0) + 2  # taus
                seen_hard += hard.size
                for tau in hard:
                    p = z[qp.layout.x_index(tau) : qp.layout.x_index(tau) + 2]
                    g = qp._g_p[j, tau - 1]
                    assert g @ p >= qp.h_l[j * H + tau - 1] - 1e-6, (k, j, tau)
        x = mission.model.step(x, d.applied)
    assert seen_hard > 0


@given(age2=st.integers(0, 25), age3=st.integers(0, 25), faulty=st.sets(st.sampled_from([2, 3])))
@settings(max_examples=60, deadline=None)
def test_row_caps_follow_the_neighbours_state(age2: int, age3: int, faulty: set[int]) -> None:
    """Row caps: a healthy neighbour's is HEALTHY_ROW_CAP; a faulty one whose plan is at most
    max_age old (its plans still arrive) keeps its whole tube; one silent for longer only
    SILENT_ROW_CAP."""
    m = mission_for(load_scenario(SCENARIO), 1)
    ctl = Controller(m.controller)
    k = 30
    ages = {2: age2, 3: age3}
    plans: dict[int, HeldPlan | None] = {j: hover_plan(m, (0, 0), k - a) for j, a in ages.items()}
    s = situation(m, k, plans, faulty=frozenset(faulty))
    out = row_caps(ctl.config, s, frozenset(faulty))
    max_age = m.scenario.reconfiguration.max_age
    for i, j in enumerate(m.neighbours):
        if j not in faulty:
            assert out[i] == HEALTHY_ROW_CAP
        elif ages[j] <= max_age:
            assert np.isinf(out[i])
        else:
            assert out[i] == SILENT_ROW_CAP


@given(
    vx=st.floats(-2.0, 2.0),
    vy=st.floats(-2.0, 2.0),
    faulty=st.sets(st.sampled_from([2, 3])),
    steps=st.integers(1, 12),
)
@settings(max_examples=25, deadline=None)
def test_algorithm_2_plans_end_at_rest_and_naive_ones_need_not(
    vx: float, vy: float, faulty: set[int], steps: int
) -> None:
    """Algorithm 2's plans end at rest in every mode (the shifted plan, extended by a hold, is
    then a feasible point of the next QP's terminal rows too); Algorithm 1's are the paper's."""
    m = mission_for(load_scenario(SCENARIO), 1)
    plans: dict[int, HeldPlan | None] = {
        2: hover_plan(m, (10, 0), 0),
        3: hover_plan(m, (5, 8.66), 0),
    }
    for algorithm in ("reconfigurable", "naive"):
        ctl = Controller(m.controller.__class__(**{**_fields(m), "algorithm": algorithm}))
        x = np.array([0.0, 0.0, vx, vy])
        ends = []
        for k in range(1, steps + 1):
            d = ctl.step(
                x, situation(m, k, plans, faulty=frozenset(faulty) if k > 3 else frozenset())
            )
            ends.append(float(np.abs(d.states[-1, 2:]).max()))
            x = d.states[1]
        if algorithm == "reconfigurable":
            assert max(ends) <= 1e-6
        elif abs(vx) + abs(vy) > 0.5:
            assert max(ends) > 1e-3  # cruising: the paper's Problem 1 does not stop at H
