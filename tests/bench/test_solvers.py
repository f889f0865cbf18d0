"""The solver comparison: the recording of a real run, every solver reaching the reference on a
few recorded QPs, the exactness of DAQP's condensing. Never a timing (the machine is shared)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # ``bench`` is not an installed package; run from anywhere
    sys.path.insert(0, str(ROOT))

from agents.controller import Controller  # noqa: E402
from agents.qp import DrhcQp  # noqa: E402
from agents.vehicle import VehicleNode  # noqa: E402
from bench import solver_sessions as sessions  # noqa: E402
from bench import solvers as bs  # noqa: E402
from bench.qp_recording import RecordedQp, Recording, paper_recording  # noqa: E402
from bench.qp_reference import relative_gap, solve_reference  # noqa: E402

STEPS = 20  # the fault is at 1 s (step 10), detected 0.2 s later: P3 from step 12
FEW = 5  # QPs per sequence the accuracy tests solve
ORIGINALS = (VehicleNode.control, Controller.step, DrhcQp.solve)

# relative objective gap to the reference each solver must reach on the few QPs
TOLERANCE = {"PIQP": 1e-6, "OSQP": 1e-6, "Clarabel": 1e-6, "DAQP": 1e-8}
OSQP_EPS = 1e-7  # eps_abs = eps_rel for the OSQP accuracy test


@pytest.fixture(scope="module")
def recording() -> Recording:
    return paper_recording(steps=STEPS)


def _first(recording: Recording, kind: str) -> list[RecordedQp]:
    """The first sequence of ``kind`` with the most tail neighbours (the largest QP)."""
    seqs = list(recording.sequences(kind).values())
    return max(seqs, key=lambda s: len(s[0].structure.tails))


def test_recording_has_p1_and_p3_with_consistent_shapes(recording: Recording) -> None:
    assert recording.steps == STEPS and recording.horizon == 20
    assert recording.count("P1") > 0 and recording.count("P3") > 0
    assert recording.count("FS") == 0
    # every vehicle solves exactly one QP per step
    seen = sorted((q.vehicle, q.step) for q in recording.qps)
    assert seen == sorted((v, k) for v in (1, 2, 3) for k in range(STEPS))
    for (_vehicle, _seq, kind), seq in recording.sequences().items():
        n = seq[0].problem.n
        for q in seq:
            p = q.problem
            assert q.kind == kind and bool(q.structure.tails) == (kind == "P3")
            assert p.P.shape == (n, n) and p.c.shape == (n,)
            # the dynamics rows, one per state, then the two terminal rest rows if asked
            rows = q.states.size + (2 if q.structure.terminal_rest else 0)
            assert p.A.shape == (rows, n) and p.b.shape == (rows,)
            assert p.G is not None and p.G.shape == (p.h_l.size, n) == (p.h_u.size, n)
            assert p.x_l.shape == p.x_u.shape == (n,)
            assert abs(p.P - p.P.T).max() == 0.0  # full symmetric
            A_d = p.A[: q.states.size, q.states].toarray()
            assert np.linalg.matrix_rank(A_d) == q.states.size  # the states are determined
            assert q.run_status == "solved"


def test_recording_restores_the_wrapped_methods_and_is_frozen(recording: Recording) -> None:
    assert (VehicleNode.control, Controller.step, DrhcQp.solve) == ORIGINALS
    with pytest.raises(dataclasses.FrozenInstanceError):
        recording.qps[0].step = 3  # type: ignore[misc]
    assert isinstance(recording.qps[0].problem.P, sp.csc_matrix)


def test_piqp_replay_reproduces_the_run(recording: Recording) -> None:
    """The same update sequence as in the run: PIQP takes the same iterations, same optimum."""
    for seq in recording.sequences().values():
        session = sessions.PiqpSession(seq)
        for i, q in enumerate(seq):
            s = session.solve(i)
            assert s.ok and s.iterations == q.run_iterations
            assert relative_gap(s.objective, q.run_objective) < 1e-9


@pytest.mark.parametrize("solver", bs.SOLVERS)
@pytest.mark.parametrize("kind", ["P1", "P3"])
def test_each_solver_reaches_the_reference(recording: Recording, solver: str, kind: str) -> None:
    seq = _first(recording, kind)[:FEW]
    session = sessions.make_session(solver, seq, OSQP_EPS)
    for i, q in enumerate(seq):
        ref = solve_reference(q.problem, settings=bs.REFERENCE_SETTINGS)
        assert ref.solved
        s = session.solve(i)
        assert s.ok, f"{solver} failed on step {q.step}"
        assert relative_gap(s.objective, ref.objective) <= TOLERANCE[solver]
        assert s.violation < 1e-4


@pytest.mark.parametrize("kind", ["P1", "P3"])
def test_condensing_is_exact(recording: Recording, kind: str) -> None:
    seq = _first(recording, kind)[:FEW]
    condenser = sessions.Condenser(seq[0].problem, seq[0].states)
    rng = np.random.default_rng(0)
    for q in seq:
        p = q.problem
        cq = condenser.condense(p)
        # any free vector expands to a z on the dynamics (the rows after them, the terminal
        # rest, are general rows of the condensed QP), and the objectives differ by a constant
        n_dyn = condenser.n_dyn
        consts: list[float] = []
        for _ in range(2):
            w = rng.normal(size=cq.f.size)
            z = condenser.expand(w, cq.shift)
            assert np.max(np.abs(p.A[:n_dyn] @ z - p.b[:n_dyn])) < 1e-8
            consts.append(p.objective(z) - float(0.5 * w @ cq.H @ w + cq.f @ w))
        assert abs(consts[0] - consts[1]) <= 1e-7 * max(1.0, abs(consts[0]))
        # the condensed solution expanded back satisfies the original equalities
        ds = sessions.DaqpSession([q])
        s = ds.solve(0)
        assert s.ok
        w, *_ = ds.model.solve()
        z = condenser.expand(np.asarray(w), cq.shift)
        assert np.max(np.abs(p.A @ z - p.b)) < 1e-8
        assert sessions.violation(p, z) < 1e-6


def test_osqp_tolerance_ladder(recording: Recording) -> None:
    seqs = [_first(recording, "P1")[:FEW]]
    refs = bs.references(seqs)
    eps, reached = bs.osqp_tolerance(seqs, refs, ladder=(1e-2, 1e-5, 1e-8), limit=1e-4)
    assert reached and eps in (1e-2, 1e-5, 1e-8)
    eps, reached = bs.osqp_tolerance(seqs, refs, ladder=(1e-2,), limit=1e-14)
    assert not reached and eps == 1e-2


def test_bench_table_on_the_short_recording(recording: Recording) -> None:
    results = bs.run_solver_bench(True, [recording])
    assert [(r.kind, r.solver) for r in results] == [
        (k, s) for k in ("P1", "P3") for s in bs.SOLVERS
    ]
    for r in results:
        assert r.count == recording.count(r.kind) and r.failed == 0
        assert r.max_gap <= bs.GAP_LIMIT
    table = bs.solver_table(results)
    assert table.row_count == len(results) and len(table.columns) == len(bs.COLUMNS)
    assert len(bs.verdict_lines(results)) == 2
