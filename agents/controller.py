"""The DRHC controller of one vehicle: Algorithm 1 (Problem 1) and Algorithm 2 (Problem 3).

Pure apart from the PIQP solve: it takes the measured state (m, m/s), the neighbour plans held
and the fault detector's verdict, and returns the input (m/s^2) to apply and the plan to
publish; time enters as the step index ``k``. Each step: the latched failsafe, else Problem 1
or 3 (eqs. 5, 11, 19), the fallback when a solve is refused, the failsafe QP when that plan has
run out. The row rules are :mod:`agents.row_rules`, the per-neighbour terms
:mod:`agents.neighbour_terms`, the agreed separating planes (an option)
:mod:`agents.plane_terms`. What a step does and why: ``docs/controller.md``. One class of
~360 lines: the step's branches share the controller's state and are read together.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from agents.algorithm import Algorithm
from agents.controller_data import ControllerConfig, Decision, HeldPlan, Problem, Situation
from agents.dynamics import NX, DiscreteModel, braking_input
from agents.neighbour_terms import NeighbourTerms
from agents.plan_memory import PlanMemory
from agents.plane_terms import PlaneTerms
from agents.plans import braking_rollout
from agents.qp import DrhcQp, all_finite
from agents.qp_data import FaultKind, Neighbours, QpData, QpResult, QpStructure
from agents.row_rules import (
    ROW_EPS,
    can_end_at_rest,
    harden_rows,
    rated_mask,
    rated_neighbours,
    relax_unreachable_rows,
    row_caps,
)
from agents.tube import Tube

__all__ = ["Controller", "ControllerConfig", "Decision", "HeldPlan", "Problem", "Situation"]

FloatArray = npt.NDArray[np.float64]


@dataclass
class Controller:
    """One vehicle's controller: call :meth:`step` once per control step."""

    config: ControllerConfig
    clock: Callable[[], float] = time.perf_counter  # s; measures solve times only
    _qps: dict[QpStructure, DrhcQp] = field(default_factory=dict, init=False)
    _failsafe_qp: DrhcQp | None = field(default=None, init=False)
    _tube: Tube = field(init=False)
    _memory: PlanMemory = field(init=False)  # our previous plans
    _neighbour_terms: NeighbourTerms = field(init=False)
    _rest: FloatArray | None = field(default=None, init=False)  # failsafe target position
    failsafe_latched: bool = field(default=False, init=False)
    qp_failures: int = field(default=0, init=False)  # solves refused (any QP)
    last_qp: DrhcQp | None = field(default=None, init=False)  # the QP solved last (diagnostics)
    last_result: QpResult | None = field(default=None, init=False)  # and what it returned
    _solver_s: float = field(default=0.0, init=False)  # s in PIQP's solve calls this step
    _solver_update_s: float = field(default=0.0, init=False)  # s in PIQP's update calls
    _by_tails: dict[tuple[tuple[int, ...], bool], DrhcQp] = field(default_factory=dict, init=False)
    _everyone: frozenset[int] = field(init=False)
    _planes: PlaneTerms | None = field(default=None, init=False)  # the option, or None

    def __post_init__(self) -> None:
        c = self.config
        self._tube = Tube(c.model, c.horizon, np.full(2, c.mu))
        self._everyone = frozenset(c.neighbours)
        self._memory = PlanMemory(c.model, c.horizon, c.mu)
        self._neighbour_terms = NeighbourTerms(c, self._tube, self._memory.prediction)
        if c.planes is not None and c.algorithm == Algorithm.RECONFIGURABLE:
            self._planes = PlaneTerms(c, ROW_EPS)

    def step(self, x: FloatArray, s: Situation) -> Decision:
        """Decide step ``s.k`` from the measured state ``x`` (4,): the input to apply over
        ``[t_k, t_k+1)`` and the plan to publish."""
        c = self.config
        t0 = self.clock()
        self._solver_s = self._solver_update_s = 0.0
        H, model = c.horizon, c.model
        ages = {j: s.k - p.step for j, p in s.plans.items() if p is not None}
        if c.algorithm == Algorithm.PAPER:
            return self._paper_step(x, s, t0, ages)
        reconfigurable = c.algorithm == Algorithm.RECONFIGURABLE
        everyone_lost = bool(c.neighbours) and s.lost >= self._everyone
        if self._planes is not None:  # our next QP's feasible point: the shifted previous plan
            m = self._memory
            self._planes.begin_step(s, m.shifted_previous(x, s.k) if m.inputs is not None else None)

        if self.failsafe_latched and not (everyone_lost or s.lost or s.faulty or s.own_fault):
            self.release_failsafe()  # the detector is normal again: its hysteresis has decided
        if everyone_lost or (reconfigurable and s.lost):
            if not self.failsafe_latched:
                self._rest = None  # a new failsafe run: anchor its rest point here
            self.failsafe_latched = True
        if self.failsafe_latched:
            if everyone_lost or not reconfigurable:
                states, inputs = braking_rollout(model, x, H)
                return self._commit(
                    s.k, states, inputs, Problem.FAILSAFE, "braking", t0, 0, False, ages, 0.0
                )
            return self._failsafe(x, s, t0, ages, None)
        return self._normal_step(x, s, t0, ages)

    def _normal_step(
        self, x: FloatArray, s: Situation, t0: float, ages: dict[int, int]
    ) -> Decision:
        """Problem 1 or 3 (Algorithm 1 or 2), the fallback when the solve is refused, and the
        failsafe QP (not latched) once the last solved plan has run out."""
        c = self.config
        model = c.model
        reconfigurable = c.algorithm == Algorithm.RECONFIGURABLE
        reconfigure = reconfigurable and bool(s.faulty or s.lost or s.own_fault)
        tube_set = (s.faulty | s.lost) if reconfigure else frozenset()
        tails = tuple(i for i, j in enumerate(c.neighbours) if j in tube_set) if reconfigure else ()
        rate_limited = reconfigurable and self._memory.inputs is not None
        nbs = self._terms(x, s, tube_set, tails, rated_neighbours(c, s, tube_set, rate_limited))
        planes = self._planes.rows(s, tube_set, nbs) if self._planes is not None else None
        u_lo, u_hi = self._memory.rate_box(s.k, rate_limited)
        d_min = c.d_min + ROW_EPS if reconfigurable else c.d_min  # Problem 1 as the paper's
        retreat = reconfigure and relax_unreachable_rows(
            model,
            x,
            u_lo[0],
            u_hi[0],
            nbs,
            [i for i, j in enumerate(c.neighbours) if j in tube_set],
            d_min,
        )
        previous = self._memory.shifted_previous(x, s.k) if rate_limited else None
        certified = previous is None or harden_rows(
            c, previous, nbs, d_min, rated_mask(c, s), row_caps(c, s, tube_set)
        )
        qp = self._qp(tails, certified and can_end_at_rest(c, x, previous))
        result = self._solve(qp, QpData(x, s.target, u_lo, u_hi, nbs, d_min, planes), s.k)
        if result.ok:
            return self._commit(
                s.k,
                result.states,
                result.inputs,
                Problem.P3 if reconfigure else Problem.P1,
                "solved:retreat" if retreat else "solved",
                t0,
                result.iterations,
                rate_limited,
                ages,
                result.max_slack,
            )
        self.qp_failures += 1
        fallback = self._memory.fallback(x, s.k)
        if fallback is not None:
            states, inputs, kept = fallback
            if kept > 0:
                return self._commit(
                    s.k,
                    states,
                    inputs,
                    Problem.FALLBACK,
                    result.status,
                    t0,
                    result.iterations,
                    rate_limited,
                    ages,
                    0.0,
                    degraded=True,
                    rejected=result,
                )
        # the last solved plan has run out (or there never was one): the failsafe, not latched
        return self._failsafe(x, s, t0, ages, result)

    def _paper_step(self, x: FloatArray, s: Situation, t0: float, ages: dict[int, int]) -> Decision:
        """Algorithm 2 exactly as the paper writes it: Problem 1, or Problem 3 for a vehicle
        involved in a fault (its own, or a neighbour in ``V_F``; a lost neighbour is a faulty
        one): the constant ``d mu`` tube around the faulty neighbours only, their tails, and
        19f for this vehicle. No tube for healthy neighbours, no hardened rows, no retreat, no
        failsafe, no reach boxes; a failed solve follows the shifted plan, then brakes."""
        c = self.config
        H, model = c.horizon, c.model
        tube_set = s.faulty | s.lost
        reconfigure = bool(tube_set or s.own_fault)
        tails = tuple(i for i, j in enumerate(c.neighbours) if j in tube_set) if reconfigure else ()
        rate_limited = reconfigure and self._memory.inputs is not None
        nbs = self._terms(x, s, tube_set, tails, paper=True)
        u_lo, u_hi = self._memory.rate_box(s.k, rate_limited)
        result = self._solve(self._qp(tails), QpData(x, s.target, u_lo, u_hi, nbs, c.d_min), s.k)
        problem = Problem.P3 if reconfigure else Problem.P1
        if result.ok:
            return self._commit(
                s.k,
                result.states,
                result.inputs,
                problem,
                "solved",
                t0,
                result.iterations,
                rate_limited,
                ages,
                result.max_slack,
            )
        self.qp_failures += 1
        fallback = self._memory.fallback(x, s.k)
        if fallback is None or fallback[2] == 0:
            (states, inputs), kept = braking_rollout(model, x, H), 0
        else:
            states, inputs, kept = fallback
        return self._commit(
            s.k,
            states,
            inputs,
            Problem.FALLBACK if kept else Problem.FAILSAFE,
            result.status if kept else f"braking:{result.status}",
            t0,
            result.iterations,
            rate_limited,
            ages,
            0.0,
            degraded=True,
            rejected=result,
        )

    def _failsafe(
        self,
        x: FloatArray,
        s: Situation,
        t0: float,
        ages: dict[int, int],
        failed: QpResult | None,
    ) -> Decision:
        """The failsafe QP (stop at the rest point, keep clear), braking if it fails.
        ``failed`` is the refused solve of the normal problem this step, if any."""
        c = self.config
        H, model = c.horizon, c.model
        if self._rest is None:
            self._rest = _rest_point(model, x)
        target = np.zeros((H, NX))
        target[:, :2] = self._rest
        tube_set = (s.faulty | s.lost) if c.algorithm == Algorithm.RECONFIGURABLE else frozenset()
        # 19f protects the neighbours that may predict us from a stale plan: those faulty but
        # not lost (a lost one hears nothing), and all of them when our own fast channel failed
        rate_limited = self._memory.inputs is not None and (
            c.algorithm == Algorithm.RECONFIGURABLE or bool(s.own_fault or (s.faulty - s.lost))
        )
        # Algorithm 2's safety rules (tubes for rate-limited neighbours, hardened rows, the row
        # epsilon) only there: Algorithm 1's failsafe keeps the paper's rows
        reconfigurable = c.algorithm == Algorithm.RECONFIGURABLE
        rated = rated_neighbours(c, s, tube_set, rate_limited) if reconfigurable else frozenset()
        nbs = self._terms(x, s, tube_set, (), rated)
        planes = self._planes.rows(s, tube_set, nbs) if self._planes is not None else None
        u_lo, u_hi = self._memory.rate_box(s.k, rate_limited)
        d_min = c.d_min + ROW_EPS if reconfigurable else c.d_min
        every = list(range(len(c.neighbours)))
        if rate_limited and reconfigurable:
            probe = replace(nbs, margins=nbs.margins.copy())
            if relax_unreachable_rows(model, x, u_lo[0], u_hi[0], probe, every, d_min):
                # a row no input of the 19f box keeps (inside a lost neighbour's growing box):
                # escape with the whole input box; the plan says it broke 19f (its r flag)
                rate_limited = False
                u_lo, u_hi = self._memory.full_box
        retreat = relax_unreachable_rows(model, x, u_lo[0], u_hi[0], nbs, every, d_min)
        if rate_limited and reconfigurable:
            previous = self._memory.shifted_previous(x, s.k)
            harden_rows(c, previous, nbs, d_min, rated_mask(c, s), row_caps(c, s, tube_set))
        if self._failsafe_qp is None:
            w = c.weights
            weights = replace(w, S=np.zeros_like(w.S))  # no formation: only stop and keep clear
            structure = QpStructure(H, len(c.neighbours), plane_slots=self._plane_slots)
            self._failsafe_qp = DrhcQp(model, weights, structure)
        failsafe_qp = self._failsafe_qp
        result = self._solve(failsafe_qp, QpData(x, target, u_lo, u_hi, nbs, d_min, planes), s.k)
        latched = self.failsafe_latched
        if result.ok:
            if retreat:
                self._rest = None  # pushed off its course: come to rest where the retreat ends
            return self._commit(
                s.k,
                result.states,
                result.inputs,
                Problem.FAILSAFE,
                "solved:retreat" if retreat else "solved",
                t0,
                result.iterations,
                rate_limited,
                ages,
                result.max_slack,
                degraded=not latched,  # the plan ran out: the normal problem is failing
                rejected=failed,
            )
        self.qp_failures += 1
        states, inputs = braking_rollout(model, x, H)
        why = result.status if failed is None else failed.status
        return self._commit(
            s.k,
            states,
            inputs,
            Problem.FAILSAFE,
            f"braking:{why}",
            t0,
            result.iterations,
            False,
            ages,
            0.0,
            degraded=True,
            rejected=failed or result,
        )

    def _commit(
        self,
        k: int,
        states: FloatArray,
        inputs: FloatArray,
        problem: Problem,
        status: str,
        t0: float,
        iterations: int,
        rate_limited: bool,
        ages: dict[int, int],
        max_slack: float,
        degraded: bool = False,
        rejected: QpResult | None = None,
    ) -> Decision:
        if not (all_finite(states) and all_finite(inputs)):
            raise AssertionError("a non-finite plan reached commit")
        self._memory.remember(k, states, inputs, solved=problem in (Problem.P1, Problem.P3))
        if self._planes is not None:
            self._planes.book.remember_own(k, states)
        if problem != Problem.FAILSAFE:
            self._rest = None
        return Decision(
            applied=inputs[0].copy(),
            states=states,
            inputs=inputs,
            problem=problem,
            status=status,
            solve_ms=(self.clock() - t0) * 1e3,
            iterations=iterations,
            rate_limited=rate_limited,
            ages=ages,
            max_slack=max_slack,
            degraded=degraded,
            latched=self.failsafe_latched,
            rejected=rejected,
            solver_ms=self._solver_s * 1e3,
            solver_update_ms=self._solver_update_s * 1e3,
            planes=self._planes.book.acks() if self._planes is not None else None,
        )

    @property
    def _plane_slots(self) -> int:
        return self._planes.book.slots if self._planes is not None else 0

    def release_failsafe(self) -> None:
        self.failsafe_latched = False
        self._rest = None

    def latch_failsafe(self) -> None:
        """Latch the failsafe from outside (the node does after a stall of its host); released
        like any latch, once the detector is normal again."""
        if not self.failsafe_latched:
            self._rest = None  # a new failsafe run: anchored at the next step
        self.failsafe_latched = True

    def _qp(self, tails: tuple[int, ...], rest: bool = False) -> DrhcQp:
        """The QP of this tail set, with or without the terminal rest rows (one fixed structure
        each, built on first use)."""
        key = (tails, rest)
        qp = self._by_tails.get(key)
        if qp is None:
            c = self.config
            L, slots = c.tail_length if tails else 0, self._plane_slots
            s = QpStructure(c.horizon, len(c.neighbours), tails, L, rest, slots)
            qp = self._qps.get(s)
            if qp is None:
                qp = self._qps[s] = DrhcQp(c.model, c.weights, s)
            self._by_tails[key] = qp
        return qp

    def _fault(self, k: int) -> FaultKind | None:
        f = self.config.solver_fault
        return None if f is None else f.kind_at(k)

    def _solve(self, qp: DrhcQp, data: QpData, k: int) -> QpResult:
        """Update and solve, with the injected fault of step ``k`` and the solve budget."""
        fault = self._fault(k)
        t = self.clock()
        qp.update(data)
        result = qp.solve(data.x0, fault)
        elapsed = self.clock() - t
        self._solver_s += qp.last_solve_s
        self._solver_update_s += qp.last_update_s
        self.last_qp, self.last_result = qp, result
        f = self.config.solver_fault
        if fault == FaultKind.OVERRUN and f is not None:
            elapsed += f.delay_s  # the injected clock: the solve "took" this much longer
        budget = self.config.solve_budget_s
        if result.ok and budget is not None and elapsed > budget:
            result = replace(result, ok=False, status="overrun")
        return result

    def _terms(
        self,
        x: FloatArray,
        s: Situation,
        tube_set: frozenset[int],
        tails: tuple[int, ...],
        rated: frozenset[int] = frozenset(),
        paper: bool = False,
    ) -> Neighbours:
        """This step's per-neighbour QP data, linearized at our previous plan (see
        :meth:`agents.neighbour_terms.NeighbourTerms.build`)."""
        own_previous = self._memory.own_previous(s.k, x)
        return self._neighbour_terms.build(x, s, own_previous, tube_set, tails, rated, paper)


def _rest_point(model: DiscreteModel, x: FloatArray) -> FloatArray:
    """Where braking from ``x`` comes to rest (m, (2,))."""
    state = np.asarray(x, dtype=np.float64).copy()
    for _ in range(100_000):
        if np.all(np.abs(state[2:]) < 1e-9):
            break
        state = model.step(state, braking_input(model, state[2:]))
    return state[:2].copy()
