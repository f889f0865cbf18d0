"""The controller's QP formed from its documented formulation (``docs/qp.md``, paper eqs. 5, 11
and 19), independently of the assembly in :mod:`agents.qp`, and solved by DAQP.

No layout, pattern or matrix of the assembly is used: the decision variables are the paper's
free ones (own inputs ``u``, the slack of each soft collision row, the inputs ``v`` of each
used tail), every state is an affine function of them through the dynamics written out step by
step (``x_{t+1} = A x_t + B u_t``, ``x_0`` measured; ``y_{q+1} = A y_q + B v_q``, ``y_0`` the
stale plan's last state), and the cost and rows are summed term by term in dense numpy. The
problem is strictly convex (``R`` and the slack's quadratic weight are positive definite), which
DAQP, a dual active-set solver, needs. Units: SI (m, m/s, m/s^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np
import numpy.typing as npt

from agents.dynamics import DiscreteModel
from agents.qp_data import QpData, QpStructure, QpWeights

FloatArray = npt.NDArray[np.float64]
BIG = 1e30  # DAQP's "no bound"
EQUALITY = 5  # DAQP's sense of an equality row
DAQP_OPTIMAL, DAQP_INFEASIBLE = 1, -1  # DAQP's exit flags


@dataclass(frozen=True, slots=True)
class Affine:
    """A state as ``M @ w + k`` of the free variables ``w``: ``M`` (4, n), ``k`` (4,)."""

    M: FloatArray
    k: FloatArray


@dataclass(frozen=True, slots=True)
class DocumentedSolution:
    """DAQP's answer: ``exitflag`` (1 optimal, -1 infeasible), the documented cost at the
    solution (constants included), our inputs ``(H, 2)`` and states ``x_0..x_H`` ``(H+1, 4)``."""

    exitflag: int
    cost: float
    inputs: FloatArray
    states: FloatArray
    w: FloatArray  # (n,) the free variables


class DocumentedQp:
    """The documented problem of one step, built in dense form for ``n_free`` variables."""

    def __init__(
        self, model: DiscreteModel, weights: QpWeights, structure: QpStructure, data: QpData
    ) -> None:
        self.model, self.w, self.data = model, weights, data
        H, L = structure.horizon, structure.tail_length
        nbs = data.neighbours
        self.H = H
        # the free variables: u_0..u_{H-1}, then one slack per soft row, then each used tail's v
        self.n = 2 * H
        self.slack: dict[tuple[int, int], int] = {}
        for j in range(len(nbs)):
            hard = nbs.hard[j]
            for tau in range(2, H + 1):
                if nbs.active[j] and not hard[tau - 1]:
                    self.slack[(j, tau)] = self._allocate(1)
        self.ages: dict[int, int] = {}  # neighbour -> age a of its used tail
        self.v_first: dict[int, int] = {}
        for j in structure.tails:
            tail = nbs.tails.get(j)
            if nbs.active[j] and tail is not None and 1 <= tail.age <= L:
                self.ages[j] = tail.age
                self.v_first[j] = self._allocate(2 * tail.age)
        self.Hd = np.zeros((self.n, self.n))
        self.f = np.zeros(self.n)
        self.const = 0.0
        self.rows: list[FloatArray] = []
        self.lower: list[float] = []
        self.upper: list[float] = []
        self.sense: list[int] = []
        self.x = self._rollout(Affine(np.zeros((4, self.n)), data.x0.copy()), 0, H)
        self.y = {j: self._tail_states(j, a) for j, a in self.ages.items()}
        self._own_terms(structure.terminal_rest)
        for j in range(len(nbs)):
            if nbs.active[j]:
                self._neighbour_terms(j)

    def _allocate(self, size: int) -> int:
        first = self.n
        self.n += size
        return first

    def _rollout(self, start: Affine, first_input: int, steps: int) -> list[Affine]:
        """States 1..steps from ``start`` under the inputs at ``first_input``, 2 per step."""
        A, B = self.model.A, self.model.B
        out, state = [], start
        for t in range(steps):
            M = A @ state.M
            M[:, first_input + 2 * t : first_input + 2 * t + 2] += B
            state = Affine(M, A @ state.k)
            out.append(state)
        return out

    def _tail_states(self, j: int, a: int) -> list[Affine]:
        """y_1..y_a of neighbour ``j``'s tail, from its stale plan's last state."""
        start = self.data.neighbours.tails[j].start
        return self._rollout(Affine(np.zeros((4, self.n)), start.copy()), self.v_first[j], a)

    def _square(self, e: Affine, W: FloatArray) -> None:
        """Add ``|M w + k|_W^2`` to the cost."""
        WM = W @ e.M
        self.Hd += 2.0 * e.M.T @ WM
        self.f += 2.0 * WM.T @ e.k
        self.const += float(e.k @ W @ e.k)

    def _velocity_box(self, s: Affine) -> None:
        for axis in (2, 3):
            self._row(s.M[axis], s.k[axis], -self.model.v_max, self.model.v_max)

    def _row(self, coefficients: FloatArray, offset: float, lo: float, hi: float) -> None:
        """``lo <= coefficients @ w + offset <= hi``."""
        self.rows.append(coefficients)
        self.lower.append(lo - offset)
        self.upper.append(hi - offset)
        self.sense.append(EQUALITY if lo == hi else 0)

    def _own_terms(self, terminal_rest: bool) -> None:
        """Tracking (Q, terminal P), input cost R, velocity box, terminal rest."""
        w, target = self.w, self.data.target
        for tau, s in enumerate(self.x, start=1):
            self._square(Affine(s.M, s.k - target[tau - 1]), w.P if tau == self.H else w.Q)
            self._velocity_box(s)
        for col in range(2 * self.H):
            self.Hd[col, col] += 2.0 * w.R[col % 2, col % 2]
        if terminal_rest:
            for axis in (2, 3):
                self._row(self.x[-1].M[axis], self.x[-1].k[axis], 0.0, 0.0)

    def _neighbour_state(self, j: int, tau: int) -> Affine:
        """Neighbour ``j`` at our step ``tau``: its aligned plan, or on the tail ``y_q`` with
        ``q = tau - H + a``."""
        a = self.ages.get(j, 0)
        if a and tau >= self.H - a + 1:
            return self.y[j][tau - self.H + a - 1]
        return Affine(np.zeros((4, self.n)), self.data.neighbours.predicted[j, tau - 1])

    def _neighbour_terms(self, j: int) -> None:
        """Formation (S), collision rows (hard at tau = 1 and where asked, else with slack
        under slack_linear and slack_quadratic), and the tail's own cost and limits."""
        w, nb = self.w, self.data.neighbours[j]
        for tau in range(1, self.H + 1):
            own, other = self.x[tau - 1], self._neighbour_state(j, tau)
            self._square(Affine(own.M - other.M, own.k - other.k - nb.offset), w.S)
            n = nb.normals[tau - 1]
            coefficients = n @ (own.M[:2] - other.M[:2])
            slack = self.slack.get((j, tau))
            if slack is not None:
                coefficients[slack] += 1.0
                self.f[slack] += w.slack_linear
                self.Hd[slack, slack] += 2.0 * w.slack_quadratic
            bound = self.data.d_min + nb.margins[tau - 1]
            self._row(coefficients, float(n @ (own.k[:2] - other.k[:2])), bound, BIG)
        a = self.ages.get(j, 0)
        if not a:
            return
        assert nb.tail_target is not None
        for q, s in enumerate(self.y[j], start=1):
            self._square(Affine(s.M, s.k - nb.tail_target[q - 1]), w.P if q == a else w.Q)
            self._velocity_box(s)
        v0 = self.v_first[j]
        for col in range(v0, v0 + 2 * a):
            self.Hd[col, col] += 2.0 * w.R[(col - v0) % 2, (col - v0) % 2]

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Simple bounds of the free variables: the input box, slack >= 0, tail inputs."""
        lo, hi = np.full(self.n, -BIG), np.full(self.n, BIG)
        lo[: 2 * self.H] = self.data.u_lower.ravel()
        hi[: 2 * self.H] = self.data.u_upper.ravel()
        for col in self.slack.values():
            lo[col] = 0.0
        for j, v0 in self.v_first.items():
            lo[v0 : v0 + 2 * self.ages[j]] = -self.model.u_max
            hi[v0 : v0 + 2 * self.ages[j]] = self.model.u_max
        return lo, hi

    def _dense(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The general rows ``(m, n)`` and their bounds."""
        A = np.array(self.rows) if self.rows else np.zeros((0, self.n))
        return A, np.array(self.lower), np.array(self.upper)

    def cost(self, w: FloatArray) -> float:
        """The documented cost (constants included) at the free variables ``w``."""
        return float(0.5 * w @ self.Hd @ w + self.f @ w + self.const)

    def violation(self, w: FloatArray) -> float:
        """The largest amount by which ``w`` breaks a bound or a row (0 when feasible)."""
        lo, hi = self.bounds()
        A, row_lo, row_hi = self._dense()
        rows = A @ w
        gaps = [lo - w, w - hi, row_lo - rows, rows - row_hi, np.zeros(1)]
        return float(max(g.max() for g in gaps))

    def solve(self) -> DocumentedSolution:
        """Solve with DAQP (default tolerances: primal 1e-6, an active-set solution is exact
        on its active set to rounding)."""
        lo, hi = self.bounds()
        A, row_lo, row_hi = self._dense()
        sense = np.concatenate([np.zeros(self.n), self.sense]).astype(np.int32)
        w, _, exitflag, _ = daqp.solve(
            self.Hd, self.f, A, np.concatenate([hi, row_hi]), np.concatenate([lo, row_lo]), sense
        )
        w = np.asarray(w, dtype=np.float64)
        return DocumentedSolution(
            int(exitflag), self.cost(w), w[: 2 * self.H].reshape(self.H, 2), self.states(w), w
        )

    def states(self, w: FloatArray) -> FloatArray:
        """Our states ``x_0..x_H`` ``(H+1, 4)`` under the free variables ``w``."""
        return np.vstack([self.data.x0] + [s.M @ w + s.k for s in self.x])

    def free_variables(
        self, inputs: FloatArray, slack: dict[tuple[int, int], float], tails: dict[int, FloatArray]
    ) -> FloatArray:
        """``w`` from our inputs ``(H, 2)``, the slack of each soft row ``(j, tau)`` and each
        used tail's inputs ``(a, 2)`` (another solver's answer, to evaluate it here)."""
        w = np.zeros(self.n)
        w[: 2 * self.H] = inputs.ravel()
        for key, col in self.slack.items():
            w[col] = slack[key]
        for j, v0 in self.v_first.items():
            w[v0 : v0 + 2 * self.ages[j]] = tails[j].ravel()
        return w
