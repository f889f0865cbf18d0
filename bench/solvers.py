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
interleaved QP by QP (rotating the order), so machine noise hits all alike. The sessions
themselves are in :mod:`bench.solver_sessions`; this module compares them and reports.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from rich.console import Console
from rich.table import Table

from bench.qp_recording import RecordedQp, Recording, describe, paper_recording
from bench.qp_reference import relative_gap, solve_reference
from bench.solver_sessions import (
    OsqpSession,
    Solve,
    make_session,
    no_gc,
)
from bench.stats import median, ms, p99

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

GAP_LIMIT = 1e-6  # relative objective gap to the reference that counts as "the same optimum"
OSQP_LADDER = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)  # eps_abs = eps_rel tried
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
    with no_gc():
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
