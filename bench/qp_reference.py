"""A reference solver (Clarabel) for the problem ``DrhcQp.matrices()`` describes.

PIQP's problem form is::

    minimize    0.5 z'Pz + c'z
    subject to  A z = b,   h_l <= G z <= h_u,   x_l <= z <= x_u

Clarabel's is ``A' z + s = b'``, ``s`` in a product of cones. The translation:

* equality rows ``A z = b``                  -> ZeroCone rows ``A z + s = b``
* finite ``h_l``: ``G z >= h_l``             -> nonnegative rows ``-G z + s = -h_l``
* finite ``h_u``: ``G z <= h_u``             -> nonnegative rows ``G z + s = h_u``
* finite ``x_l``: ``z_i >= x_l_i``           -> nonnegative rows ``-z_i + s = -x_l_i``
* finite ``x_u``: ``z_i <= x_u_i``           -> nonnegative rows ``z_i + s = x_u_i``

A bound counts as finite when ``|bound| < infinity`` (default ``1e9``: ``DrhcQp`` marks the
collision rows it does not use at a step with ``-1e9`` because PIQP warns on infinite ones, and
such a row cannot bind). The solve is a cold setup + solve each call; ``wall_time`` measures the
``DefaultSolver`` construction (Clarabel's setup: equilibration, symbolic factorization) plus
``solve()``, not the assembly of the stacked matrices done here beforehand.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass

import clarabel
import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

FloatArray = npt.NDArray[np.float64]

DEFAULT_INFINITY = 1e9


@dataclass(frozen=True, slots=True)
class QpProblem:
    """The PIQP-form problem as typed arrays (``P`` symmetric, full or upper triangle)."""

    P: sp.csc_matrix
    c: FloatArray
    A: sp.csc_matrix
    b: FloatArray
    G: sp.csc_matrix | None
    h_l: FloatArray
    h_u: FloatArray
    x_l: FloatArray
    x_u: FloatArray

    @property
    def n(self) -> int:
        return int(self.c.shape[0])

    @classmethod
    def from_matrices(cls, m: Mapping[str, object]) -> QpProblem:
        """From the dict ``DrhcQp.matrices()`` returns (keys P, c, A, b, G, h_l, h_u, x_l,
        x_u; ``G`` may be None when there are no inequality rows)."""
        n = np.asarray(m["c"]).shape[0]
        G_raw = m.get("G")
        G = None if G_raw is None else sp.csc_matrix(G_raw)
        rows = 0 if G is None else G.shape[0]
        return cls(
            P=sp.csc_matrix(m["P"]),
            c=_vector(m["c"], n),
            A=sp.csc_matrix(m["A"]),
            b=_vector(m["b"]),
            G=G,
            h_l=_vector(m.get("h_l"), rows, -np.inf),
            h_u=_vector(m.get("h_u"), rows, np.inf),
            x_l=_vector(m.get("x_l"), n, -np.inf),
            x_u=_vector(m.get("x_u"), n, np.inf),
        )

    def objective(self, z: FloatArray) -> float:
        """``0.5 z'Pz + c'z`` with ``P`` taken as the symmetric matrix given."""
        return float(0.5 * z @ (self.P @ z) + self.c @ z)


@dataclass(frozen=True, slots=True)
class ReferenceResult:
    status: str  # Clarabel's status name, e.g. "Solved", "AlmostSolved", "MaxIterations"
    solved: bool  # status is "Solved"
    objective: float  # 0.5 z'Pz + c'z at the returned z (NaN when not finite)
    x: FloatArray  # (n,) the primal solution
    iterations: int
    wall_time: float  # s, setup + solve measured around the Clarabel calls
    solve_time: float  # s, Clarabel's own solve time


def _vector(value: object, size: int | None = None, fill: float = 0.0) -> FloatArray:
    if value is None:
        if size is None:
            raise ValueError("a required vector is missing")
        return np.full(size, fill)
    out = np.asarray(value, dtype=np.float64).ravel()
    if size is not None and out.shape[0] != size:
        raise ValueError(f"vector of length {out.shape[0]}, expected {size}")
    return out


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
    problem: QpProblem | Mapping[str, object],
    infinity: float = DEFAULT_INFINITY,
    settings: Mapping[str, float | int | bool] | None = None,
) -> ReferenceResult:
    """Solve the problem with Clarabel (default settings unless overridden, verbose off)."""
    qp = problem if isinstance(problem, QpProblem) else QpProblem.from_matrices(problem)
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
