"""The controller's data: its configuration, one step's situation, its decision.

Units SI (m, m/s, m/s^2, s); steps are integers on the fleet's grid. The controller that uses
them is :mod:`agents.controller`; what each step does: ``docs/controller.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from agents.algorithm import Algorithm
from agents.dynamics import DiscreteModel
from agents.planes import PlaneStart
from agents.qp_data import QpResult, QpWeights, SolverFault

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
    planes: PlaneStart | None = None  # Algorithm 2 only: agreed separating planes replace the
    # healthy neighbours' tube rows (agents.planes); None: off


@dataclass(frozen=True, slots=True)
class HeldPlan:
    """A neighbour plan as the controller needs it."""

    step: int  # m
    states: FloatArray  # (H+1, 4)
    rate_limited: bool | None = None  # the plan's ``r`` flag: its sender obeyed (19f) making it
    # (None: not known; a reconfiguring vehicle then assumes it did, see ``Controller.step``)
    acks: tuple[int, ...] | None = None  # the steps of the planes its sender holds with us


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
    """What one step decided: the input to apply, the plan to publish, and how it came about."""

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
    planes: dict[int, tuple[int, ...]] | None = None  # neighbour -> steps of the planes held
