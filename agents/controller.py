"""The DRHC controller of one vehicle: Algorithm 1 (Problem 1) and Algorithm 2 (Problem 3).

Pure apart from the PIQP solve: it takes the measured state, the neighbour plans held and the
fault detector's verdict, and returns the input to apply and the plan to publish. It never sees
a transport; time enters as the step index ``k`` (the wall clock only measures solve times).

What a step does, in order:

* **Latched failsafe** (Algorithm 2: as soon as any neighbour is lost; both algorithms: when
  every neighbour is lost). Released only when the detector is back to normal, i.e. after its
  recovery hysteresis. A vehicle that lost *every* neighbour brakes
  (:func:`agents.dynamics.braking_input`): that is the contract its neighbours bound its tube
  with (:func:`agents.tube.lost_reach`). Any other latched vehicle solves the **failsafe QP**:
  target = rest at the point where braking from the latch state would stop, no formation cost,
  the same collision rows as Problem 3 (faulty neighbours with their 19f tube, a lost neighbour
  with its bounded tube: full input range until it latched, braking after), the rate limit
  (19f) only when a neighbour that is faulty but not lost may be predicting us from a stale plan.
  If that QP fails, it brakes.
* Otherwise **Problem 1 / 3**. A solve that fails, is non-finite, violates a hard row or overruns
  the solve budget is never applied nor published: the vehicle follows the shifted last solved
  plan (**fallback**), and once that plan has run out (``H`` failed steps in a row) the failsafe
  QP (not latched: every step first tries the normal problem again), braking if it fails too.

**Retreat.** When we are already inside a tube grown by ``d_min`` (a lost neighbour's worst-case
box, a stale plan's tube grown with its age), its executed-step row may be out of reach of every
admissible input, and the QP would be infeasible. In Problem 3 (tube neighbours only) and in the
failsafe QP (every row) such a row is relaxed at the executed step only: the rows with real,
fresh plans stay hard there, and the softened later steps (penalised slack) drive the vehicle out
of the tube. The status is then ``solved:retreat``. Problem 1, and Problem 3 whenever every row is
reachable, are unchanged.

**Safety under the rate limit** (Algorithm 2's Problem 3 and rate-limited failsafe QP; Problem 1
and Algorithm 1 are the paper's and untouched). Under (19f) a plan can move by only ``mu`` per
input per replan, so a row it gives up (slack) may never be recovered before it becomes the
executed row. Three rules make "the previous plan keeps a row" carry over to every later step:

* *Tubes for every neighbour that obeys 19f*, healthy ones included (:meth:`Controller._rated`):
  a fresh plan is not what its sender will fly either, it replans by up to ``mu`` per input.
* *Normals from the nearest point of each box* (:meth:`Controller._terms`): a row's value at
  our previous plan is then its exact distance from the box, which the next step's (nested,
  ``tests/agents/test_tube.py``) box can only increase.
* *Hardened rows* (:meth:`Controller._harden`): every row the previous plan (the rate box's
  centre) keeps is made hard, if it keeps every executed row: that plan is a feasible point,
  so the QP is feasible by construction and never trades a row it can keep for formation cost.

Every row keeps ``d_min + ROW_EPS`` (1 um, above the solver's accuracy). A faulty neighbour's
plan made before its own detection (its ``r`` flag off, :attr:`HeldPlan.rate_limited`) bounds
nothing of its replans since: its rows keep clear of the box of everything its input box lets
it reach (:func:`agents.tube.free_reach`), not of the 19f tube -- the detection window of at
most ``T_c`` + one step is covered by the bound, not assumed. (When the flag is not known,
``None``, a faulty neighbour's plan is assumed to obey 19f.)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from agents.algorithm import Algorithm
from agents.dynamics import NX, DiscreteModel, Prediction, braking_input
from agents.plans import align, braking_rollout, shifted
from agents.qp import DrhcQp, all_finite
from agents.qp_data import (
    FaultKind,
    Neighbours,
    QpData,
    QpResult,
    QpStructure,
    QpWeights,
    SolverFault,
    Tail,
)
from agents.tube import Tube, free_reach, latch_offset, lost_reach, paper_half_widths, support

FloatArray = npt.NDArray[np.float64]


class Problem(StrEnum):
    P1 = "P1"  # fault-free DRHC
    P3 = "P3"  # reconfigurable DRHC with rate limit, tubes and tails
    FALLBACK = "fallback"  # the QP failed: the shifted last solved plan
    FAILSAFE = "failsafe"  # stop: the failsafe QP, or braking (latched, or the plan ran out)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Everything the controller needs, in SI units."""

    model: DiscreteModel
    weights: QpWeights
    horizon: int  # H, steps
    neighbours: tuple[int, ...]
    d_min: float  # m
    mu: float  # m/s^2 per replan per axis (19f)
    tail_length: int  # L, steps of faulty-neighbour tail prediction (<= H)
    algorithm: Algorithm
    use_tube: bool = True  # ablation: False keeps rate limit and tails but drops the margins
    lost_after: float | None = None  # s, the detector's; bounds a lost neighbour's tube (None:
    # the unbounded full-range tube)
    max_age: int | None = None  # steps: the oldest plan a working channel delivers (None: L)
    solve_budget_s: float | None = None  # s: a solve slower than this is discarded (overrun);
    # None in simulated runs (wall time is not part of the model, and runs stay deterministic)
    solver_fault: SolverFault | None = None  # injected solver faults (tests)


@dataclass(frozen=True, slots=True)
class HeldPlan:
    """A neighbour plan as the controller needs it."""

    step: int  # m
    states: FloatArray  # (H+1, 4)
    rate_limited: bool | None = None  # the plan's ``r`` flag: its sender obeyed (19f) making it
    # (None: not known; a reconfiguring vehicle then assumes it did, see ``Controller.step``)


@dataclass(frozen=True, slots=True)
class Situation:
    """One step's inputs to the controller besides the own state."""

    k: int
    plans: Mapping[int, HeldPlan | None]  # freshest plan per neighbour with m < k
    faulty: frozenset[int]  # V_F from the detector
    lost: frozenset[int]
    own_fault: bool
    target: FloatArray  # (H, 4) own target states at k+1..k+H
    offsets: Mapping[int, FloatArray]  # neighbour -> desired x_me - x_j (4,)
    neighbour_targets: Mapping[int, FloatArray]  # neighbour -> targets (H + L, 4) from k+1


@dataclass(frozen=True, slots=True)
class Decision:
    applied: FloatArray  # (2,) m/s^2 over [t_k, t_k+1)
    states: FloatArray  # (H+1, 4) the plan to publish
    inputs: FloatArray  # (H, 2)
    problem: Problem
    status: str  # "solved" or why not
    solve_ms: float  # wall time of build + solve, ms
    iterations: int
    rate_limited: bool
    ages: dict[int, int]
    max_slack: float
    degraded: bool = False  # the plan is not the output of a successful solve this step
    latched: bool = False  # the failsafe is latched (until the detector is normal again)
    rejected: QpResult | None = None  # the refused solver output (diagnostics; never published)
    solver_ms: float = 0.0  # wall time inside PIQP's solve calls this step, ms (part of solve_ms)
    solver_update_ms: float = 0.0  # wall time inside PIQP's update/setup calls this step, ms


@dataclass
class Controller:
    config: ControllerConfig
    clock: Callable[[], float] = time.perf_counter  # s; measures solve times only
    _qps: dict[QpStructure, DrhcQp] = field(default_factory=dict, init=False)
    _failsafe_qp: DrhcQp | None = field(default=None, init=False)
    _tube: Tube = field(init=False)
    _prev_step: int | None = field(default=None, init=False)
    _prev_states: FloatArray | None = field(default=None, init=False)
    _prev_inputs: FloatArray | None = field(default=None, init=False)
    _solved_step: int | None = field(default=None, init=False)
    _solved_inputs: FloatArray | None = field(default=None, init=False)
    _rest: FloatArray | None = field(default=None, init=False)  # failsafe target position
    _lost_cache: dict[int, tuple[int, int | None, FloatArray, FloatArray]] = field(
        default_factory=dict, init=False
    )  # neighbour -> (plan step, latch, lo, hi) of its reachable box (lost_reach / free_reach)
    failsafe_latched: bool = field(default=False, init=False)
    qp_failures: int = field(default=0, init=False)  # solves refused (any QP)
    last_qp: DrhcQp | None = field(default=None, init=False)  # the QP solved last (diagnostics)
    last_result: QpResult | None = field(default=None, init=False)  # and what it returned
    _solver_s: float = field(default=0.0, init=False)  # s in PIQP's solve calls this step
    _solver_update_s: float = field(default=0.0, init=False)  # s in PIQP's update calls
    _by_tails: dict[tuple[tuple[int, ...], bool], DrhcQp] = field(default_factory=dict, init=False)
    _everyone: frozenset[int] = field(init=False)
    _full_box: tuple[FloatArray, FloatArray] = field(init=False)  # (H, 2) each, read-only
    _prediction: Prediction = field(init=False)  # the model over the horizon (rollouts)
    _offsets_of: Mapping[int, FloatArray] | None = field(default=None, init=False)
    _offsets_stacked: FloatArray = field(init=False)  # (N, 4) of ``_offsets_of``
    _paper_tubes: dict[int, FloatArray] = field(default_factory=dict, init=False)
    _shifted_cache: tuple[int, FloatArray, FloatArray] | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        c = self.config
        self._tube = Tube(c.model, c.horizon, np.full(2, c.mu))
        self._everyone = frozenset(c.neighbours)
        lo = np.full((c.horizon, 2), -c.model.u_max)
        hi = np.full((c.horizon, 2), c.model.u_max)
        lo.setflags(write=False)
        hi.setflags(write=False)
        self._full_box = (lo, hi)
        # over 2H steps: a stale plan's extrapolation reaches up to H + its age past its end
        self._prediction = Prediction.of(c.model, 2 * c.horizon)

    def _qp(self, tails: tuple[int, ...], rest: bool = False) -> DrhcQp:
        """The QP of this tail set, with or without the terminal rest rows (one fixed structure
        each, built on first use)."""
        key = (tails, rest)
        qp = self._by_tails.get(key)
        if qp is None:
            c = self.config
            s = QpStructure(
                c.horizon, len(c.neighbours), tails, c.tail_length if tails else 0, rest
            )
            qp = self._qps.get(s)
            if qp is None:
                qp = self._qps[s] = DrhcQp(c.model, c.weights, s)
            self._by_tails[key] = qp
        return qp

    def _terminal_rest(self, x: FloatArray, k: int, rate_limited: bool) -> bool:
        """Whether this step's plan can be asked to end at rest (Algorithm 2's Problems 1 and
        3): under the rate box, when the shifted previous plan's last input, which the box
        leaves free, can stop it (then that plan, so ended, is a feasible point); without the
        box, when braking from ``x`` comes to rest within the horizon."""
        c = self.config
        if c.algorithm != Algorithm.RECONFIGURABLE:
            return False
        m = c.model
        if not rate_limited:
            states, _ = braking_rollout(m, x, c.horizon)
            return bool(np.abs(states[-1, 2:]).max() <= REST_TOL)
        states = self._shifted_previous(x, k)
        a_vv, b_v = float(m.A[2, 2]), float(m.B[2, 0])
        return bool(np.abs(a_vv * states[-2, 2:]).max() <= b_v * m.u_max)

    def _shifted_previous(self, x: FloatArray, k: int) -> FloatArray:
        """(H+1, 4) the previous plan's inputs shifted to step ``k``, extended by braking and
        rolled out from ``x`` (the centre of the rate box); computed once per step."""
        cached = self._shifted_cache
        if cached is not None and cached[0] == k and cached[1] is x:
            return cached[2]
        c = self.config
        assert self._prev_inputs is not None and self._prev_step is not None
        states, _, _ = shifted(
            c.model, x, self._prev_inputs, k - self._prev_step, c.horizon, self._prediction
        )
        self._shifted_cache = (k, x, states)
        return states

    def _own_previous(self, k: int, x: FloatArray) -> FloatArray:
        """Our previous plan aligned to steps k+1..k+H (linearization points), or a constant-
        velocity guess at the start."""
        c = self.config
        if self._prev_states is not None and self._prev_step is not None:
            shift = k - self._prev_step
            return align(c.model, self._prev_states, shift, c.horizon, None, self._prediction)
        taus = np.arange(1, c.horizon + 1)[:, None] * c.model.dt
        guess = np.tile(x, (c.horizon, 1))
        guess[:, :2] += taus * x[2:]
        return guess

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
        """The QP's per-neighbour data, stacked: predictions aligned to our steps ``k+1..k+H``
        (m, m/s), collision normals from our previous plan, tube margins (m) and, for the tail
        neighbours, the tail's start and targets. ``tube_set`` are the neighbours with a tube
        (faulty or lost), ``rated`` the healthy ones whose plans obey (19f): they get the same
        19f tube of their plan's age (no tail). One pass aligns every plan into a stacked
        buffer, the normals of all neighbours are computed together.

        **Normals** point from the nearest point of the neighbour's box (its prediction grown
        by the tube's half-widths) to our previous plan, not from the box's centre: the row is
        then the exact distance of our previous plan from the box (the best separating
        direction), which a newer, nested box can only increase -- what keeps the previous
        plan feasible for the next step's rows (see :func:`_harden`)."""
        c = self.config
        H, model = c.horizon, c.model
        if not c.neighbours:
            return Neighbours.of([], H)
        own_pos = self._own_previous(s.k, x)[:, :2]
        n = len(c.neighbours)
        preds = np.zeros((n, H, NX))  # m, m/s: the predictions (zero for a missing plan)
        halves = np.zeros((n, H, 2))  # m, half-widths of each box (zero: no tube, the point)
        # per neighbour: plan, age and the box centre's offset from the prediction (None:
        # centred on it)
        held: list[tuple[HeldPlan, int, FloatArray | None] | None] = []
        for i, j in enumerate(c.neighbours):
            plan = s.plans.get(j)
            if plan is None or not all_finite(plan.states):
                # the codec rejects non-finite payloads; this guards the solver regardless
                held.append(None)
                continue
            age = s.k - plan.step
            align(model, plan.states, age, H, preds[i], self._prediction)
            shift: FloatArray | None = None
            if paper:
                if c.use_tube and j in tube_set:
                    halves[i] = self._paper_tube(age)
            elif c.use_tube and j in tube_set and j in s.lost and c.lost_after is not None:
                centre, halves[i] = self._lost_box(j, plan, s.k)
                preds[i, :, :2] = centre
            elif c.use_tube and j in tube_set and plan.rate_limited is False:
                # a faulty neighbour's plan made before its own detection: its replans since
                # need not obey 19f (the detection window), only its input box bounds it
                centre, halves[i] = self._reach_box(j, plan, s.k, None)
                shift = centre - preds[i, :, :2]
            elif c.use_tube and (j in tube_set or j in rated):
                halves[i] = self._tube.over_horizon(age, lost=j in s.lost)
            held.append((plan, age, shift))
        diffs = own_pos - preds[:, :, :2]  # own position minus the box's nearest point (below)
        for i, h in enumerate(held):
            if h is not None and h[2] is not None:
                diffs[i] -= h[2]
        if tube_set or rated:
            _from_box(diffs, halves)  # (a zero half-width leaves a row as it is)
        if all(h is not None for h in held):
            normals = _normals(diffs, x, preds)
        else:  # some neighbour without a usable plan: only the others' normals
            normals = np.zeros((n, H, 2))
            for i, h in enumerate(held):
                if h is not None:
                    normals[i] = _normals(diffs[i], x, preds[i])
        # m added to d_min: the boxes' support (zero without a tube)
        margins = support(halves, normals) if tube_set or rated else np.zeros((n, H))
        active = np.array([h is not None for h in held], dtype=bool)
        tail_of: dict[int, Tail] = {}
        for i, h in enumerate(held):
            if h is None:
                continue
            plan, age, shift = h
            if shift is not None:  # the box is centred off the prediction: shift the row
                margins[i] += np.einsum("ij,ij->i", normals[i], shift)
            elif i in tails:  # (no optimistic tail for a plan without 19f)
                nt = s.neighbour_targets[c.neighbours[i]]
                first = H - age  # our step index (0-based from k+1) where the tail begins, minus 1
                start = max(0, first)
                tt = nt[start : start + c.tail_length]
                if tt.shape[0] < c.tail_length:
                    tt = np.vstack([tt, np.repeat(nt[-1:], c.tail_length - tt.shape[0], axis=0)])
                a = age if 1 <= age <= c.tail_length else 0
                tail_of[i] = Tail(a, plan.states[-1], tt)
        hard = np.zeros((n, H), dtype=bool)
        return Neighbours(preds, self._offsets(s), normals, margins, active, hard, tail_of)

    def _paper_tube(self, age: int) -> FloatArray:
        """The paper's constant ``d mu`` tube of a plan of age ``age`` (cached per age)."""
        h = self._paper_tubes.get(age)
        if h is None:
            c = self.config
            h = self._paper_tubes[age] = paper_half_widths(
                c.model, age, c.horizon, np.full(2, c.mu)
            )
        return h

    def _offsets(self, s: Situation) -> FloatArray:
        """The formation offsets of the neighbours, stacked (N, 4), read-only: rebuilt only
        when the situation brings another offsets mapping (the mission shares one per
        formation, read-only, so the same mapping means the same offsets)."""
        if s.offsets is not self._offsets_of:
            stacked = np.array([s.offsets[j] for j in self.config.neighbours])
            stacked.setflags(write=False)
            self._offsets_of, self._offsets_stacked = s.offsets, stacked
        return self._offsets_stacked

    def _lost_box(self, j: int, plan: HeldPlan, k: int) -> tuple[FloatArray, FloatArray]:
        """Centre and half-widths (H, 2) of a lost neighbour's reachable box at our steps
        ``k+1..k+H`` (:func:`agents.tube.lost_reach` from its plan's measured state)."""
        c = self.config
        assert c.lost_after is not None
        return self._reach_box(j, plan, k, latch_offset(c.lost_after, c.model.dt))

    def _reach_box(
        self, j: int, plan: HeldPlan, k: int, latch: int | None
    ) -> tuple[FloatArray, FloatArray]:
        """Centre and half-widths (H, 2) of the box of every position neighbour ``j`` can
        reach at our steps ``k+1..k+H`` from its plan's measured state, with any input until
        ``latch`` steps after the plan and braking after (``None``: any input throughout, the
        box of a plan whose sender did not obey 19f, see :func:`agents.tube.free_reach`)."""
        c = self.config
        H, age = c.horizon, k - plan.step
        cached = self._lost_cache.get(j)
        if (
            cached is None
            or cached[0] != plan.step
            or cached[1] != latch
            or cached[2].shape[0] < age + H + 1
        ):
            if latch is None:
                lo, hi = free_reach(c.model, plan.states[0], 2 * (age + H))
            else:
                lo, hi = lost_reach(
                    c.model, plan.states[0], latch, max(2 * (age + H), latch + 4 * H)
                )
            cached = self._lost_cache[j] = (plan.step, latch, lo, hi)
        lo, hi = cached[2][age + 1 : age + 1 + H], cached[3][age + 1 : age + 1 + H]
        return (lo + hi) / 2.0, (hi - lo) / 2.0

    def _rate_box(self, k: int, rate_limited: bool) -> tuple[FloatArray, FloatArray]:
        """Input box (m/s^2, (H, 2) each): the full range, or tightened to the previous plan's
        inputs +- mu (19f). The full box is one shared read-only pair."""
        if not rate_limited:
            return self._full_box
        c = self.config
        assert self._prev_inputs is not None and self._prev_step is not None
        u_lo, u_hi = self._full_box[0].copy(), self._full_box[1].copy()
        shift = k - self._prev_step
        prev = self._prev_inputs[shift:]
        n = min(prev.shape[0], c.horizon)
        u_lo[:n] = np.maximum(u_lo[:n], prev[:n] - c.mu)
        u_hi[:n] = np.minimum(u_hi[:n], prev[:n] + c.mu)
        return u_lo, u_hi

    def _row_caps(self, s: Situation, tube_set: frozenset[int]) -> FloatArray:
        """(N,) m: per neighbour, the most tube margin a row our previous plan does not keep
        asks (see :meth:`_harden`). A healthy neighbour's: ``HEALTHY_ROW_CAP``. A faulty
        neighbour whose plans still arrive (age at most ``max_age``, what a working channel
        delivers): its whole 19f tube (infinite). One silent for longer: ``SILENT_ROW_CAP``,
        so its tube, which gets wider at every new step, does not drive us away before the
        detector declares it lost and its bounded box takes over."""
        c = self.config
        stream_age = c.max_age if c.max_age is not None else c.tail_length
        out = np.full(len(c.neighbours), HEALTHY_ROW_CAP)
        for i, j in enumerate(c.neighbours):
            if j in tube_set:
                plan = s.plans.get(j)
                streaming = plan is not None and s.k - plan.step <= stream_age
                out[i] = np.inf if streaming else SILENT_ROW_CAP
        return out

    def _rated_mask(self, s: Situation) -> npt.NDArray[np.bool_]:
        """(N,) True for the neighbours bounded by the 19f tube of their plan's age: not lost,
        with a plan that obeyed (19f) (or does not say)."""
        out = np.zeros(len(self.config.neighbours), dtype=bool)
        for i, j in enumerate(self.config.neighbours):
            plan = s.plans.get(j)
            out[i] = j not in s.lost and plan is not None and plan.rate_limited is not False
        return out

    def _rated(self, s: Situation, tube_set: frozenset[int], rate_limited: bool) -> frozenset[int]:
        """The healthy neighbours that get the 19f tube of their plan's age: while we are
        rate-limited, every neighbour outside ``tube_set`` whose plan says it obeyed (19f)
        (or does not say: then it is assumed, the conservative choice of the two).

        Why: a neighbour's plan of age ``a`` is not what it will fly even when it is fresh --
        it replans at every step, by at most ``mu`` per input under (19f). Without a margin
        for that, our previous plan (made against its previous plan) may violate this step's
        executed row by the neighbour's change while the rate box leaves us ``mu`` at one input
        to react: the QP is infeasible (the campaign's healthy-pair failures). With it, the
        executed row also keeps ``d_min`` from where the neighbour can really be at ``k+1``."""
        if not rate_limited or not self.config.use_tube:
            return frozenset()
        return frozenset(
            j
            for j, plan in s.plans.items()
            if j not in tube_set and plan is not None and plan.rate_limited is not False
        )

    def _harden(
        self,
        x: FloatArray,
        k: int,
        nbs: Neighbours,
        d_min: float,
        relaxable: npt.NDArray[np.bool_],
        caps: FloatArray,
    ) -> bool:
        """Make hard every collision row our previous plan (the centre of the rate box, rolled
        out from ``x`` and extended by braking) already satisfies, if it satisfies every
        executed-step row (else nothing changes). That plan is then a feasible point of the
        QP: the problem is feasible by construction, and the solution can no longer trade a
        row it could keep for formation cost -- slack it would then carry, under the rate box,
        into an executed row it can no longer reach (the campaign's failures). By induction
        (nested tubes, normals from the boxes' nearest points, the rate box centred on the
        previous plan) a plan that keeps a row keeps it at every later step, down to the
        executed one. Rows against a faulty neighbour's predicted tail stay soft (they depend
        on the tail's decision variables). Rows the previous plan does not keep ask at most
        ``caps`` (m, per neighbour) of tube margin. Writes ``nbs.hard``; True when the
        certificate holds (the previous plan keeps every executed row)."""
        c = self.config
        H = c.horizon
        states = self._shifted_previous(x, k)
        rows = np.einsum("nhk,nhk->nh", nbs.normals, states[None, 1:, :2] - nbs.predicted[:, :, :2])
        rows -= nbs.margins
        rows -= d_min
        if relaxable.any():
            # a row the previous plan does not keep asks at most its cap (never less than the
            # executed step's margin): no push away from a formation the tube will admit once
            # the row comes closer, and no jump when it does (the requirement only shrinks)
            cap = np.maximum(caps[:, None], nbs.margins[:, :1])
            loose = (rows < 0.0) & relaxable[:, None]
            loose[:, 0] = False
            capped = np.minimum(nbs.margins, cap)
            rows[loose] += nbs.margins[loose] - capped[loose]
            nbs.margins[loose] = capped[loose]
        if (rows[nbs.active, 0] < 0.0).any():
            return False  # the previous plan breaks an executed row: no certificate this step
        hard = np.greater_equal(rows, 0.0, out=nbs.hard)
        hard[:, 0] = True
        for i, tail in nbs.tails.items():
            if 1 <= tail.age <= c.tail_length:
                hard[i, H - tail.age :] = False  # on the tail
        return True

    def step(self, x: FloatArray, s: Situation) -> Decision:
        c = self.config
        t0 = self.clock()
        self._solver_s = self._solver_update_s = 0.0
        H, model = c.horizon, c.model
        ages = {j: s.k - p.step for j, p in s.plans.items() if p is not None}
        if c.algorithm == Algorithm.PAPER:
            return self._paper_step(x, s, t0, ages)
        reconfigurable = c.algorithm == Algorithm.RECONFIGURABLE
        everyone_lost = bool(c.neighbours) and s.lost >= self._everyone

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

        reconfigure = reconfigurable and bool(s.faulty or s.lost or s.own_fault)
        tube_set = (s.faulty | s.lost) if reconfigure else frozenset()
        tails = tuple(i for i, j in enumerate(c.neighbours) if j in tube_set) if reconfigure else ()
        rate_limited = reconfigurable and self._prev_inputs is not None
        nbs = self._terms(x, s, tube_set, tails, self._rated(s, tube_set, rate_limited))
        u_lo, u_hi = self._rate_box(s.k, rate_limited)
        d_min = c.d_min + ROW_EPS if reconfigurable else c.d_min  # Problem 1 as the paper's
        retreat = reconfigure and _relax_unreachable_rows(
            model,
            x,
            u_lo[0],
            u_hi[0],
            nbs,
            [i for i, j in enumerate(c.neighbours) if j in tube_set],
            d_min,
        )
        certified = not rate_limited or self._harden(
            x, s.k, nbs, d_min, self._rated_mask(s), self._row_caps(s, tube_set)
        )
        qp = self._qp(tails, certified and self._terminal_rest(x, s.k, rate_limited))
        result = self._solve(qp, QpData(x, s.target, u_lo, u_hi, nbs, d_min), s.k)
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
        if self._solved_inputs is not None and self._solved_step is not None:
            shift = s.k - self._solved_step
            states, inputs, kept = shifted(model, x, self._solved_inputs, shift, H)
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
        rate_limited = reconfigure and self._prev_inputs is not None
        nbs = self._terms(x, s, tube_set, tails, paper=True)
        u_lo, u_hi = self._rate_box(s.k, rate_limited)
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
        kept = 0
        if self._solved_inputs is not None and self._solved_step is not None:
            states, inputs, kept = shifted(
                model, x, self._solved_inputs, s.k - self._solved_step, H
            )
        if kept == 0:
            states, inputs = braking_rollout(model, x, H)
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
        rate_limited = self._prev_inputs is not None and (
            c.algorithm == Algorithm.RECONFIGURABLE or bool(s.own_fault or (s.faulty - s.lost))
        )
        # Algorithm 2's safety rules (tubes for rate-limited neighbours, hardened rows, the row
        # epsilon) only there: Algorithm 1's failsafe stays what it was
        reconfigurable = c.algorithm == Algorithm.RECONFIGURABLE
        rated = self._rated(s, tube_set, rate_limited) if reconfigurable else frozenset()
        nbs = self._terms(x, s, tube_set, (), rated)
        u_lo, u_hi = self._rate_box(s.k, rate_limited)
        d_min = c.d_min + ROW_EPS if reconfigurable else c.d_min
        every = list(range(len(c.neighbours)))
        if rate_limited and reconfigurable:
            probe = replace(nbs, margins=nbs.margins.copy())
            if _relax_unreachable_rows(model, x, u_lo[0], u_hi[0], probe, every, d_min):
                # a row no input of the 19f box keeps (inside a lost neighbour's growing box):
                # escape with the whole input box; the plan says it broke 19f (its r flag)
                rate_limited = False
                u_lo, u_hi = self._full_box
        retreat = _relax_unreachable_rows(model, x, u_lo[0], u_hi[0], nbs, every, d_min)
        if rate_limited and reconfigurable:
            self._harden(x, s.k, nbs, d_min, self._rated_mask(s), self._row_caps(s, tube_set))
        if self._failsafe_qp is None:
            w = c.weights
            weights = replace(w, S=np.zeros_like(w.S))  # no formation: only stop and keep clear
            self._failsafe_qp = DrhcQp(model, weights, QpStructure(H, len(c.neighbours)))
        failsafe_qp = self._failsafe_qp
        result = self._solve(failsafe_qp, QpData(x, target, u_lo, u_hi, nbs, d_min), s.k)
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
        self._prev_step, self._prev_states, self._prev_inputs = k, states, inputs
        self._shifted_cache = None
        if problem in (Problem.P1, Problem.P3):
            self._solved_step, self._solved_inputs = k, inputs  # what a fallback shifts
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
        )

    def release_failsafe(self) -> None:
        self.failsafe_latched = False
        self._rest = None

    def latch_failsafe(self) -> None:
        """Latch the failsafe from outside (the node does after a stall of its host); released
        like any latch, once the detector is normal again."""
        if not self.failsafe_latched:
            self._rest = None  # a new failsafe run: anchored at the next step
        self.failsafe_latched = True


_RETREAT_EPS = 1e-3  # m: how far inside the best reachable value a relaxed row is put
HEALTHY_ROW_CAP = 0.1  # m: the most tube margin a healthy neighbour's row asks while our
# previous plan does not keep it; see Controller._harden
SILENT_ROW_CAP = 1.0  # m: the same for a faulty neighbour silent for longer than max_age
REST_TOL = 1e-6  # m/s: a plan whose last velocity is this small ends at rest
ROW_EPS = 1e-6  # m added to d_min in every collision row: a row kept to the solver's accuracy
# (about 1e-8 m here) then keeps d_min itself, not d_min minus a rounding error


def _relax_unreachable_rows(
    model: DiscreteModel,
    x: FloatArray,
    u_lo: FloatArray,
    u_hi: FloatArray,
    nbs: Neighbours,
    which: list[int],
    d_min: float,
) -> bool:
    """In the failsafe QP, an executed-step collision row that no admissible input can satisfy
    (we are already inside a neighbour's tube grown by d_min, e.g. a lost neighbour's worst-case
    box) is relaxed to the best any input can do: the QP then retreats from the tube at full
    authority instead of failing and braking blindly. ``u_lo``/``u_hi`` (2,) bound the executed
    input; the velocity box narrows them further. Looks at the neighbours ``which`` (indices
    into ``nbs``) and changes their margins in place; True when a row was relaxed."""
    # per axis, in plain floats (the executed input's box is two intervals)
    a_vv, b_v, b_p = float(model.A[2, 2]), float(model.B[2, 0]), float(model.B[0, 0])
    v_max = model.v_max
    lo0 = max(float(u_lo[0]), (-v_max - a_vv * float(x[2])) / b_v)
    lo1 = max(float(u_lo[1]), (-v_max - a_vv * float(x[3])) / b_v)
    hi0 = min(float(u_hi[0]), (v_max - a_vv * float(x[2])) / b_v)
    hi1 = min(float(u_hi[1]), (v_max - a_vv * float(x[3])) / b_v)
    if lo0 > hi0 or lo1 > hi1:
        return False  # nothing admissible: the QP fails and the vehicle brakes
    free = (model.A @ x)[:2]  # position at k+1 with zero input
    relaxed = False
    H = nbs.margins.shape[1]
    for i in which:
        tail = nbs.tails.get(i)
        if not nbs.active[i] or (tail is not None and tail.age >= H):
            continue  # (a tail that starts at the executed step has its own row there)
        n = nbs.normals[i, 0]
        n0, n1 = float(n[0]), float(n[1])
        n_free = float(n @ free)
        best = n_free + b_p * (
            (n0 * hi0 if n0 > 0 else n0 * lo0) + (n1 * hi1 if n1 > 0 else n1 * lo1)
        )
        worst = n_free + b_p * (
            (n0 * lo0 if n0 > 0 else n0 * hi0) + (n1 * lo1 if n1 > 0 else n1 * hi1)
        )
        n_pred = float(n @ nbs.predicted[i, 0, :2])
        rhs = d_min + float(nbs.margins[i, 0]) + n_pred
        if rhs > best - _RETREAT_EPS:
            nbs.margins[i, 0] = worst - _RETREAT_EPS - d_min - n_pred
            relaxed = True
    return relaxed


def _from_box(diff: FloatArray, half: FloatArray) -> None:
    """Turn ``diff`` (..., H, 2), our position minus a box centre, into our position minus the
    box's nearest point (half-widths ``half``, same shape), in place; rows where we are inside
    the box (no nearest-point direction) keep the direction from the centre."""
    outside = diff - np.minimum(np.maximum(diff, -half), half)
    o0, o1 = outside[..., 0], outside[..., 1]
    ok = o0 * o0 + o1 * o1 > 1e-12
    diff[ok] = outside[ok]


def _normals(diff: FloatArray, x: FloatArray, pred: FloatArray) -> FloatArray:
    """Unit vectors (..., H, 2) from neighbours' predicted positions to ours, ``diff`` being
    ours minus theirs (m, (..., H, 2), one neighbour or several stacked, ``pred`` their
    predictions (..., H, 4)); where the two (nearly) coincide, the direction from the
    neighbour's first predicted position to our measured one ``x[:2]``."""
    dist = np.sqrt(np.add.reduce(diff * diff, axis=-1))[..., None]  # m, as np.linalg.norm
    if dist.min() > 1e-6:
        return np.asarray(diff / dist)  # the usual case: every row has its own direction
    if diff.ndim == 3:
        return np.stack([_normals(diff[i], x, pred[i]) for i in range(diff.shape[0])])
    fallback_dir = x[:2] - pred[0, :2]
    fb = fallback_dir / max(float(np.linalg.norm(fallback_dir)), 1e-9)
    return np.where(dist > 1e-6, diff / np.maximum(dist, 1e-9), fb)


def _rest_point(model: DiscreteModel, x: FloatArray) -> FloatArray:
    """Where braking from ``x`` comes to rest (m, (2,))."""
    state = np.asarray(x, dtype=np.float64).copy()
    for _ in range(100_000):
        if np.all(np.abs(state[2:]) < 1e-9):
            break
        state = model.step(state, braking_input(model, state[2:]))
    return state[:2].copy()
