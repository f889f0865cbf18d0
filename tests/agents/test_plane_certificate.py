"""The agreed separating planes in the controller (the option on): on random fleets whose plans
arrive late or not at all, the shifted previous plan keeps every plane row of the next QP, and
every pair's plans keep d_min (they share a plane)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import scipy.sparse as sp
from hypothesis import example, given, settings
from hypothesis import strategies as st

from agents.controller import Controller, Decision, HeldPlan
from agents.mission import Mission, mission_for
from agents.planes import PlaneStart
from agents.plans import shifted
from agents.qp import DrhcQp
from agents.row_rules import ROW_EPS
from agents.scenario import load_scenario
from tests.controller_support import situation

FloatArray = npt.NDArray[np.float64]
SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml"
TOL = 1e-7  # m: the solver's accuracy is about 1e-8
# a plane row the previous plan kept to the solver's accuracy (seen up to 1.5e-7 m) is kept by
# less than ROW_EPS, the margin every plane row adds to d_min / 2: the pair still keeps d_min
IDS = (1, 2, 3)


@pytest.fixture(scope="module")
def missions() -> dict[int, Mission]:
    scenario = load_scenario(SCENARIO)
    return {i: mission_for(scenario, i) for i in IDS}


def plane_row_worst(qp: DrhcQp, states: FloatArray, inputs: FloatArray) -> float:
    """The worst violation (m) of ``qp``'s plane rows by the candidate plan."""
    problem = qp.problem()
    z = np.zeros(problem.n)
    z[qp.layout.iu : qp.layout.ix] = inputs.ravel()
    z[qp.layout.ix : qp.layout.isl] = states[1:].ravel()
    assert problem.G is not None
    first = qp.N * qp.H
    rows = (sp.csr_matrix(problem.G) @ z - problem.h_l)[first:]
    return float(max(np.max(-rows, initial=0.0), 0.0))


def _pairs(p: list[tuple[float, float]]) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    return [(p[0], p[1]), (p[0], p[2]), (p[1], p[2])]


@settings(max_examples=12, deadline=None)
@given(
    spots=st.lists(
        st.tuples(st.floats(-9.0, 9.0), st.floats(-9.0, 9.0)), min_size=3, max_size=3
    ).filter(lambda p: min(np.hypot(a[0] - b[0], a[1] - b[1]) for a, b in _pairs(p)) > 4.5),
    seed=st.integers(0, 2**31 - 1),
)
@example(
    spots=[(3.818327159103802, 3.5759014496888195), (-6.521484375, 6.625), (0.0, 0.0)], seed=187
)
def test_plane_rows_keep_the_previous_plan_feasible_and_pairs_apart(
    missions: dict[int, Mission], spots: list[tuple[float, float]], seed: int
) -> None:
    pos = {i: np.array(p) for i, p in zip(IDS, spots, strict=True)}
    rng = np.random.default_rng(seed)
    ctls, x = {}, {}
    for i in IDS:
        c = missions[i].controller
        start = PlaneStart(
            (spots[i - 1][0], spots[i - 1][1]), {j: spots[j - 1] for j in IDS if j != i}
        )
        ctls[i] = Controller(replace(c, planes=start))
        x[i] = np.array([*pos[i], 0.0, 0.0])
    model, H, d_min = missions[1].model, missions[1].controller.horizon, 4.0
    # per link (from, to): (arrival step, decision, its step); a message lost is not there
    sent: dict[tuple[int, int], list[tuple[int, Decision, int]]] = {
        (i, j): [] for i in IDS for j in IDS if i != j
    }
    last: dict[int, Decision] = {}
    newest = -1  # the newest plane vehicle 1 held (beyond the start's)
    for k in range(25):
        decisions = {}
        for i in IDS:
            plans: dict[int, HeldPlan | None] = {}
            for j in IDS:
                if j == i:
                    continue
                arrived = [(m, d) for at, d, m in sent[(j, i)] if at <= k]
                if not arrived:
                    plans[j] = None
                    continue
                m, d = max(arrived, key=lambda a: a[0])
                assert d.planes is not None
                plans[j] = HeldPlan(m, d.states, d.rate_limited, d.planes[i])
            d = ctls[i].step(x[i], situation(missions[i], k, plans))
            qp = ctls[i].last_qp
            if i in last and qp is not None and d.status.startswith("solved"):
                states, inputs, _ = shifted(model, x[i], last[i].inputs, 1, H)
                worst = plane_row_worst(qp, states, inputs)
                assert worst < ROW_EPS, (k, i, worst)
            decisions[i] = d
        for i in IDS:
            d = decisions[i]
            last[i] = d
            x[i] = model.step(x[i], d.applied)
            for j in IDS:
                if j != i:
                    delay = int(rng.integers(1, 4))
                    if rng.random() > 0.2:
                        sent[(i, j)].append((k + delay, d, k))
        held = decisions[1].planes
        assert held is not None
        newest = max(newest, *(max(steps) for steps in held.values()))
        # plans made at the same step keep d_min at every step (a common plane)
        for a in IDS:
            for b in IDS:
                if a < b:
                    gap = np.linalg.norm(
                        decisions[a].states[:, :2] - decisions[b].states[:, :2], axis=1
                    )
                    assert gap.min() >= d_min - TOL, (k, a, b, gap.min())
    assert newest > 0  # planes of plans were added, not only the start's
