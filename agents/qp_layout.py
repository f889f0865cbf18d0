"""The fixed part of the controller's QP (:mod:`agents.qp`): the variable layout, the sparsity
patterns of P, A and G, the constant dynamics rows and the bounds at the setup, all decided by
a :class:`agents.qp_data.QpStructure` and the model once. Layout of ``z`` (blocks in order)::

    u_0 .. u_{H-1}          own inputs, m/s^2                     (2H)
    x_1 .. x_H              own predicted states                   (4H)
    s_{j,2} .. s_{j,H}      collision slack per neighbour, m       (N (H-1))
    per tail neighbour f:   v_0 .. v_{L-1}, y_1 .. y_L             (6L each)

Inequality rows: the collision rows (N H), then the plane rows (N S H, hard; S plane slots).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from agents.dynamics import NU, NX, DiscreteModel
from agents.qp_data import QpStructure

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
INF = np.inf


@dataclass
class _Pattern:
    """A sparse matrix assembled from entries in a fixed order: values in that order are
    scattered into the CSC data array through ``perm``."""

    rows: IntArray
    cols: IntArray
    shape: tuple[int, int]
    matrix: sp.csc_matrix = field(init=False)
    perm: IntArray = field(init=False)

    def __post_init__(self) -> None:
        ids = np.arange(1, self.rows.size + 1, dtype=np.float64)
        m = sp.csc_matrix((ids, (self.rows, self.cols)), shape=self.shape)
        if m.nnz != self.rows.size:
            raise AssertionError("duplicate entries in a QP sparsity pattern")
        m.sort_indices()
        self.perm = (m.data - 1).astype(np.int64)
        self.matrix = m

    def with_values(self, values: FloatArray) -> sp.csc_matrix:
        self.matrix.data = values[self.perm]
        return self.matrix


class _Builder:
    """Collects sparse entries with named value slots."""

    def __init__(self) -> None:
        self.rows: list[IntArray] = []
        self.cols: list[IntArray] = []
        self.count = 0

    def add(self, rows: IntArray | list[int], cols: IntArray | list[int]) -> slice:
        r = np.asarray(rows, dtype=np.int64).ravel()
        c = np.asarray(cols, dtype=np.int64).ravel()
        self.rows.append(r)
        self.cols.append(c)
        start = self.count
        self.count += r.size
        return slice(start, self.count)

    def pattern(self, shape: tuple[int, int]) -> _Pattern:
        rows = np.concatenate(self.rows) if self.rows else np.zeros(0, np.int64)
        cols = np.concatenate(self.cols) if self.cols else np.zeros(0, np.int64)
        return _Pattern(rows, cols, shape)


UPPER_4 = [(r, c) for r in range(NX) for c in range(r, NX)]
"""The (row, column) pairs of a 4x4 block's upper triangle, in P's value order."""


def upper_values(M: FloatArray) -> FloatArray:
    """The upper-triangle values of a 4x4 block, in :data:`UPPER_4` order."""
    return np.array([M[r, c] for r, c in UPPER_4])


class QpLayout:
    """Indices, patterns and constant parts of the QP of one structure."""

    def __init__(self, model: DiscreteModel, structure: QpStructure) -> None:
        H, N, L = structure.horizon, structure.n_neighbours, structure.tail_length
        if H < 2:
            raise ValueError(f"horizon must be >= 2 (got {H})")
        if structure.tails and not L >= 1:
            raise ValueError("tail neighbours need tail_length >= 1")
        if any(not 0 <= f < N for f in structure.tails):
            raise ValueError(f"tail index out of range: {structure.tails}")
        self.model, self.structure = model, structure
        self.H, self.N, self.L = H, N, L
        self.tail_slot = {f: i for i, f in enumerate(structure.tails)}
        self.iu = 0
        self.ix = 2 * H
        self.isl = 6 * H
        self.itail = self.isl + N * (H - 1)
        self.nz = self.itail + 6 * L * len(structure.tails)
        self._build_equalities()
        self._build_cost_pattern()
        self._build_collision_pattern()
        self._build_bounds()

    def u_index(self, tau: int) -> int:
        return self.iu + NU * tau

    def x_index(self, tau: int) -> int:
        """Index of x_tau, tau = 1..H."""
        return self.ix + NX * (tau - 1)

    def slack_index(self, j: int, tau: int) -> int:
        """Index of s_{j,tau}, tau = 2..H."""
        return self.isl + j * (self.H - 1) + (tau - 2)

    def v_index(self, slot: int, q: int) -> int:
        """Index of tail input v_q, q = 0..L-1, of tail slot ``slot``."""
        return self.itail + slot * 6 * self.L + NU * q

    def y_index(self, slot: int, q: int) -> int:
        """Index of tail state y_q, q = 1..L."""
        return self.itail + slot * 6 * self.L + NU * self.L + NX * (q - 1)

    def _chain_rows(
        self, b: _Builder, row0: int, first_x: int, first_u: int, n: int
    ) -> tuple[list[float], int]:
        """Rows ``x_{t+1} - A x_t - B u_t = 0`` for ``t = 0..n-1`` (x_0 is data)."""
        A, B = self.model.A, self.model.B
        vals: list[float] = []
        for t in range(n):
            r = row0 + NX * t
            xi = first_x + NX * t
            ui = first_u + NU * t
            b.add(np.arange(r, r + NX), np.arange(xi, xi + NX))
            vals += [1.0] * NX
            if t > 0:
                rr, cc = np.nonzero(A)
                b.add(r + rr, xi - NX + cc)
                vals += list(-A[rr, cc])
            rr, cc = np.nonzero(B)
            b.add(r + rr, ui + cc)
            vals += list(-B[rr, cc])
        return vals, row0 + NX * n

    def _build_equalities(self) -> None:
        b = _Builder()
        vals, row = self._chain_rows(b, 0, self.x_index(1), self.u_index(0), self.H)
        self.tail_rows: list[int] = []
        for slot in range(len(self.structure.tails)):
            self.tail_rows.append(row)
            v, row = self._chain_rows(b, row, self.y_index(slot, 1), self.v_index(slot, 0), self.L)
            vals += v
        if self.structure.terminal_rest:
            last = self.x_index(self.H)
            b.add([row, row + 1], [last + 2, last + 3])
            vals += [1.0, 1.0]
            row += 2
        self.n_eq = row
        pat = b.pattern((self.n_eq, self.nz))
        self.A_eq = pat.with_values(np.asarray(vals)).copy()

    def _build_cost_pattern(self) -> None:
        """Where P's values go: inputs, states (upper 4x4 blocks), slack, tails."""
        H, L = self.H, self.L
        b = _Builder()
        ui = np.arange(self.iu, self.iu + NU * H)
        self.p_u = b.add(ui, ui)
        xr, xc = [], []
        for tau in range(1, H + 1):
            x = self.x_index(tau)
            for r, c in UPPER_4:
                xr.append(x + r)
                xc.append(x + c)
        self.p_x = b.add(xr, xc)
        si = np.arange(self.isl, self.itail)
        self.p_s = b.add(si, si)
        self.p_tail: list[tuple[slice, slice, slice, list[tuple[int, int]]]] = []
        for slot in range(len(self.structure.tails)):
            vi = np.arange(self.v_index(slot, 0), self.v_index(slot, 0) + NU * L)
            pv = b.add(vi, vi)
            yr, yc = [], []
            for q in range(1, L + 1):
                y = self.y_index(slot, q)
                for r, c in UPPER_4:
                    yr.append(y + r)
                    yc.append(y + c)
            py = b.add(yr, yc)
            # x_tau - y_q couplings for every (tau, q) some age 1..L can produce
            pairs = [
                (tau, q)
                for q in range(1, L + 1)
                for tau in range(max(1, H - L + q), H + 1)
                if tau - q >= H - L and tau - q <= H - 1
            ]
            cr, cc = [], []
            for tau, q in pairs:
                for d in range(NX):
                    cr.append(self.x_index(tau) + d)
                    cc.append(self.y_index(slot, q) + d)
            pc = b.add(cr, cc)
            self.p_tail.append((pv, py, pc, pairs))
        self.P = b.pattern((self.nz, self.nz))

    def _build_collision_pattern(self) -> None:
        """Where G's values go: per neighbour and step its normal on our position, the
        slack's coefficient, the tails' couplings; and the executed-step rows' entries."""
        H, N, L = self.H, self.N, self.L
        b = _Builder()
        # G's values in this order: n^T on p_tau of every neighbour ((N, H, 2) values), the
        # +1 on the slack of tau = 2..H of every neighbour ((N, H-1)), then the tails' couplings:
        # each step writes the first two blocks as whole-stack views
        for j in range(N):
            rows = np.repeat(np.arange(j * H, (j + 1) * H), 2)
            cols = np.array([self.x_index(t) + d for t in range(1, H + 1) for d in range(2)])
            b.add(rows, cols)
        for j in range(N):
            srows = np.arange(j * H + 1, (j + 1) * H)
            scols = np.array([self.slack_index(j, t) for t in range(2, H + 1)])
            b.add(srows, scols)
        self.g_y: dict[int, tuple[slice, IntArray]] = {}
        for j in range(N):
            if j in self.tail_slot:
                slot = self.tail_slot[j]
                pairs = [
                    (tau, q)
                    for tau in range(1, H + 1)
                    for q in range(max(1, tau - H + 1), min(L, tau - H + L) + 1)
                ]
                yr, yc = [], []
                for tau, q in pairs:
                    for d in range(2):
                        yr.append(j * H + tau - 1)
                        yc.append(self.y_index(slot, q) + d)
                self.g_y[j] = (b.add(yr, yc), np.array(pairs, dtype=np.int64).reshape(-1, 2))
        # the plane rows (rows N H onwards): per neighbour and slot, n^T on p_tau of every step
        S = self.structure.plane_slots
        prow = np.repeat(np.arange(N * H, N * H + N * S * H), 2)
        pcol = np.tile([self.x_index(t) + d for t in range(1, H + 1) for d in range(2)], N * S)
        self.g_plane = b.add(prow, pcol)
        self.n_ineq = N * H + N * S * H
        self.G = b.pattern((max(self.n_ineq, 1) if N else 0, self.nz))
        # the executed-step rows (tau = 1 of every neighbour), checked after each solve: their
        # entries as (value slot, column, neighbour), in the column order of the CSC product
        hard_rows = np.arange(N) * H
        rows, cols = self.G.rows, self.G.cols
        slots = np.flatnonzero(np.isin(rows, hard_rows))
        slots = slots[np.lexsort((cols[slots], rows[slots]))]
        self.hard_slots = slots
        self.hard_cols = cols[slots]
        self.hard_which = rows[slots] // H  # which neighbour each entry belongs to

    def _build_bounds(self) -> None:
        """The variable bounds at the setup: velocity box, slack >= 0, tail inputs."""
        m = self.model
        self.z_lower = np.full(self.nz, -INF)
        self.z_upper = np.full(self.nz, INF)
        vel = np.array([False, False, True, True])
        xs = slice(self.ix, self.isl)
        xl = np.where(np.tile(vel, self.H), -m.v_max, -INF)
        self.z_lower[xs], self.z_upper[xs] = xl, -xl
        self.z_lower[self.isl : self.itail] = 0.0
        for slot in range(len(self.structure.tails)):
            v0 = self.v_index(slot, 0)
            self.z_lower[v0 : v0 + NU * self.L] = -m.u_max
            self.z_upper[v0 : v0 + NU * self.L] = m.u_max
            y0 = self.y_index(slot, 1)
            yl = np.where(np.tile(vel, self.L), -m.v_max, -INF)
            self.z_lower[y0 : y0 + NX * self.L], self.z_upper[y0 : y0 + NX * self.L] = yl, -yl
