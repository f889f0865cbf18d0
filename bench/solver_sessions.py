"""The solver sessions of :mod:`bench.solvers` (PIQP, OSQP, Clarabel, DAQP on the condensed
problem), each set up on one recorded QP sequence and timed per solve, and the checks of one
solve; how each solver is driven: the docstring of :mod:`bench.solvers`."""

from __future__ import annotations

import gc
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Protocol

import clarabel
import daqp
import numpy as np
import numpy.typing as npt
import osqp
import piqp
import scipy.sparse as sp

from agents.qp import MAX_ITERATIONS, piqp_solver
from agents.qp_problem import QpProblem
from bench.qp_recording import RecordedQp
from bench.qp_reference import clarabel_form

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

PIQP_MAX_ITER = MAX_ITERATIONS  # as agents.qp.DrhcQp
OSQP_MAX_ITER = 50000


@dataclass(frozen=True, slots=True)
class Solve:
    """One solve of one QP by one solver."""

    ok: bool  # the solver reported success and the solution is finite
    objective: float  # 0.5 z'Pz + c'z at the returned z (NaN when not finite)
    iterations: int
    time_s: float  # s, wall time of the timed solver calls
    violation: float  # max constraint violation of z (m, m/s or m/s^2, the rows' units)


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
def no_gc() -> Iterator[None]:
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
