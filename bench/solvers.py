"""Solver comparison on recorded closed-loop QP sequences: PIQP, OSQP, Clarabel, DAQP.

``python -m bench.solvers [--quick]`` records ``scenarios/paper_triangle.toml`` flown with
Algorithm 2 (:mod:`bench.qp_recording`: 120 steps, 3 vehicles; H = 20 and a horizon-50 variant, the quick
mode H = 20 only) and solves every recorded sequence (one ``DrhcQp`` instance's QPs of one problem kind, in
solve order, so the sparsity pattern is fixed) with:

* **PIQP** sparse, as ``DrhcQp`` does: ``setup`` with the first QP, then ``update`` of the
  vectors (and of ``P``'s values when they changed) and ``solve``; ``DrhcQp``'s settings
  (``max_iter`` as the controller's, the default tolerances).
* **OSQP** the same way (``setup`` once, ``update`` of ``q, l, u`` and the matrix values, its
  own warm start from the previous solution), ``eps_abs = eps_rel = eps`` with ``eps`` the
  loosest of :data:`OSQP_LADDER` at which every QP of the (kind, horizon) group solves and its
  objective is within :data:`GAP_LIMIT` (relative) of the reference; no polishing.
* **Clarabel** with its default settings, a fresh solver per QP (no warm start): construction
  (its setup) plus ``solve``.
* **DAQP** on the condensed problem (:class:`Condenser`): the dynamics equalities are
  eliminated (the states are an affine function of the inputs, slacks and tail inputs), leaving a
  dense strictly convex QP in the free variables with simple bounds and general rows (collision
  rows and the velocity boxes of the predicted states). A ``daqp.Model`` is set up with the first
  QP; every later QP is an ``update`` of ``f``, ``A`` and the bounds (``H`` when ``P`` changed),
  without ``sense``, so DAQP starts from the previous solve's active set (its warm start).

The reference is Clarabel at tight tolerances (:data:`REFERENCE_SETTINGS`, through
``bench.qp_reference.solve_reference``), not timed. Times are wall clock (``perf_counter``)
around the solver calls only: ``setup``/``update``/``solve`` for the warm solvers (the first QP
of a sequence includes the setup), construction and ``solve`` for Clarabel, and for DAQP also the
per-step condensing (the products that map this step's vectors and collision rows to the
free variables), which is part of what a condensed solver costs per step. Assembling the
recorded matrices on a fixed pattern is done before the timed loop. The solvers run
interleaved QP by QP (rotating the order), so machine noise hits all alike.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Protocol

import clarabel
import daqp
import numpy as np
import numpy.typing as npt
import osqp
import piqp
import scipy.sparse as sp
from rich.console import Console
from rich.table import Table

from agents.qp import MAX_ITERATIONS, piqp_solver
from agents.qp_problem import QpProblem
from bench.qp_recording import RecordedQp, Recording, describe, paper_recording
from bench.qp_reference import clarabel_form, relative_gap, solve_reference
from bench.stats import median, ms, p99

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

GAP_LIMIT = 1e-6  # relative objective gap to the reference that counts as "the same optimum"
OSQP_LADDER = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)  # eps_abs = eps_rel tried
OSQP_MAX_ITER = 50000
PIQP_MAX_ITER = MAX_ITERATIONS  # as agents.qp.DrhcQp
REFERENCE_SETTINGS: Mapping[str, float | int | bool] = {
    "tol_gap_abs": 1e-11,
    "tol_gap_rel": 1e-11,
    "tol_feas": 1e-11,
    "tol_ktratio": 1e-9,
    "max_iter": 400,
}
SOLVERS = ("PIQP", "OSQP", "Clarabel", "DAQP")
KINDS = ("P1", "P3")
FULL_HORIZONS = (20, 50)
QUICK_HORIZONS = (20,)


# ------------------------------------------------------------------------------ results
@dataclass(frozen=True, slots=True)
class Solve:
    """One solve of one QP by one solver."""

    ok: bool  # the solver reported success and the solution is finite
    objective: float  # 0.5 z'Pz + c'z at the returned z (NaN when not finite)
    iterations: int
    time_s: float  # s, wall time of the timed solver calls
    violation: float  # max constraint violation of z (m, m/s or m/s^2, the rows' units)


@dataclass
class SolverResult:
    """One solver on one (problem kind, horizon) group of recorded sequences."""

    solver: str
    kind: str  # "P1" or "P3"
    horizon: int  # H, steps
    setting: str  # what was tuned (OSQP's eps) or "default"
    sequences: int
    times_s: list[float] = field(default_factory=list)  # s, per QP (failed ones included)
    iterations: list[int] = field(default_factory=list)
    gaps: list[float] = field(default_factory=list)  # relative objective gaps, solved QPs
    violations: list[float] = field(default_factory=list)  # solved QPs
    failed: int = 0
    eps: float | None = None  # OSQP's eps_abs = eps_rel

    @property
    def count(self) -> int:
        return len(self.times_s)

    @property
    def median_s(self) -> float:
        return median(self.times_s)

    @property
    def p99_s(self) -> float:
        return p99(self.times_s)

    @property
    def max_s(self) -> float:
        return max(self.times_s, default=float("nan"))

    @property
    def median_iterations(self) -> float:
        return median([float(i) for i in self.iterations])

    @property
    def max_gap(self) -> float:
        return max(self.gaps, default=float("nan"))

    @property
    def max_violation(self) -> float:
        return max(self.violations, default=float("nan"))

    def add(self, s: Solve, reference: float) -> None:
        self.times_s.append(s.time_s)
        self.iterations.append(s.iterations)
        if s.ok and np.isfinite(s.objective):
            self.gaps.append(relative_gap(s.objective, reference))
            self.violations.append(s.violation)
        else:
            self.failed += 1


def violation(problem: QpProblem, z: FloatArray) -> float:
    """Max violation of ``A z = b``, ``h_l <= G z <= h_u`` and ``x_l <= z <= x_u`` (0 when all
    hold; infinite bounds never count); NaN for a non-finite ``z``."""
    if not np.all(np.isfinite(z)):
        return float("nan")
    parts = [np.abs(problem.A @ z - problem.b)]
    if problem.G is not None:
        gz = problem.G @ z
        parts += [problem.h_l - gz, gz - problem.h_u]
    parts += [problem.x_l - z, z - problem.x_u]
    worst = max(float(np.max(p, initial=0.0)) for p in parts)
    return max(worst, 0.0)


def _solve_result(problem: QpProblem, ok: bool, z: FloatArray, iters: int, t: float) -> Solve:
    finite = z.shape == (problem.n,) and bool(np.all(np.isfinite(z)))
    return Solve(
        ok=ok and finite,
        objective=problem.objective(z) if finite else float("nan"),
        iterations=iters,
        time_s=t,
        violation=violation(problem, z) if finite else float("nan"),
    )


# ------------------------------------------------------------------------------ patterns
class FixedPattern:
    """The union sparsity pattern of same-shape sparse matrices, so that each of them can be
    given as a value array on one fixed CSC pattern (explicit zeros kept): what an update-only
    solver needs. ``DrhcQp`` keeps such a pattern itself; ``DrhcQp.problem()`` may drop
    entries that are zero at a step, hence the union."""

    def __init__(self, matrices: Sequence[sp.spmatrix]) -> None:
        if not matrices:
            raise ValueError("no matrices")
        self.shape: tuple[int, int] = (int(matrices[0].shape[0]), int(matrices[0].shape[1]))
        keys = [self._keys(m) for m in matrices]
        self.keys = np.unique(np.concatenate(keys))
        rows = self.keys % max(self.shape[0], 1)
        cols = self.keys // max(self.shape[0], 1)
        indptr = np.zeros(self.shape[1] + 1, dtype=np.int64)
        np.add.at(indptr, cols + 1, 1)
        self.indptr = np.cumsum(indptr)
        self.indices = rows.astype(np.int64)

    def _keys(self, m: sp.spmatrix) -> IntArray:
        if m.shape != self.shape:
            raise ValueError(f"shape {m.shape}, expected {self.shape}")
        coo = sp.coo_matrix(m)
        coo.sum_duplicates()
        keys: IntArray = coo.col.astype(np.int64) * self.shape[0] + coo.row.astype(np.int64)
        return keys

    def values(self, m: sp.spmatrix) -> FloatArray:
        """``m``'s entries in the pattern's order (zeros where ``m`` has none)."""
        coo = sp.coo_matrix(m)
        coo.sum_duplicates()
        keys = coo.col.astype(np.int64) * self.shape[0] + coo.row
        pos = np.searchsorted(self.keys, keys)
        if pos.size and (pos.max() >= self.keys.size or np.any(self.keys[pos] != keys)):
            raise ValueError("an entry outside the fixed pattern")
        out = np.zeros(self.keys.size)
        out[pos] = coo.data
        return out

    def matrix(self, values: FloatArray) -> sp.csc_matrix:
        """A CSC matrix with the pattern and ``values`` (explicit zeros kept)."""
        return sp.csc_matrix(
            (values.copy(), self.indices.copy(), self.indptr.copy()), shape=self.shape
        )


def _changed(values: Sequence[FloatArray]) -> list[bool]:
    """Per QP: do its values differ from the previous QP's (the first: True)."""
    return [i == 0 or not np.array_equal(v, values[i - 1]) for i, v in enumerate(values)]


def _g_or_empty(p: QpProblem) -> sp.csc_matrix:
    return p.G if p.G is not None else sp.csc_matrix((0, p.n))


@contextmanager
def _no_gc() -> Iterator[None]:
    """No garbage collection inside (a collection inside a timed call is noise)."""
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


# ------------------------------------------------------------------------------ sessions
class Session(Protocol):
    """A solver working through one recorded sequence: ``solve(i)`` solves QP ``i``; the
    calls must come in order ``0, 1, ...`` for the warm solvers."""

    def solve(self, i: int) -> Solve: ...


class PiqpSession:
    """PIQP sparse: ``setup`` with QP 0, ``update`` + ``solve`` for the others (warm)."""

    def __init__(self, seq: Sequence[RecordedQp], max_iter: int = PIQP_MAX_ITER) -> None:
        self.problems = [q.problem for q in seq]
        p_up = [sp.triu(p.P, format="csc") for p in self.problems]
        self._pp = FixedPattern(p_up)
        self._gp = FixedPattern([_g_or_empty(p) for p in self.problems])
        self._ap = FixedPattern([p.A for p in self.problems])
        pv = [self._pp.values(m) for m in p_up]
        av = [self._ap.values(p.A) for p in self.problems]
        self._p_changed = _changed(pv)
        self._a_changed = _changed(av)
        self._P = [self._pp.matrix(v) for v in pv]
        self._A = [self._ap.matrix(v) for v in av]
        self._G = [self._gp.matrix(self._gp.values(_g_or_empty(p))) for p in self.problems]
        self.solver = piqp_solver(max_iter)

    def solve(self, i: int) -> Solve:
        p = self.problems[i]
        has_g = p.G is not None
        t0 = time.perf_counter()
        if i == 0:
            self.solver.setup(
                self._P[0],
                p.c,
                self._A[0],
                p.b,
                self._G[0] if has_g else None,
                p.h_l if has_g else None,
                p.h_u if has_g else None,
                p.x_l,
                p.x_u,
            )
        else:
            self.solver.update(
                P=self._P[i] if self._p_changed[i] else None,
                c=p.c,
                A=self._A[i] if self._a_changed[i] else None,
                b=p.b,
                G=self._G[i] if has_g else None,
                h_l=p.h_l if has_g else None,
                h_u=p.h_u if has_g else None,
                x_l=p.x_l,
                x_u=p.x_u,
            )
        status = self.solver.solve()
        t = time.perf_counter() - t0
        res = self.solver.result
        z = np.array(res.x, dtype=np.float64)
        return _solve_result(p, status == piqp.PIQP_SOLVED, z, int(res.info.iter), t)


class OsqpSession:
    """OSQP: ``setup`` with QP 0, then ``update(q, l, u, Px, Ax)`` + ``solve``, warm started
    from the previous solution (OSQP's ``warm_starting``). Rows: the equalities (``l = u``),
    the collision rows, and one identity row per variable with a finite bound."""

    def __init__(self, seq: Sequence[RecordedQp], eps: float) -> None:
        self.eps = eps
        self.problems = [q.problem for q in seq]
        n = self.problems[0].n
        bounded = np.zeros(n, dtype=bool)
        for p in self.problems:
            bounded |= np.isfinite(p.x_l) | np.isfinite(p.x_u)
        idx = np.flatnonzero(bounded)
        eye = sp.identity(n, format="csr")[idx]
        stacked = [
            sp.csc_matrix(sp.vstack([p.A, _g_or_empty(p), eye], format="csc"))
            for p in self.problems
        ]
        p_up = [sp.triu(p.P, format="csc") for p in self.problems]
        self._pp = FixedPattern(p_up)
        self._cp = FixedPattern(stacked)
        self._pv = [self._pp.values(m) for m in p_up]
        self._cv = [self._cp.values(m) for m in stacked]
        self._p_changed = _changed(self._pv)
        self._c_changed = _changed(self._cv)
        self._l = [np.concatenate([p.b, p.h_l, p.x_l[idx]]) for p in self.problems]
        self._u = [np.concatenate([p.b, p.h_u, p.x_u[idx]]) for p in self.problems]
        self._P0 = self._pp.matrix(self._pv[0])
        self._C0 = self._cp.matrix(self._cv[0])
        self.solver = osqp.OSQP()

    def solve(self, i: int) -> Solve:
        p = self.problems[i]
        t0 = time.perf_counter()
        if i == 0:
            self.solver.setup(
                self._P0,
                p.c,
                self._C0,
                self._l[0],
                self._u[0],
                eps_abs=self.eps,
                eps_rel=self.eps,
                max_iter=OSQP_MAX_ITER,
                polishing=False,
                warm_starting=True,
                adaptive_rho_interval=25,  # iteration-based (the default is time-based)
                verbose=False,
            )
        else:
            kw: dict[str, FloatArray] = {"q": p.c, "l": self._l[i], "u": self._u[i]}
            if self._p_changed[i]:
                kw["Px"] = self._pv[i]
            if self._c_changed[i]:
                kw["Ax"] = self._cv[i]
            self.solver.update(**kw)
        res = self.solver.solve(raise_error=False)
        t = time.perf_counter() - t0
        z = np.array(res.x, dtype=np.float64)
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        return _solve_result(p, ok, z, int(res.info.iter), t)


class ClarabelSession:
    """Clarabel, default settings, a fresh solver per QP (it has no warm start)."""

    def __init__(self, seq: Sequence[RecordedQp]) -> None:
        self.problems = [q.problem for q in seq]
        self._forms = [clarabel_form(p) for p in self.problems]
        self._settings = clarabel.DefaultSettings()
        self._settings.verbose = False

    def solve(self, i: int) -> Solve:
        P, q, A, b, cones = self._forms[i]
        t0 = time.perf_counter()
        solver = clarabel.DefaultSolver(P, q, A, b, cones, self._settings)
        sol = solver.solve()
        t = time.perf_counter() - t0
        z = np.asarray(sol.x, dtype=np.float64)
        ok = str(sol.status) == "Solved"
        return _solve_result(self.problems[i], ok, z, int(sol.iterations), t)


@dataclass(frozen=True, slots=True)
class CondensedQp:
    """A condensed QP: ``min 0.5 w'Hw + f'w`` s.t. ``lower <= (w; C w) <= upper`` in DAQP's
    layout (the first ``w.size`` entries of the bounds are simple bounds on ``w``)."""

    H: FloatArray  # (nf, nf)
    f: FloatArray  # (nf,)
    C: FloatArray  # (m, nf) general rows: collision rows, then bounded states
    lower: FloatArray  # (nf + m,)
    upper: FloatArray  # (nf + m,)
    shift: FloatArray  # (nz,) z = T w + shift


class Condenser:
    """Eliminates the dynamics equalities of a ``DrhcQp`` problem.

    With the decision vector split into free variables ``w`` (inputs, slacks, tail inputs) and
    states ``d`` (``states``: ``A[:, d]`` square and invertible, block lower bidiagonal for the
    ZOH chains), ``A z = b`` gives ``d = M w + A_d^{-1} b`` with ``M = -A_d^{-1} A_w``, i.e.
    ``z = T w + t``. The QP in ``w``: ``H = T'PT``, ``f = T'(P t + c)``, the collision rows
    ``G T w`` within ``h - G t``, the state bounds as general rows ``M_i w`` within
    ``x_{l,u} - t``, the bounds on ``w`` as simple bounds. Equality rows after the dynamics
    (the terminal rest rows) become general rows with equal bounds. ``T``, ``M`` and
    ``A_d^{-1}`` depend only on the (constant) dynamics and are computed once per sequence."""

    def __init__(self, problem: QpProblem, states: IntArray) -> None:
        n = problem.n
        self.n = n
        self.dep = np.asarray(states, dtype=np.int64)
        mask = np.ones(n, dtype=bool)
        mask[self.dep] = False
        self.free = np.flatnonzero(mask)
        A_all = sp.csc_matrix(problem.A)
        if A_all.shape[0] < self.dep.size:
            raise ValueError("every state variable needs its dynamics row")
        self._A = A_all.copy()
        self.n_dyn = self.dep.size  # the dynamics rows come first, one per state variable
        A = sp.csc_matrix(A_all[: self.n_dyn])
        self._A_extra = np.asarray(A_all[self.n_dyn :].toarray())
        A_d = A[:, self.dep].toarray()
        self.A_d_inv = np.linalg.inv(A_d)
        self.M = -self.A_d_inv @ A[:, self.free].toarray()
        self.T = np.zeros((n, self.free.size))
        self.T[self.free, np.arange(self.free.size)] = 1.0
        self.T[self.dep] = self.M
        bounded = np.isfinite(problem.x_l[self.dep]) | np.isfinite(problem.x_u[self.dep])
        self.bounded = np.flatnonzero(bounded)
        self.M_b = self.M[self.bounded]
        self.dep_b = self.dep[self.bounded]  # indices into z of the bounded states
        self._H: FloatArray | None = None
        self._PT: FloatArray | None = None

    def same_dynamics(self, problem: QpProblem) -> bool:
        d = sp.csc_matrix(problem.A) - self._A
        return bool(d.nnz == 0 or np.max(np.abs(d.data)) == 0.0)

    def hessian(self, P: sp.spmatrix) -> FloatArray:
        """``T'PT`` (dense, symmetric); also keeps ``PT`` for :meth:`condense`."""
        PT = np.asarray(P @ self.T)
        H = np.asarray(self.T.T @ PT, dtype=np.float64)
        self._PT, self._H = PT, 0.5 * (H + H.T)
        return self._H

    def shift(self, b: FloatArray) -> FloatArray:
        t = np.zeros(self.n)
        t[self.dep] = self.A_d_inv @ b[: self.n_dyn]
        return t

    def condense(self, problem: QpProblem, new_hessian: bool = True) -> CondensedQp:
        """The condensed form of ``problem`` (same dynamics as at construction); the Hessian
        is recomputed only when ``new_hessian`` or none was computed yet."""
        if new_hessian or self._H is None or self._PT is None:
            self.hessian(problem.P)
        assert self._H is not None and self._PT is not None
        t = self.shift(problem.b)
        f = self._PT.T @ t + self.T.T @ problem.c
        dep_t = t[self.dep_b]
        lo = [problem.x_l[self.free]]
        hi = [problem.x_u[self.free]]
        rows = []
        if problem.G is not None and problem.G.shape[0]:
            G = problem.G
            rows.append(np.asarray(G @ self.T))  # = G_w + G_d M
            gt = G @ t
            lo.append(problem.h_l - gt)
            hi.append(problem.h_u - gt)
        rows.append(self.M_b)
        lo.append(problem.x_l[self.dep_b] - dep_t)
        hi.append(problem.x_u[self.dep_b] - dep_t)
        if self._A_extra.shape[0]:
            rows.append(self._A_extra @ self.T)
            rhs = np.asarray(problem.b[self.n_dyn :]) - self._A_extra @ t
            lo.append(rhs)
            hi.append(rhs)
        return CondensedQp(
            H=self._H,
            f=f,
            C=np.ascontiguousarray(np.vstack(rows)),
            lower=np.concatenate(lo),
            upper=np.concatenate(hi),
            shift=t,
        )

    def expand(self, w: FloatArray, shift: FloatArray) -> FloatArray:
        """The full decision vector ``z = T w + t`` of a condensed solution ``w``."""
        return np.asarray(self.T @ w + shift)


class DaqpSession:
    """DAQP on the condensed problem: a ``daqp.Model`` set up with QP 0; later QPs update
    ``f``, ``A`` (and ``H`` when ``P`` changed) and the bounds without ``sense``, so DAQP
    starts from the previous active set. The per-step condensing is timed with the solver."""

    def __init__(self, seq: Sequence[RecordedQp]) -> None:
        self.problems = [q.problem for q in seq]
        self.condenser = Condenser(self.problems[0], seq[0].states)
        if not all(self.condenser.same_dynamics(p) for p in self.problems):
            raise ValueError("the dynamics change within the sequence: cannot condense once")
        pp = FixedPattern([p.P for p in self.problems])
        self._p_changed = _changed([pp.values(p.P) for p in self.problems])
        self.model = daqp.Model()

    def solve(self, i: int) -> Solve:
        p = self.problems[i]
        t0 = time.perf_counter()
        cq = self.condenser.condense(p, new_hessian=self._p_changed[i])
        if i == 0:
            self.model.setup(cq.H, cq.f, cq.C, cq.upper, cq.lower)
        else:
            self.model.update(
                H=cq.H if self._p_changed[i] else None,
                f=cq.f,
                A=cq.C,
                bupper=cq.upper,
                blower=cq.lower,
            )
        w, _fval, exitflag, info = self.model.solve()
        t = time.perf_counter() - t0
        z = self.condenser.expand(np.asarray(w, dtype=np.float64), cq.shift)
        return _solve_result(p, int(exitflag) == 1, z, int(info["iterations"]), t)


def make_session(solver: str, seq: Sequence[RecordedQp], eps: float | None = None) -> Session:
    """A session of ``solver`` (one of :data:`SOLVERS`) on ``seq``; OSQP needs ``eps``."""
    if solver == "PIQP":
        return PiqpSession(seq)
    if solver == "OSQP":
        if eps is None:
            raise ValueError("OSQP needs eps")
        return OsqpSession(seq, eps)
    if solver == "Clarabel":
        return ClarabelSession(seq)
    if solver == "DAQP":
        return DaqpSession(seq)
    raise ValueError(f"unknown solver {solver!r}")


# ------------------------------------------------------------------------------ the bench
def references(seqs: Sequence[Sequence[RecordedQp]]) -> list[list[float]]:
    """The reference objective of every QP (Clarabel, :data:`REFERENCE_SETTINGS`); raises
    when the reference does not solve one (then nothing can be compared)."""
    out = []
    for seq in seqs:
        objs = []
        for q in seq:
            r = solve_reference(q.problem, settings=REFERENCE_SETTINGS)
            if not r.solved:
                raise RuntimeError(f"reference {r.status} on vehicle {q.vehicle} step {q.step}")
            objs.append(r.objective)
        out.append(objs)
    return out


def _osqp_passes(
    seqs: Sequence[Sequence[RecordedQp]],
    refs: Sequence[Sequence[float]],
    eps: float,
    limit: float | None,
) -> bool:
    """Does OSQP at ``eps`` solve every QP (and, unless ``limit`` is None, within ``limit`` of
    the reference)? Stops at the first QP that does not."""
    for seq, ref in zip(seqs, refs, strict=True):
        session = OsqpSession(seq, eps)
        for i in range(len(seq)):
            s = session.solve(i)
            if not s.ok or (limit is not None and relative_gap(s.objective, ref[i]) > limit):
                return False
    return True


def osqp_tolerance(
    seqs: Sequence[Sequence[RecordedQp]],
    refs: Sequence[Sequence[float]],
    ladder: Sequence[float] = OSQP_LADDER,
    limit: float = GAP_LIMIT,
) -> tuple[float, bool]:
    """The loosest ``eps`` of ``ladder`` (tried loose to tight) at which OSQP solves every QP
    of ``seqs`` within ``limit`` of the reference: ``(eps, True)``. When none does: the
    tightest ``eps`` at which it at least solves every QP (else the tightest), ``(eps,
    False)``."""
    for eps in ladder:
        if _osqp_passes(seqs, refs, eps, limit):
            return eps, True
    for eps in reversed(ladder):
        if _osqp_passes(seqs, refs, eps, None):
            return eps, False
    return ladder[-1], False


def bench_group(
    kind: str, horizon: int, seqs: Sequence[Sequence[RecordedQp]], solvers: Sequence[str] = SOLVERS
) -> list[SolverResult]:
    """All ``solvers`` on the sequences of one (kind, horizon) group, interleaved QP by QP."""
    refs = references(seqs)
    eps, reached = osqp_tolerance(seqs, refs) if "OSQP" in solvers else (None, True)
    results = {name: SolverResult(name, kind, horizon, "default", len(seqs)) for name in solvers}
    if "OSQP" in results:
        r = results["OSQP"]
        r.eps = eps
        r.setting = f"eps {eps:.0e}" + ("" if reached else f" ({GAP_LIMIT:.0e} not reached)")
    with _no_gc():
        for seq, ref in zip(seqs, refs, strict=True):
            sessions = {name: make_session(name, seq, eps) for name in solvers}
            for i in range(len(seq)):
                rot = i % len(solvers)
                for name in (*solvers[rot:], *solvers[:rot]):
                    results[name].add(sessions[name].solve(i), ref[i])
    return [results[name] for name in solvers]


def recordings(quick: bool) -> list[Recording]:
    """The recorded runs the bench uses (the scenario's 120 steps): H = 20 and 50; quick: H =
    20 only."""
    return [paper_recording(horizon=h) for h in (QUICK_HORIZONS if quick else FULL_HORIZONS)]


def run_solver_bench(
    quick: bool, recorded: Sequence[Recording] | None = None
) -> list[SolverResult]:
    """Record the runs (unless given) and bench every solver on every (kind, horizon) group."""
    recs = list(recorded) if recorded is not None else recordings(quick)
    out: list[SolverResult] = []
    for rec in recs:
        for kind in KINDS:
            seqs = list(rec.sequences(kind).values())
            if seqs:
                out += bench_group(kind, rec.horizon, seqs)
    return out


COLUMNS = (
    "problem",
    "H",
    "solver",
    "QPs\n(seqs)",
    "setting",
    "median\nms",
    "p99\nms",
    "max\nms",
    "median\niter",
    "max obj.\ngap",
    "max\nviol.",
    "failed",
)


def _e(x: float) -> str:
    return f"{x:.1e}" if np.isfinite(x) else "n/a"


def solver_table(results: Sequence[SolverResult]) -> Table:
    """The comparison as a rich Table, one row per (kind, horizon, solver)."""
    table = Table(
        title="2. Solver comparison on recorded closed-loop QPs (paper_triangle, Algorithm 2): "
        "time of the solver calls per QP (warm: setup on the first QP of a sequence, update + "
        "solve after; Clarabel: fresh; DAQP: incl. the per-step condensing); gap |f - f_ref| / "
        "max(1, |f_ref|) to Clarabel at 1e-11",
        title_justify="left",
    )
    for i, name in enumerate(COLUMNS):
        table.add_column(name, justify="left" if i < 3 else "right")
    previous: tuple[str, int] | None = None
    for r in results:
        group = (r.kind, r.horizon)
        if previous is not None and group != previous:
            table.add_section()
        previous = group
        table.add_row(
            "Problem 1" if r.kind == "P1" else "Problem 3",
            str(r.horizon),
            r.solver,
            f"{r.count} ({r.sequences})",
            r.setting,
            ms(r.median_s),
            ms(r.p99_s),
            ms(r.max_s),
            f"{r.median_iterations:.0f}" if np.isfinite(r.median_iterations) else "n/a",
            _e(r.max_gap),
            _e(r.max_violation),
            str(r.failed),
        )
    return table


def verdict_lines(results: Sequence[SolverResult]) -> list[str]:
    """Per group: each solver's median time relative to PIQP's, the fastest one that matched
    the reference within :data:`GAP_LIMIT` with no failure."""
    lines = []
    groups: dict[tuple[str, int], list[SolverResult]] = {}
    for r in results:
        groups.setdefault((r.kind, r.horizon), []).append(r)
    for (kind, h), rs in groups.items():
        base = next((r for r in rs if r.solver == "PIQP"), None)
        if base is None or not np.isfinite(base.median_s):
            continue
        good = [r for r in rs if r.failed == 0 and r.max_gap <= GAP_LIMIT]
        best = min(good, key=lambda r: r.median_s, default=None)
        ratios = ", ".join(f"{r.solver} {r.median_s / base.median_s:.2f}x" for r in rs)
        lines.append(
            f"{kind} H={h}: median time relative to PIQP: {ratios}; fastest at the reference "
            f"(gap <= {GAP_LIMIT:.0e}, no failure): {best.solver if best else 'none'}"
        )
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.solvers", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="H=20 only (< 30 s)")
    args = parser.parse_args(argv)
    console = Console(width=None if sys.stdout.isatty() else 180)
    t0 = time.perf_counter()
    recs = recordings(args.quick)
    for rec in recs:
        console.print(f"recorded: {describe(rec)} ({rec.wall_s:.1f} s)")
    results = run_solver_bench(args.quick, recs)
    console.print(solver_table(results))
    for line in verdict_lines(results):
        console.print(f"  {line}")
    console.print(f"solver bench wall time: {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
