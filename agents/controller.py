"""The DRHC controller of one vehicle: Algorithm 1 (Problem 1) and Algorithm 2 (Problem 3).

Pure apart from the PIQP solve: it takes the measured state, the neighbour plans held and the
fault detector's verdict, and returns the input to apply and the plan to publish. It never sees
a transport or a clock; time enters as the step index ``k``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from agents.dynamics import NX, DiscreteModel
from agents.plans import align, braking_rollout, shifted
from agents.qp import DrhcQp, NeighbourTerm, QpData, QpStructure, QpWeights
from agents.tube import Tube, support
from orchestrator.scenario import Algorithm

FloatArray = npt.NDArray[np.float64]


class Problem(StrEnum):
    P1 = "P1"  # fault-free DRHC
    P3 = "P3"  # reconfigurable DRHC with rate limit, tubes and tails
    FALLBACK = "fallback"  # the QP failed: the shifted previous plan
    FAILSAFE = "failsafe"  # latched braking to rest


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


@dataclass(frozen=True, slots=True)
class HeldPlan:
    """A neighbour plan as the controller needs it."""

    step: int  # m
    states: FloatArray  # (H+1, 4)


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


@dataclass
class Controller:
    config: ControllerConfig
    _qps: dict[QpStructure, DrhcQp] = field(default_factory=dict, init=False)
    _tube: Tube = field(init=False)
    _prev_step: int | None = field(default=None, init=False)
    _prev_states: FloatArray | None = field(default=None, init=False)
    _prev_inputs: FloatArray | None = field(default=None, init=False)
    failsafe_latched: bool = field(default=False, init=False)
    qp_failures: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        c = self.config
        self._tube = Tube(c.model, c.horizon, np.full(2, c.mu))

    def _qp(self, tails: tuple[int, ...]) -> DrhcQp:
        c = self.config
        s = QpStructure(c.horizon, len(c.neighbours), tails, c.tail_length if tails else 0)
        qp = self._qps.get(s)
        if qp is None:
            qp = self._qps[s] = DrhcQp(c.model, c.weights, s)
        return qp

    def _own_previous(self, k: int, x: FloatArray) -> FloatArray:
        """Our previous plan aligned to steps k+1..k+H (linearization points), or a constant-
        velocity guess at the start."""
        c = self.config
        if self._prev_states is not None and self._prev_step is not None:
            return align(c.model, self._prev_states, k - self._prev_step, c.horizon)
        taus = np.arange(1, c.horizon + 1)[:, None] * c.model.dt
        guess = np.tile(x, (c.horizon, 1))
        guess[:, :2] += taus * x[2:]
        return guess

    def step(self, x: FloatArray, s: Situation) -> Decision:
        c = self.config
        t0 = time.perf_counter()
        H, model = c.horizon, c.model
        ages = {j: s.k - p.step for j, p in s.plans.items() if p is not None}

        if self.failsafe_latched or (c.neighbours and s.lost >= set(c.neighbours)):
            self.failsafe_latched = True
            states, inputs = braking_rollout(model, x, H)
            return self._commit(
                s.k, states, inputs, Problem.FAILSAFE, "failsafe", t0, 0, False, ages, 0.0
            )

        reconfigure = c.algorithm == Algorithm.RECONFIGURABLE and bool(
            s.faulty or s.lost or s.own_fault
        )
        tube_set = (s.faulty | s.lost) if reconfigure else frozenset()
        tails = tuple(i for i, j in enumerate(c.neighbours) if j in tube_set) if reconfigure else ()
        qp = self._qp(tails)

        own_prev = self._own_previous(s.k, x)
        terms = []
        for i, j in enumerate(c.neighbours):
            plan = s.plans.get(j)
            if plan is None or not np.all(np.isfinite(plan.states)):
                # the codec rejects non-finite payloads; this guards the solver regardless
                terms.append(_inactive(H))
                continue
            age = s.k - plan.step
            pred = align(model, plan.states, age, H)
            diff = own_prev[:, :2] - pred[:, :2]
            dist = np.linalg.norm(diff, axis=1, keepdims=True)
            fallback_dir = x[:2] - pred[0, :2]
            fb = fallback_dir / max(float(np.linalg.norm(fallback_dir)), 1e-9)
            normals = np.where(dist > 1e-6, diff / np.maximum(dist, 1e-9), fb)
            if j in tube_set and c.use_tube:
                h = self._tube.over_horizon(age, lost=j in s.lost)
                margins = support(h, normals)
            else:
                margins = np.zeros(H)
            term = NeighbourTerm(pred, s.offsets[j], normals, margins)
            if i in tails:
                hp = plan.states.shape[0] - 1
                term.tail_age = age if 1 <= age <= c.tail_length else 0
                term.tail_start = plan.states[hp]
                nt = s.neighbour_targets[j]
                first = H - age  # our step index (0-based from k+1) where the tail begins, minus 1
                start = max(0, first)
                tt = nt[start : start + c.tail_length]
                if tt.shape[0] < c.tail_length:
                    tt = np.vstack([tt, np.repeat(nt[-1:], c.tail_length - tt.shape[0], axis=0)])
                term.tail_target = tt
            terms.append(term)

        u_lo = np.full((H, 2), -model.u_max)
        u_hi = np.full((H, 2), model.u_max)
        rate_limited = reconfigure and self._prev_inputs is not None
        if rate_limited:
            assert self._prev_inputs is not None and self._prev_step is not None
            shift = s.k - self._prev_step
            prev = self._prev_inputs[shift:]
            n = min(prev.shape[0], H)
            u_lo[:n] = np.maximum(u_lo[:n], prev[:n] - c.mu)
            u_hi[:n] = np.minimum(u_hi[:n], prev[:n] + c.mu)

        data = QpData(x, s.target, u_lo, u_hi, terms, c.d_min)
        qp.update(data)
        result = qp.solve(x)
        if result.ok:
            return self._commit(
                s.k,
                result.states,
                result.inputs,
                Problem.P3 if reconfigure else Problem.P1,
                "solved",
                t0,
                result.iterations,
                rate_limited,
                ages,
                result.max_slack,
            )
        self.qp_failures += 1
        if self._prev_inputs is not None and self._prev_step is not None:
            states, inputs, _ = shifted(model, x, self._prev_inputs, s.k - self._prev_step, H)
        else:
            states, inputs = braking_rollout(model, x, H)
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
    ) -> Decision:
        if not (np.all(np.isfinite(states)) and np.all(np.isfinite(inputs))):
            raise AssertionError("a non-finite plan reached commit")
        self._prev_step, self._prev_states, self._prev_inputs = k, states, inputs
        return Decision(
            applied=inputs[0].copy(),
            states=states,
            inputs=inputs,
            problem=problem,
            status=status,
            solve_ms=(time.perf_counter() - t0) * 1e3,
            iterations=iterations,
            rate_limited=rate_limited,
            ages=ages,
            max_slack=max_slack,
        )

    def release_failsafe(self) -> None:
        self.failsafe_latched = False


def _inactive(horizon: int) -> NeighbourTerm:
    z = np.zeros((horizon, NX))
    return NeighbourTerm(z, np.zeros(NX), np.zeros((horizon, 2)), np.zeros(horizon), active=False)
