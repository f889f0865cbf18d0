"""The one QP builder for Problems 1 and 3 of the paper (eqs. 5, 11, 19), solved by PIQP.

:class:`DrhcQp` writes one step's values into a problem of fixed structure
(:mod:`agents.qp_layout`), solves it and accepts a result only when it is solved, finite and
keeps its hard rows. The formulation, objective and constraints: ``docs/qp.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import piqp
import scipy.sparse as sp

from agents.dynamics import NU, NX, DiscreteModel
from agents.qp_data import (
    FaultKind,
    QpData,
    QpResult,
    QpStructure,
    QpWeights,
)
from agents.qp_layout import QpLayout, upper_values
from agents.qp_problem import QpProblem

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
INF = np.inf
MAX_ITERATIONS = 100  # PIQP iterations per solve (a failsafe QP of the certificate test needs 65)
_OFF = 1e3  # m: how far below its row value an unused collision row's bound sits. Finite
# because PIQP warns about rows infinite on both sides; moderate because a huge slack hurts its
# interior-point scaling (at 1e9 it hits max_iter).


@dataclass(frozen=True, slots=True)
class _TailViews:
    """Where a tail neighbour's per-step values live: its y-coupling values ``(pairs, 2)`` in
    G, its dynamics right-hand side ``(4,)`` in b and the linear cost ``(L, 4)`` of y in c."""

    gy: FloatArray
    b: FloatArray
    cy: FloatArray


class DrhcQp:
    """One PIQP problem of fixed structure, updated and solved once per control step."""

    def __init__(
        self,
        model: DiscreteModel,
        weights: QpWeights,
        structure: QpStructure,
        max_iter: int = MAX_ITERATIONS,
    ) -> None:
        layout = self.layout = QpLayout(model, structure)
        H, N, L = layout.H, layout.N, layout.L
        self.model, self.weights, self.structure = model, weights, structure
        self._S2 = 2.0 * np.diag(weights.S)  # (4,) the formation weight's diagonal, doubled
        self._m2Q, self._m2P = -2.0 * weights.Q, -2.0 * weights.P  # tracking: c = -2 Q xt
        self.H, self.N, self.L = H, N, L

        # ---- the per-step values, written in place (patterns and views fixed from here on)
        self.b_eq = np.zeros(layout.n_eq)
        self._p_values = np.zeros(layout.P.rows.size)
        self.c = np.zeros(layout.nz)  # written in place by update(); the slack part is constant
        self.c[layout.isl : layout.itail] = weights.slack_linear
        self._g_values = np.zeros(layout.G.rows.size)
        self._g_p = self._g_values[: N * H * 2].reshape(N, H, 2)  # n^T on p_tau
        self._g_slack = self._g_values[N * H * 2 : N * (3 * H - 1)].reshape(N, H - 1)
        self._g_slack[:] = 1.0  # the slack's coefficients, tau >= 2 (0: a hard row)
        self.h_l = np.full(layout.n_ineq, -INF)
        self.h_u = np.full(layout.n_ineq, INF)
        self.x_l, self.x_u = layout.z_lower.copy(), layout.z_upper.copy()
        self._unit_normal = np.array([1.0, 0.0])  # the normal of an unused row: +x
        # per tail slot and plan age a (1..L): the y-coupling entries a tail of that age uses
        self._tail_hits: dict[tuple[int, int], tuple[IntArray, IntArray]] = {}
        self._build_views()

        self.solver = piqp_solver(max_iter)
        self._p_signature: tuple[object, ...] | None = None
        self._checked_p: FloatArray | None = None  # the P values last checked and handed over
        self._is_setup = False
        self._box: tuple[FloatArray | None, FloatArray | None] = (None, None)  # last written
        self.last_update_s = 0.0  # s, wall time of the last PIQP update (or setup) call
        self.last_solve_s = 0.0  # s, wall time of the last PIQP solve call

    def _cost_values(self, data: QpData) -> tuple[FloatArray, tuple[object, ...]]:
        """P values for this step's ages and active neighbours (cached by that signature)."""
        w = self.weights
        H = self.H
        nbs = data.neighbours
        active = tuple(nbs.active.tolist())
        ages = tuple(
            tail.age if active[f] and (tail := nbs.tails.get(f)) is not None else 0
            for f in self.structure.tails
        )
        signature = (active, ages)
        if signature == self._p_signature:
            return self._p_values, signature
        v = np.zeros_like(self._p_values)
        v[self.layout.p_u] = np.tile(2.0 * np.diag(w.R), H)
        n_active = sum(active)
        run = upper_values(2.0 * (w.Q + n_active * w.S))
        term = upper_values(2.0 * (w.P + n_active * w.S))
        v[self.layout.p_x] = np.concatenate([np.tile(run, H - 1), term])
        v[self.layout.p_s] = 2.0 * w.slack_quadratic
        S2 = 2.0 * np.diag(w.S)
        for slot, _f in enumerate(self.structure.tails):
            pv, py, pc, pairs = self.layout.p_tail[slot]
            v[pv] = np.tile(2.0 * np.diag(w.R), self.L)
            a = ages[slot] if 1 <= ages[slot] <= self.L else 0
            blocks = []
            for q in range(1, self.L + 1):
                M = np.zeros((NX, NX))
                if q < a:
                    M += 2.0 * w.Q
                elif q == a:
                    M += 2.0 * w.P
                if q <= a:
                    M += 2.0 * w.S
                blocks.append(upper_values(M))
            v[py] = np.concatenate(blocks)
            cv = np.zeros((len(pairs), NX))
            for i, (tau, q) in enumerate(pairs):
                if a and q <= a and tau == H - a + q:
                    cv[i] = -S2
            v[pc] = cv.ravel()
        self._p_values = v
        return v, signature

    # ------------------------------------------------------------------ per-step views
    def _build_views(self) -> None:
        """Views into the problem's arrays that each step writes, per block (the arrays are
        allocated once and only ever written in place)."""
        H, L = self.H, self.L
        self._cx = self.c[self.layout.ix : self.layout.isl].reshape(
            H, NX
        )  # linear cost of x_1..x_H
        self._cx_run, self._cx_end = self._cx[:-1], self._cx[-1]
        self._b_x0 = self.b_eq[:NX]  # the first dynamics rows: A x_0
        self._u_lo = self.x_l[self.layout.iu : self.layout.ix]  # the input box, flat
        self._u_hi = self.x_u[self.layout.iu : self.layout.ix]
        self._u_lower = self._u_lo.reshape(H, NU)
        self._u_upper = self._u_hi.reshape(H, NU)
        N, S = self.N, self.structure.plane_slots
        self._h_l_rows = self.h_l[: N * H].reshape(N, H)  # the rows' lower bounds, per neighbour
        self._h_l_planes = self.h_l[N * H :].reshape(N, S, H)  # the plane rows' lower bounds
        self._g_planes = self._g_values[self.layout.g_plane].reshape(N, S, H, 2)
        self._tails: dict[int, _TailViews] = {}
        for j, (gy, _pairs) in self.layout.g_y.items():
            slot = self.layout.tail_slot[j]
            row, y0 = self.layout.tail_rows[slot], self.layout.y_index(slot, 1)
            self._tails[j] = _TailViews(
                gy=self._g_values[gy].reshape(-1, 2),
                b=self.b_eq[row : row + NX],
                cy=self.c[y0 : y0 + NX * L].reshape(L, NX),
            )

    # ------------------------------------------------------------------ per step
    def _tail_hit(self, j: int, a: int) -> tuple[IntArray, IntArray]:
        """For tail neighbour ``j`` at age ``a``: which of its y-coupling pairs are used (row
        positions in its ``(pairs, 2)`` value block) and the normal row (``tau - 1``) of each."""
        key = (j, a)
        hit = self._tail_hits.get(key)
        if hit is None:
            pairs = self.layout.g_y[j][1]
            taus, qs = pairs[:, 0], pairs[:, 1]
            used = np.flatnonzero((taus >= self.H - a + 1) & (qs == taus - self.H + a))
            hit = self._tail_hits[key] = (used, taus[used] - 1)
        return hit

    def update(self, data: QpData) -> None:
        """Write this step's values into the problem (no pattern change, no rebuild): every
        vector is written in place into the arrays PIQP was set up with, then PIQP's own
        ``update`` (or, the first time, ``setup``) gets them; the rows' upper bounds (+inf)
        only at the setup, they never change."""
        H = self.H
        nbs = data.neighbours
        if len(nbs) != self.N or nbs.predicted.shape[1:] != (H, NX):
            raise ValueError(
                f"expected {self.N} neighbours over {H} steps, got {nbs.predicted.shape[:2]}"
            )
        _require_finite(data)
        np.matmul(self.model.A, data.x0, out=self._b_x0)
        # the input box: a read-only pair seen at the last update is already in place (the
        # controller's shared full box of every Problem 1 step)
        box = (data.u_lower, data.u_upper)
        box_changed = not (
            box[0] is self._box[0]
            and box[1] is self._box[1]
            and not box[0].flags.writeable
            and not box[1].flags.writeable
        )
        if box_changed:
            self._u_lo[:] = data.u_lower.ravel()
            self._u_hi[:] = data.u_upper.ravel()
            self._box = box

        # linear cost: tracking, written straight into c (x block viewed as (H, 4))
        np.matmul(data.target[:-1], self._m2Q, out=self._cx_run)  # (Q, P symmetric)
        np.matmul(self._m2P, data.target[-1], out=self._cx_end)
        if self.N:
            self._write_rows(data)
        p_values, signature = self._cost_values(data)
        g, c, b_eq, h_l = self._g_values, self.c, self.b_eq, self.h_l
        G = self.layout.G.with_values(g) if self.N else None
        self._check_solver_input(p_values, g)
        t0 = time.perf_counter()
        if not self._is_setup:
            P = self.layout.P.with_values(p_values)
            self.solver.setup(
                P,
                c,
                self.layout.A_eq,
                b_eq,
                G,
                h_l if self.N else None,
                self.h_u if self.N else None,
                self.x_l,
                self.x_u,
            )
            self._is_setup = True
        else:
            P = self.layout.P.with_values(p_values) if signature != self._p_signature else None
            self.solver.update(
                P=P,
                c=c,
                b=b_eq,
                G=G,
                h_l=h_l if self.N else None,
                x_l=self.x_l if box_changed else None,
                x_u=self.x_u if box_changed else None,
            )
        self.last_update_s = time.perf_counter() - t0
        self._p_signature = signature
        self._checked_p = p_values

    def _write_rows(self, data: QpData) -> None:
        """The neighbours' part of one step: collision rows (normals into G, bounds into h_l,
        which rows are hard), the formation cost in c, and the tails (their dynamics offset
        in b, their cost in c, their coupling into G)."""
        H, w, A = self.H, self.weights, self.model.A
        nbs, d_min, S2, cx = data.neighbours, data.d_min, self._S2, self._cx
        h_l, active = self._h_l_rows, nbs.active
        np.logical_not(nbs.hard[:, 1:], out=self._g_slack, casting="unsafe")  # 0: hard, 1: soft
        self._g_p[:] = nbs.normals
        # n^T (p_tau - pj_tau) >= d_min + margin: h_l = n^T pj_tau + d_min + margin
        np.einsum("nhk,nhk->nh", nbs.normals, nbs.predicted[:, :, :2], out=h_l)
        h_l += nbs.margins
        h_l += d_min
        if active.all():
            cx -= S2 * (nbs.predicted.sum(axis=0) + nbs.offsets.sum(axis=0))
        else:
            on, off = active, ~active
            cx -= S2 * (nbs.predicted[on].sum(axis=0) + nbs.offsets[on].sum(axis=0))
            self._g_p[off] = self._unit_normal
            self._g_slack[off] = 1.0
            h_l[off] = data.x0[0] - _OFF
        if self.structure.plane_slots:
            self._write_planes(data)
        for j, views in self._tails.items():
            views.gy[:] = 0.0
            tail = nbs.tails.get(j)
            if not active[j]:  # no coupling, no tail cost (its dynamics row is kept)
                views.cy[:] = 0.0
                continue
            a = tail.age if tail is not None and 1 <= tail.age <= self.L else 0
            if tail is None or not a:
                views.b[:] = 0.0
                views.cy[:] = 0.0
                continue
            normals, pred, offset = nbs.normals[j], nbs.predicted[j], nbs.offsets[j]
            views.b[:] = A @ tail.start
            used, normal_rows = self._tail_hit(j, a)
            views.gy[used] = -normals[normal_rows]
            first = H - a  # 0-based index of our first step on the tail (tau = H - a + 1)
            h_l[j, first:] = d_min + nbs.margins[j, first:]
            # formation against the tail: undo the constant part, add the coupling
            cx[first:] += S2 * pred[first:]
            cy = views.cy
            cy[a:] = 0.0
            tt = tail.target
            np.multiply(tt[: a - 1] @ w.Q, -2.0, out=cy[: a - 1])
            np.multiply(w.P @ tt[a - 1], -2.0, out=cy[a - 1])
            cy[:a] += S2 * offset

    def _write_planes(self, data: QpData) -> None:
        """The plane rows (hard): normals into G, bounds into h_l; an inactive slot gets the
        unit normal and a bound far below (it asks nothing)."""
        planes, g, h = data.planes, self._g_planes, self._h_l_planes
        g[:] = self._unit_normal
        h[:] = data.x0[0] - _OFF
        if planes is None:
            return
        on = planes.active
        g[on] = planes.normals[on]
        h[on] = planes.bounds[on]

    def _check_solver_input(self, p_values: FloatArray, g_values: FloatArray) -> None:
        """The assertion in front of the solver: every value PIQP is about to receive is finite
        (bounds may be infinite, never NaN). Raises ValueError, also under ``python -O``.

        What changes per step is checked every time: c, b, the G values, the collision rows'
        lower bounds (always finite: a row value, or an unused row's offset) and the input box
        (finite, as :func:`_require_finite` demands of the data); ``P`` whenever its values are
        new (a new signature); ``A`` and the constant bounds (states, slack, tails, the rows'
        infinite upper bounds) at the setup, after which they are never written."""
        finite = [self.c, self.b_eq, g_values, self.h_l, self._u_lower, self._u_upper]
        if p_values is not self._checked_p:
            finite.append(p_values)
        if not self._is_setup:
            finite.append(self.layout.A_eq.data)
            bounds = np.concatenate((self.h_u, self.x_l, self.x_u))
            if np.isnan(bounds).any():
                raise ValueError("non-finite value in front of the solver: refusing to call PIQP")
        if not all_finite(np.concatenate(finite, axis=None)):
            raise ValueError("non-finite value in front of the solver: refusing to call PIQP")

    def solve(self, x0: FloatArray, fault: FaultKind | None = None) -> QpResult:
        """Solve the problem as last updated. ``ok`` only for a solved, finite solution that
        respects the hard constraints (executed-step collision rows, input box). ``fault``
        injects a failure into this solve (tests); OVERRUN is the caller's business (it owns
        the clock and the budget), here it changes nothing."""
        t0 = time.perf_counter()
        if fault == FaultKind.MAX_ITER:
            limit = self.solver.settings.max_iter
            self.solver.settings.max_iter = 1
            try:
                status = self.solver.solve()
            finally:
                self.solver.settings.max_iter = limit
        else:
            status = self.solver.solve()
        self.last_solve_s = time.perf_counter() - t0
        if fault == FaultKind.STATUS:
            status = piqp.PIQP_PRIMAL_INFEASIBLE
        res = self.solver.result
        info = res.info
        z = res.x  # a read-only view of the solver's solution: copied below where kept
        if fault == FaultKind.NAN:
            z = z.copy()
            z[:: max(1, z.size // 7)] = np.nan
        H = self.H
        u = z[self.layout.iu : self.layout.ix]
        inputs = u.reshape(H, NU).copy()
        states = np.concatenate((x0[None, :], z[self.layout.ix : self.layout.isl].reshape(H, NX)))
        slack = z[self.layout.isl : self.layout.itail]
        finite = all_finite(z)
        solved = status == piqp.PIQP_SOLVED
        ok = solved and finite
        name = "solved" if solved else str(status).rsplit(".", 1)[-1].lower()
        if solved and not finite:
            name = "non_finite_solution"
        if ok:
            tol = 1e-4
            if np.minimum(u - self._u_lo, self._u_hi - u).min() < -tol:
                ok, name = False, "input_box_violated"
            elif self.N and (self._executed_rows(z) < self._h_l_rows[:, 0] - tol).any():
                ok, name = False, "collision_row_violated"
        return QpResult(
            ok=ok,
            status=name,
            inputs=inputs,
            states=states,
            objective=float(info.primal_obj),
            iterations=int(info.iter),
            solve_time=float(info.solve_time + info.update_time),
            max_slack=float(slack.max())
            if slack.size and (finite or np.isfinite(slack).all())
            else 0.0,
        )

    def _executed_rows(self, z: FloatArray) -> FloatArray:
        """``G z`` of every neighbour's executed-step row (tau = 1), (N,): its normal on our
        position at step 1, plus the coupling to a tail that starts there (age ``H``)."""
        if not self.layout.g_y:
            return np.asarray(self._g_p[:, 0, :] @ z[self.layout.ix : self.layout.ix + 2])
        products = self._g_values[self.layout.hard_slots] * z[self.layout.hard_cols]
        return np.asarray(
            np.bincount(self.layout.hard_which, weights=products, minlength=self.N),
            dtype=np.float64,
        )

    def problem(self) -> QpProblem:
        """The problem as last updated, as typed copies (``P`` full symmetric)."""
        P = self.layout.P.with_values(self._p_values).copy()
        return QpProblem(
            P=sp.csc_matrix(P + sp.triu(P, k=1).T),
            c=self.c.copy(),
            A=self.layout.A_eq.copy(),
            b=self.b_eq.copy(),
            G=self.layout.G.with_values(self._g_values).copy() if self.N else None,
            h_l=self.h_l.copy(),
            h_u=self.h_u.copy(),
            x_l=self.x_l.copy(),
            x_u=self.x_u.copy(),
        )

    def time_solve(self, data: QpData) -> tuple[QpResult, float]:
        """Update and solve; returns the result and the wall time (s) of both."""
        t0 = time.perf_counter()
        self.update(data)
        result = self.solve(data.x0)
        return result, time.perf_counter() - t0


def all_finite(values: FloatArray) -> bool:
    """True when no value is NaN or infinite: one pass, a sum (NaN and +-inf propagate into
    it; a sum of finite values overflows only near 1e308, which is no usable value either)."""
    return math.isfinite(np.add.reduce(values, axis=None))


def piqp_solver(max_iter: int = MAX_ITERATIONS) -> piqp.SparseSolver:
    """A PIQP sparse solver with the settings every QP here is solved with (the controller's
    and the benchmarks' replays alike)."""
    solver = piqp.SparseSolver()
    s = solver.settings
    s.verbose = False
    s.max_iter = max_iter
    s.compute_timings = True
    # the equilibration computed at the setup serves every later step: same pattern, values
    # of the same scale (unit normals, bounded boxes); recomputing it on each update cost
    # 0.03-0.05 ms, a third of a horizon-20 solve, for no change in the iterations
    s.preconditioner_reuse_on_update = True
    return solver


def _require_finite(data: QpData) -> None:
    """No non-finite value may reach the solver: fail loudly instead (one check over all the
    step's arrays, flattened together; an inactive neighbour's data is not used)."""
    nbs = data.neighbours
    arrays = [data.x0, data.target, data.u_lower, data.u_upper]
    if len(nbs):
        on = nbs.active
        if on.all():
            arrays += (nbs.predicted, nbs.offsets, nbs.normals, nbs.margins)
        else:
            arrays += (nbs.predicted[on], nbs.offsets[on], nbs.normals[on], nbs.margins[on])
        for j, tail in nbs.tails.items():
            if on[j]:
                arrays += (tail.start, tail.target)
    if not all_finite(np.concatenate(arrays, axis=None)) or not math.isfinite(data.d_min):
        raise ValueError("non-finite QP data: refusing to hand it to the solver")
