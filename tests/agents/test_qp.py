"""The one QP builder: the optimum of the documented problem, fixed sparsity, hard executed step."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.dynamics import discretize, terminal_weight
from agents.qp import DrhcQp
from agents.qp_data import Neighbours, NeighbourTerm, QpData, QpStructure, QpWeights
from tests.agents.documented_qp import DAQP_INFEASIBLE, DAQP_OPTIMAL, DocumentedQp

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
    return QpData(x0, target, lo, hi, Neighbours.of(terms, H), 4.0)


STRUCTURES = [
    QpStructure(8, 0),
    QpStructure(10, 2),
    QpStructure(12, 3, (1,), 5),
    QpStructure(20, 2, (0, 1), 10),
]


# Tolerances against the documented problem solved by DAQP (an active-set solution, exact on
# its active set to rounding). PIQP stops at scaled residuals and duality gap of 1e-8/1e-9:
FEASIBLE_M = 1e-6  # m (or m/s, m/s^2): PIQP's worst bound or row violation (seen: 5e-9)
SAME_OPTIMUM = 1e-6  # relative cost gap counted as the same optimum (seen: 6e-9)
SAME_STATES = 1e-6  # m, m/s: PIQP's states against the rollout of its inputs (seen: 4e-10)


def _free_variables(qp: DrhcQp, doc: DocumentedQp, inputs: np.ndarray) -> np.ndarray:
    """PIQP's solution as the documented problem's free variables: our inputs, the slack of
    each soft row and each used tail's inputs, read at their places in ``z`` (docs/qp.md)."""
    z, layout = qp.solver.result.x, qp.layout
    slack = {(j, tau): float(z[layout.slack_index(j, tau)]) for j, tau in doc.slack}
    tails = {}
    for j, a in doc.ages.items():
        v0 = layout.v_index(qp.structure.tails.index(j), 0)
        tails[j] = z[v0 : v0 + 2 * a].reshape(a, 2)
    return doc.free_variables(inputs, slack, tails)


@given(seed=st.integers(0, 2**32 - 1), which=st.integers(0, len(STRUCTURES) - 1), mu=st.booleans())
@settings(max_examples=60, deadline=None)
def test_solution_equals_the_reference_solver(seed: int, which: int, mu: bool) -> None:
    """PIQP's answer to the assembled QP is the optimum of the documented problem formed apart
    from the assembly (``tests/agents/documented_qp.py``: dense, the states eliminated through
    the dynamics) and solved by DAQP: feasible there, of the same cost, and within the distance
    strong convexity allows, ``|w - w*|_H^2 <= 2 (J(w) - J*)``; infeasible exactly when DAQP
    finds the documented problem infeasible. Neighbours switch on and off, rows turn hard."""
    rng = np.random.default_rng(seed)
    structure = STRUCTURES[which]
    qp = DrhcQp(MODEL, WEIGHTS, structure)
    for _ in range(3):  # the same problem object, updated: the update path must be exact too
        data = random_data(rng, structure, mu)
        nbs = data.neighbours
        for j in range(len(nbs)):
            nbs.active[j] = bool(rng.random() > 0.25)
            if rng.random() > 0.5:
                nbs.hard[j] = rng.random(structure.horizon) > 0.5
        qp.update(data)
        result = qp.solve(data.x0)
        doc = DocumentedQp(MODEL, WEIGHTS, structure, data)
        ref = doc.solve()
        assert ref.exitflag in (DAQP_OPTIMAL, DAQP_INFEASIBLE), f"DAQP exit {ref.exitflag}"
        if ref.exitflag == DAQP_INFEASIBLE:
            assert not result.ok or result.status != "solved"
            continue
        assert result.status == "solved"
        w = _free_variables(qp, doc, result.inputs)
        assert doc.violation(w) < FEASIBLE_M
        excess = doc.cost(w) - ref.cost
        assert abs(excess) / max(1.0, abs(ref.cost)) < SAME_OPTIMUM
        d = w - ref.w
        assert d @ doc.Hd @ d <= 2.0 * abs(excess) + 1e-12 * max(1.0, abs(ref.cost))
        np.testing.assert_allclose(result.states, doc.states(w), atol=SAME_STATES)


def test_sparsity_pattern_is_fixed_across_updates() -> None:
    rng = np.random.default_rng(7)
    structure = QpStructure(20, 2, (1,), 10)
    qp = DrhcQp(MODEL, WEIGHTS, structure)
    patterns = []
    for _ in range(5):
        qp.update(random_data(rng, structure, True))
        m = qp.problem()
        assert m.G is not None
        patterns.append(tuple((x.indices.tobytes(), x.indptr.tobytes()) for x in (m.A, m.G)))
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
        Neighbours.of(
            [
                NeighbourTerm(pred, np.zeros(4), normals0, np.zeros(H)),
                NeighbourTerm(far, np.array([0.0, -30.0, 0, 0]), normals1, np.zeros(H)),
            ],
            H,
        ),
        4.0,
    )
    qp.update(data)
    result = qp.solve(x0)
    assert result.ok
    gap_first = pred[0, 0] - result.states[1, 0]
    assert gap_first >= 4.0 - 1e-6
    assert result.max_slack > 0.0  # the far steps could not all keep d_min: slack, not failure


def test_rows_made_hard_carry_no_slack() -> None:
    """``NeighbourTerm.hard``: a row the caller makes hard is kept exactly, where the soft row
    trades d_min for cost (cheap slack, a formation pulling us into the neighbour)."""
    H = 10
    cheap = QpWeights(Q, R, WEIGHTS.P, WEIGHTS.S, 10.0, 1.0)
    x0 = np.array([0.0, 0.0, 1.0, 0.0])
    pred = np.tile([5.0, 0.0, 0.0, 0.0], (H, 1))
    normals = np.tile([-1.0, 0.0], (H, 1))
    gaps = {}
    for name, hard in (("soft", None), ("hard", np.ones(H, dtype=bool))):
        qp = DrhcQp(MODEL, cheap, QpStructure(H, 1))
        term = NeighbourTerm(pred, np.array([-3.0, 0, 0, 0]), normals, np.zeros(H), hard=hard)
        box = np.full((H, 2), 3.0)
        nbs = Neighbours.of([term], H)
        data = QpData(x0, np.tile([3.0, 0, 0, 0], (H, 1)), -box, box, nbs, 4.0)
        qp.update(data)
        result = qp.solve(x0)
        assert result.ok
        gaps[name] = pred[:, 0] - result.states[1:, 0]
        if hard is not None:
            # the same problem object, soft again: the slack's coefficients are rewritten
            nbs.hard[:] = False
            qp.update(data)
            again = qp.solve(x0)
            np.testing.assert_allclose(pred[:, 0] - again.states[1:, 0], gaps["soft"], atol=1e-6)
    assert gaps["soft"][0] >= 4.0 - 1e-6 and gaps["soft"].min() < 3.9  # slack on later steps
    assert gaps["hard"].min() >= 4.0 - 1e-6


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
        Neighbours.of(
            [
                NeighbourTerm(pred, np.zeros(4), np.tile([-1.0, 0.0], (H, 1)), np.zeros(H)),
                NeighbourTerm(pred, np.zeros(4), np.tile([1.0, 0.0], (H, 1)), np.zeros(H)),
            ],
            H,
        ),
        4.0,
    )
    qp.update(data)
    assert not qp.solve(x0).ok


def test_structure_is_validated() -> None:
    with pytest.raises(ValueError, match="horizon"):
        DrhcQp(MODEL, WEIGHTS, QpStructure(1, 0))
    with pytest.raises(ValueError, match="tail"):
        DrhcQp(MODEL, WEIGHTS, QpStructure(5, 2, (3,), 2))


def _documented_cost(qp: DrhcQp, data: QpData, z: np.ndarray) -> float:
    """The objective of the module docstring, evaluated at the decision vector ``z`` straight
    from the problem's definition (not from the assembled P and c)."""
    H, L, w = qp.H, qp.L, qp.weights
    u = np.array([z[qp.layout.u_index(t) : qp.layout.u_index(t) + 2] for t in range(H)])
    x = np.array([z[qp.layout.x_index(t) : qp.layout.x_index(t) + 4] for t in range(1, H + 1)])
    e = x - data.target
    cost = sum(e[t] @ w.Q @ e[t] for t in range(H - 1)) + e[-1] @ w.P @ e[-1]
    cost += sum(ut @ w.R @ ut for ut in u)
    for j, nb in enumerate(data.neighbours):
        slot = qp.structure.tails.index(j) if j in qp.structure.tails else None
        if slot is not None:
            v = np.array(
                [z[qp.layout.v_index(slot, q) : qp.layout.v_index(slot, q) + 2] for q in range(L)]
            )
            cost += sum(vq @ w.R @ vq for vq in v)  # the tail inputs always carry R
        if not nb.active:
            continue
        a = nb.tail_age if slot is not None and 1 <= nb.tail_age <= L else 0
        y = (
            [
                z[qp.layout.y_index(slot, q) : qp.layout.y_index(slot, q) + 4]
                for q in range(1, L + 1)
            ]
            if a
            else []
        )
        for tau in range(1, H + 1):
            # on the tail: the neighbour is its predicted tail state y_q, q = tau - H + a
            xj = y[tau - H + a - 1] if a and tau >= H - a + 1 else nb.predicted[tau - 1]
            d = x[tau - 1] - xj - nb.offset
            cost += d @ w.S @ d
        if a:
            assert nb.tail_target is not None
            ey = [y[q] - nb.tail_target[q] for q in range(a)]
            cost += sum(ey[q] @ w.Q @ ey[q] for q in range(a - 1)) + ey[-1] @ w.P @ ey[-1]
    s = z[qp.layout.isl : qp.layout.itail]
    return float(cost + w.slack_linear * s.sum() + w.slack_quadratic * (s @ s))


def _documented_rows(qp: DrhcQp, data: QpData, z: np.ndarray) -> np.ndarray:
    """``G z - h_l`` of every collision row as the docstring defines it: n^T (p_tau - pj_tau)
    - d_min - margin + slack (pj the tail state on the tail); unused rows sit _OFF below."""
    H, L = qp.H, qp.L
    out = []
    for j, nb in enumerate(data.neighbours):
        slot = qp.structure.tails.index(j) if j in qp.structure.tails else None
        a = nb.tail_age if slot is not None and nb.active and 1 <= nb.tail_age <= L else 0
        for tau in range(1, H + 1):
            p = z[qp.layout.x_index(tau) : qp.layout.x_index(tau) + 2]
            soft = tau >= 2 and (nb.hard is None or not nb.active or not nb.hard[tau - 1])
            s = z[qp.layout.slack_index(j, tau)] if soft else 0.0
            if not nb.active:
                out.append(p[0] + s - (data.x0[0] - 1e3))
                continue
            if a and tau >= H - a + 1:
                pj = z[
                    qp.layout.y_index(slot, tau - H + a) : qp.layout.y_index(slot, tau - H + a) + 2
                ]
            else:
                pj = nb.predicted[tau - 1, :2]
            n = nb.normals[tau - 1]
            out.append(n @ (p - pj) + s - data.d_min - nb.margins[tau - 1])
    return np.array(out)


@given(seed=st.integers(0, 2**32 - 1), which=st.integers(0, len(STRUCTURES) - 1))
@settings(max_examples=25, deadline=None)
def test_assembly_matches_the_documented_problem(seed: int, which: int) -> None:
    """The in-place per-step assembly (views, cached tails) against the problem's definition,
    over successive updates of one problem: neighbours switch between active and inactive and
    the tails between ages (0, 1..L, > L), so every stale value must have been overwritten."""
    rng = np.random.default_rng(seed)
    structure = STRUCTURES[which]
    qp = DrhcQp(MODEL, WEIGHTS, structure)
    for _ in range(4):
        data = random_data(rng, structure, bool(rng.integers(2)))
        nbs = data.neighbours
        for j in range(len(nbs)):
            nbs.active[j] = bool(rng.random() > 0.25)
            if rng.random() > 0.5:  # some rows made hard (no slack), in any pattern
                nbs.hard[j] = rng.random(structure.horizon) > 0.5
        qp.update(data)
        m = qp.problem()
        P, c, A, b, G = m.P, m.c, m.A, m.b, m.G
        z1, z2 = rng.normal(size=qp.layout.nz), rng.normal(size=qp.layout.nz)
        f1, f2 = (float(0.5 * z @ (P @ z) + c @ z) for z in (z1, z2))
        want = _documented_cost(qp, data, z1) - _documented_cost(qp, data, z2)
        assert f1 - f2 == pytest.approx(want, rel=1e-9, abs=1e-6)
        if structure.n_neighbours:
            assert G is not None
            got = G @ z1 - m.h_l
            np.testing.assert_allclose(got, _documented_rows(qp, data, z1), atol=1e-9)
        # dynamics: x_1 - B u_0 = A x_0, tails y_1 - B v_0 = A y_0 (zero when the tail is unused)
        H = structure.horizon
        res = A @ z1 - b
        x1 = z1[qp.layout.x_index(1) : qp.layout.x_index(1) + 4]
        u0 = z1[qp.layout.u_index(0) : qp.layout.u_index(0) + 2]
        np.testing.assert_allclose(res[:4], x1 - MODEL.B @ u0 - MODEL.A @ data.x0, atol=1e-9)
        for slot, f_ in enumerate(structure.tails):
            nb = data.neighbours[f_]
            if not nb.active:
                continue  # an unused tail keeps its last dynamics offset: no cost, no coupling
            a = nb.tail_age if 1 <= nb.tail_age <= structure.tail_length else 0
            row = 4 * H + slot * 4 * structure.tail_length
            y1 = z1[qp.layout.y_index(slot, 1) : qp.layout.y_index(slot, 1) + 4]
            v0 = z1[qp.layout.v_index(slot, 0) : qp.layout.v_index(slot, 0) + 2]
            start = MODEL.A @ nb.tail_start if a else np.zeros(4)  # type: ignore[operator]
            np.testing.assert_allclose(res[row : row + 4], y1 - MODEL.B @ v0 - start, atol=1e-9)
        lo = m.x_l[qp.layout.iu : qp.layout.ix]
        np.testing.assert_array_equal(lo, data.u_lower.ravel())


def test_neighbours_stack_and_give_back_their_records() -> None:
    rng = np.random.default_rng(5)
    structure = QpStructure(6, 3, (2,), 4)
    data = random_data(rng, structure, mu_box=False)
    nbs = data.neighbours
    assert len(nbs) == 3 and nbs.predicted.shape == (3, 6, 4) and nbs.offsets.shape == (3, 4)
    for j, nb in enumerate(nbs):
        np.testing.assert_array_equal(nb.predicted, nbs.predicted[j])
        assert np.shares_memory(nb.margins, nbs.margins)  # a view of the stack
        assert nb.active and nb.hard is not None and not nb.hard.any()
        assert (nb.tail_start is not None) == (j == 2)
    assert nbs[2].tail_age == nbs.tails[2].age
    with pytest.raises(IndexError):
        nbs[3]
    empty = Neighbours.of([], 6)
    assert len(empty) == 0 and empty.predicted.shape == (0, 6, 4)


def test_a_read_only_box_seen_before_is_not_rewritten_and_a_new_one_is() -> None:
    """The input box is written (and handed to PIQP) only when it changed: a read-only pair
    seen at the last update is in place already; any other pair is written."""
    rng = np.random.default_rng(9)
    structure = QpStructure(8, 2)
    qp = DrhcQp(MODEL, WEIGHTS, structure)
    data = random_data(rng, structure, mu_box=False)
    full = (data.u_lower.copy(), data.u_upper.copy())
    for a in full:
        a.setflags(write=False)
    shared = QpData(data.x0, data.target, full[0], full[1], data.neighbours, data.d_min)
    qp.update(shared)
    first = qp.solve(data.x0)
    qp.update(random_data(rng, structure, mu_box=True))  # a tight, writable box
    tight = qp.problem().x_l[qp.layout.iu : qp.layout.ix]
    assert (tight > -3.0).any()
    qp.update(shared)  # the read-only pair again, but not the last one seen: written
    np.testing.assert_array_equal(qp.problem().x_l[qp.layout.iu : qp.layout.ix], full[0].ravel())
    qp.update(shared)  # seen last: left in place
    np.testing.assert_array_equal(qp.problem().x_u[qp.layout.iu : qp.layout.ix], full[1].ravel())
    again = qp.solve(data.x0)
    np.testing.assert_allclose(again.inputs, first.inputs, atol=1e-6)


@given(
    seed=st.integers(0, 2**32 - 1),
    size=st.integers(0, 300),
    bad=st.sampled_from([np.nan, np.inf, -np.inf, None]),
)
@settings(max_examples=100, deadline=None)
def test_all_finite_finds_any_nan_or_inf(seed: int, size: int, bad: float | None) -> None:
    """The solver guard's one-pass check agrees with ``np.isfinite(...).all()`` on values of
    any sign and magnitude up to 1e300, wherever a NaN or infinity sits."""
    from agents.qp import all_finite

    rng = np.random.default_rng(seed)
    values = rng.normal(size=size) * 10.0 ** rng.uniform(-300, 300, size)
    if bad is not None and size:
        values[rng.integers(size)] = bad
    assert all_finite(values) == bool(np.isfinite(values).all())
