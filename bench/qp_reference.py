"""A reference solver (Clarabel) for a :class:`agents.qp_problem.QpProblem` (PIQP's form).

Clarabel's form is ``A' z + s = b'``, ``s`` in a product of cones: equality rows go to a zero
cone, every finite bound of ``G z`` and of ``z`` to a nonnegative row (``-G z + s = -h_l``,
``G z + s = h_u``, ``-z_i + s = -x_l_i``, ``z_i + s = x_u_i``). A bound counts as finite when
``|bound| < infinity`` (default ``1e9``). Each call is a cold setup and solve; ``wall_time``
measures Clarabel's setup and solve, not the stacking done here beforehand.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass

import clarabel
import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from agents.qp_problem import QpProblem

FloatArray = npt.NDArray[np.float64]

DEFAULT_INFINITY = 1e9


@dataclass(frozen=True, slots=True)
class ReferenceResult:
    status: str  # Clarabel's status name, e.g. "Solved", "AlmostSolved", "MaxIterations"
    solved: bool  # status is "Solved"
    objective: float  # 0.5 z'Pz + c'z at the returned z (NaN when not finite)
    x: FloatArray  # (n,) the primal solution
    iterations: int
    wall_time: float  # s, setup + solve measured around the Clarabel calls
    solve_time: float  # s, Clarabel's own solve time


def clarabel_form(
    problem: QpProblem, infinity: float = DEFAULT_INFINITY
) -> tuple[sp.csc_matrix, FloatArray, sp.csc_matrix, FloatArray, list[object]]:
    """``(P_upper, q, A, b, cones)`` of the equivalent Clarabel problem."""
    n = problem.n
    blocks: list[sp.spmatrix] = []
    rhs: list[FloatArray] = []
    n_eq = problem.A.shape[0]
    if n_eq:
        blocks.append(problem.A)
        rhs.append(problem.b)
    n_nonneg = 0
    if problem.G is not None and problem.G.shape[0]:
        lo = np.flatnonzero(np.abs(problem.h_l) < infinity)
        hi = np.flatnonzero(np.abs(problem.h_u) < infinity)
        blocks += [-problem.G[lo], problem.G[hi]]
        rhs += [-problem.h_l[lo], problem.h_u[hi]]
        n_nonneg += lo.size + hi.size
    eye = sp.identity(n, format="csr")
    lo = np.flatnonzero(np.abs(problem.x_l) < infinity)
    hi = np.flatnonzero(np.abs(problem.x_u) < infinity)
    blocks += [-eye[lo], eye[hi]]
    rhs += [-problem.x_l[lo], problem.x_u[hi]]
    n_nonneg += lo.size + hi.size
    A = sp.csc_matrix(sp.vstack(blocks, format="csc")) if blocks else sp.csc_matrix((0, n))
    b = np.concatenate(rhs) if rhs else np.zeros(0)
    cones: list[object] = []
    if n_eq:
        cones.append(clarabel.ZeroConeT(n_eq))
    if n_nonneg:
        cones.append(clarabel.NonnegativeConeT(n_nonneg))
    P_upper = sp.csc_matrix(sp.triu(problem.P, format="csc"))
    return P_upper, problem.c.copy(), A, b, cones


def solve_reference(
    problem: QpProblem,
    infinity: float = DEFAULT_INFINITY,
    settings: Mapping[str, float | int | bool] | None = None,
) -> ReferenceResult:
    """Solve the problem with Clarabel (default settings unless overridden, verbose off)."""
    qp = problem
    P, q, A, b, cones = clarabel_form(qp, infinity)
    st = clarabel.DefaultSettings()
    st.verbose = False
    for key, value in (settings or {}).items():
        if not hasattr(st, key):
            raise ValueError(f"unknown Clarabel setting {key!r}")
        setattr(st, key, value)
    t0 = time.perf_counter()
    solver = clarabel.DefaultSolver(P, q, A, b, cones, st)
    sol = solver.solve()
    wall = time.perf_counter() - t0
    x = np.asarray(sol.x, dtype=np.float64)
    status = str(sol.status)
    objective = qp.objective(x) if x.shape == (qp.n,) and np.all(np.isfinite(x)) else np.nan
    return ReferenceResult(
        status=status,
        solved=status == "Solved",
        objective=objective,
        x=x,
        iterations=int(sol.iterations),
        wall_time=wall,
        solve_time=float(sol.solve_time),
    )


def relative_gap(value: float, reference: float) -> float:
    """``|value - reference| / max(1, |reference|)``."""
    return abs(value - reference) / max(1.0, abs(reference))
