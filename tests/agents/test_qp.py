"""The one QP builder: equal to a reference solver, fixed sparsity, hard executed step."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.dynamics import discretize, terminal_weight
from agents.qp import DrhcQp, NeighbourTerm, QpData, QpStructure, QpWeights
from bench.qp_reference import solve_reference

MODEL = discretize(0.5, 0.1, 3.0, 6.0)
Q = np.diag([0.5, 0.5, 1.0, 1.0])
R = np.diag([0.1, 0.1])
WEIGHTS = QpWeights(Q, R, terminal_weight(MODEL, Q, R), np.diag([50.0, 50, 2, 2]), 1e3, 1e2)


def random_data(rng: np.random.Generator, structure: QpStructure, mu_box: bool) -> QpData:
    H, L = structure.horizon, structure.tail_length
    x0 = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-1.5, 1.5, 2)])
    target = np.tile(np.concatenate([rng.uniform(-5, 5, 2), [0.0, 0.0]]), (H, 1))
    terms = []
    for j in range(structure.n_neighbours):
        angle = rng.uniform(0, 2 * np.pi)
        start = x0[:2] + rng.uniform(4.5, 9.0) * np.array([np.cos(angle), np.sin(angle)])
        vel = rng.uniform(-1, 1, 2)
        taus = np.arange(1, H + 1)[:, None] * MODEL.dt
        pred = np.hstack([start + vel * taus, np.tile(vel, (H, 1))])
        diff = x0[:2] - pred[:, :2]
        normals = diff / np.linalg.norm(diff, axis=1, keepdims=True)
        term = NeighbourTerm(
            pred,
            np.concatenate([rng.uniform(-6, 6, 2), [0.0, 0.0]]),
            normals,
            rng.uniform(0, 0.5, H),
        )
        if j in structure.tails:
            term.tail_age = int(rng.integers(0, L + 3))  # includes inactive ages 0 and > L
            term.tail_start = pred[-1]
            term.tail_target = np.tile(pred[-1] * np.array([1, 1, 0, 0]), (L, 1))
        terms.append(term)
    lo, hi = np.full((H, 2), -3.0), np.full((H, 2), 3.0)
    if mu_box:
        prev = rng.uniform(-2.5, 2.5, (H, 2))
        lo, hi = np.maximum(lo, prev - 0.3), np.minimum(hi, prev + 0.3)
    return QpData(x0, target, lo, hi, terms, 4.0)


STRUCTURES = [
    QpStructure(8, 0),
    QpStructure(10, 2),
    QpStructure(12, 3, (1,), 5),
    QpStructure(20, 2, (0, 1), 10),
]


@given(seed=st.integers(0, 2**32 - 1), which=st.integers(0, len(STRUCTURES) - 1), mu=st.booleans())
@settings(max_examples=60, deadline=None)
def test_solution_equals_the_reference_solver(seed: int, which: int, mu: bool) -> None:
    rng = np.random.default_rng(seed)
    structure = STRUCTURES[which]
    qp = DrhcQp(MODEL, WEIGHTS, structure)
    for _ in range(3):  # the same problem object, updated: the update path must be exact too
        data = random_data(rng, structure, mu)
        qp.update(data)
        result = qp.solve(data.x0)
        ref = solve_reference(qp.matrices())
        if not ref.solved:
            assert not result.ok or result.status != "solved"
            continue
        assert result.status == "solved"
        gap = abs(result.objective - ref.objective) / max(1.0, abs(ref.objective))
        assert gap < 1e-6


def test_sparsity_pattern_is_fixed_across_updates() -> None:
    rng = np.random.default_rng(7)
    structure = QpStructure(20, 2, (1,), 10)
    qp = DrhcQp(MODEL, WEIGHTS, structure)
    patterns = []
    for _ in range(5):
        qp.update(random_data(rng, structure, True))
        m = qp.matrices()
        patterns.append(
            tuple(
                (m[k].indices.tobytes(), m[k].indptr.tobytes())  # type: ignore[attr-defined]
                for k in ("A", "G")
            )
        )
    assert len(set(patterns)) == 1


def test_executed_step_collision_is_hard_and_later_steps_are_soft() -> None:
    H = 10
    qp = DrhcQp(MODEL, WEIGHTS, QpStructure(H, 2))
    x0 = np.array([0.0, 0.0, 0.0, 0.0])
    # neighbour 0 heading straight at us: the executed step must keep d_min
    pred = np.tile([5.0, 0.0, 0.0, 0.0], (H, 1))
    pred[:, 0] -= np.arange(1, H + 1) * 0.4  # closes faster than we can flee
    far = np.tile([0.0, 30.0, 0.0, 0.0], (H, 1))
    normals0 = np.tile([-1.0, 0.0], (H, 1))
    normals1 = np.tile([0.0, -1.0], (H, 1))
    data = QpData(
        x0,
        np.tile([6.0, 0.0, 0.0, 0.0], (H, 1)),  # the target lies beyond the neighbour
        np.full((H, 2), -3.0),
        np.full((H, 2), 3.0),
        [
            NeighbourTerm(pred, np.zeros(4), normals0, np.zeros(H)),
            NeighbourTerm(far, np.array([0.0, -30.0, 0, 0]), normals1, np.zeros(H)),
        ],
        4.0,
    )
    qp.update(data)
    result = qp.solve(x0)
    assert result.ok
    gap_first = pred[0, 0] - result.states[1, 0]
    assert gap_first >= 4.0 - 1e-6
    assert result.max_slack > 0.0  # the far steps could not all keep d_min: slack, not failure


def test_infeasible_executed_step_is_never_reported_ok() -> None:
    H = 8
    qp = DrhcQp(MODEL, WEIGHTS, QpStructure(H, 2))
    x0 = np.array([0.0, 0.0, 3.0, 0.0])
    pred = np.tile([1.0, 0.0, 0.0, 0.0], (H, 1))  # already inside d_min, cannot get out in one step
    data = QpData(
        x0,
        np.tile([0.0, 0.0, 0.0, 0.0], (H, 1)),
        np.full((H, 2), -3.0),
        np.full((H, 2), 3.0),
        [
            NeighbourTerm(pred, np.zeros(4), np.tile([-1.0, 0.0], (H, 1)), np.zeros(H)),
            NeighbourTerm(pred, np.zeros(4), np.tile([1.0, 0.0], (H, 1)), np.zeros(H)),
        ],
        4.0,
    )
    qp.update(data)
    assert not qp.solve(x0).ok


def test_structure_is_validated() -> None:
    with pytest.raises(ValueError, match="horizon"):
        DrhcQp(MODEL, WEIGHTS, QpStructure(1, 0))
    with pytest.raises(ValueError, match="tail"):
        DrhcQp(MODEL, WEIGHTS, QpStructure(5, 2, (3,), 2))
