"""Per-step controller QP: PIQP (``DrhcQp.update`` + ``solve``) against Clarabel on the same QPs.

A synthetic closed loop, built by hand with the model and weights of the paper scenario: our
vehicle starts 14 m behind its slot and flies to it while the reference point moves at 1 m/s;
``N`` neighbours sit on a 5 m ring around our slot (the first one on our way in, so the collision
rows bind for a while) and wobble slowly (0.6 m, period 6 s). Every step the neighbour
predictions are their true future states aligned like a received plan, the collision normals are
recomputed from our previous plan (as ``Controller`` does), the QP is updated and solved, and the
plant integrates the first input.

Problem 1: plans of age 1, no tube, the full input box. Problem 3: neighbour 0 is faulty, its
plan held at age 5 with a tail of length ``L = 10`` (tube margins from ``agents.tube``), and the
input box tightened around the previous solution's shifted inputs by ``mu`` (rate limit 19f).

Each recorded QP is also solved by the reference solver in the same loop (interleaved, so noise
hits both alike); its objective is compared to PIQP's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
from rich.table import Table

from agents.dynamics import NX, DiscreteModel
from agents.mission import mission_for
from agents.plans import align, shifted
from agents.qp import DrhcQp, NeighbourTerm, QpData, QpStructure, QpWeights
from agents.tube import Tube, support
from bench.qp_reference import relative_gap, solve_reference
from bench.stats import median, ms, p99
from orchestrator.scenario import load_scenario

FloatArray = npt.NDArray[np.float64]

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_triangle.toml"
TAIL_LENGTH = 10  # L, steps
TAIL_AGE = 5  # a, steps: age of the faulty neighbour's plan
RATE = 0.3  # m/s^2: the input box is the previous solution +- RATE (Problem 3)
RING = 5.5  # m: neighbour slots around ours, once the formation has closed
RING_START = 9.0  # m: the ring's radius at the start
RING_CLOSE = 8.0  # s: the ring closes linearly from RING_START to RING over this time
WOBBLE = 0.6  # m: amplitude of the neighbours' slow motion around their slots
WOBBLE_PERIOD = 6.0  # s
START = np.array([0.0, -3.0, 1.0, 0.0])  # our initial state (m, m/s), the slot is at the origin
REF_VELOCITY = np.array([1.0, 0.0])  # m/s


@dataclass(frozen=True, slots=True)
class Case:
    problem: str  # "P1" or "P3"
    horizon: int
    n_neighbours: int

    @property
    def label(self) -> str:
        return f"{self.problem} H={self.horizon} N={self.n_neighbours}"


@dataclass
class CaseResult:
    case: Case
    steps: int
    warmup: int  # leading steps excluded from the timings (the first one runs PIQP's setup)
    step_s: list[float] = field(default_factory=list)  # update + solve wall time per step
    piqp_solve_s: list[float] = field(default_factory=list)  # PIQP's own update + solve time
    ref_s: list[float] = field(default_factory=list)  # Clarabel setup + solve wall time
    step_solved: list[bool] = field(default_factory=list)  # PIQP solved, per timed step
    gaps: list[float] = field(default_factory=list)  # relative objective gap, both solved
    piqp_solved: int = 0
    ref_solved: int = 0
    statuses: dict[str, int] = field(default_factory=dict)

    @property
    def max_gap(self) -> float:
        return max(self.gaps) if self.gaps else float("nan")

    def solved_only(self) -> tuple[list[float], list[float]]:
        """PIQP step and reference times of the timed steps PIQP solved."""
        keep = self.step_solved
        steps = [t for t, ok in zip(self.step_s, keep, strict=True) if ok]
        refs = [t for t, ok in zip(self.ref_s, keep, strict=False) if ok]
        return steps, refs

    @property
    def ratio(self) -> float:
        """Reference median over PIQP step median (> 1: PIQP faster)."""
        return median(self.ref_s) / median(self.step_s)


def paper_setup() -> tuple[DiscreteModel, QpWeights, float]:
    """Model, weights and ``d_min`` of the paper scenario (vehicle 1's mission)."""
    mission = mission_for(load_scenario(SCENARIO), 1)
    c = mission.controller
    return c.model, c.weights, c.d_min


def default_cases(horizons: Sequence[int] = (20, 50), counts: Sequence[int] = (2, 4)) -> list[Case]:
    return [Case(p, h, n) for p in ("P1", "P3") for h in horizons for n in counts]


class _Scene:
    """Analytic trajectories relative to the reference point (our slot is at the point itself):
    the neighbours' slots on a ring closing from ``RING_START`` to ``RING`` m, plus a wobble."""

    def __init__(self, n_neighbours: int, dt: float) -> None:
        self.dt = dt
        self.angles = (
            math.pi / 2
            + math.pi / n_neighbours
            + 2 * math.pi * np.arange(n_neighbours) / n_neighbours
        )
        self.phases = 1.3 * np.arange(n_neighbours)
        self.omega = 2.0 * math.pi / WOBBLE_PERIOD

    def reference(self, steps: FloatArray) -> FloatArray:
        """Our target states at absolute steps (n,): our slot at the moving reference point."""
        t = steps[:, None] * self.dt
        out = np.empty((steps.size, NX))
        out[:, :2] = REF_VELOCITY * t
        out[:, 2:] = REF_VELOCITY
        return out

    def _ring(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Ring radius (m) and its rate (m/s) at times ``t``."""
        frac = np.clip(1.0 - t / RING_CLOSE, 0.0, 1.0)
        rate = np.where(t < RING_CLOSE, -(RING_START - RING) / RING_CLOSE, 0.0)
        return RING + (RING_START - RING) * frac, rate

    def slot(self, j: int, steps: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Neighbour ``j``'s slot offset from ours (n, 2) and its rate (n, 2)."""
        radius, rate = self._ring(steps * self.dt)
        u = np.array([math.cos(self.angles[j]), math.sin(self.angles[j])])
        return radius[:, None] * u, rate[:, None] * u

    def neighbour(self, j: int, steps: FloatArray) -> FloatArray:
        """Neighbour ``j``'s true states at absolute steps (n,)."""
        t = steps * self.dt
        w, ph = self.omega, self.phases[j]
        out = self.neighbour_target(j, steps)
        out[:, 0] += WOBBLE * np.sin(w * t + ph)
        out[:, 1] += WOBBLE * np.cos(w * t + ph)
        out[:, 2] += WOBBLE * w * np.cos(w * t + ph)
        out[:, 3] -= WOBBLE * w * np.sin(w * t + ph)
        return out

    def neighbour_target(self, j: int, steps: FloatArray) -> FloatArray:
        """Neighbour ``j``'s target states (its slot) at absolute steps (n,)."""
        out = self.reference(steps)
        pos, vel = self.slot(j, steps)
        out[:, :2] += pos
        out[:, 2:] += vel
        return out


def _normals(own_prev: FloatArray, pred: FloatArray, x: FloatArray) -> FloatArray:
    """Unit vectors from the neighbour's predicted positions to our previous plan."""
    diff = own_prev[:, :2] - pred[:, :2]
    dist = np.linalg.norm(diff, axis=1, keepdims=True)
    fallback = x[:2] - pred[0, :2]
    fb = fallback / max(float(np.linalg.norm(fallback)), 1e-9)
    return np.asarray(np.where(dist > 1e-6, diff / np.maximum(dist, 1e-9), fb))


def run_case(
    case: Case,
    steps: int,
    setup: tuple[DiscreteModel, QpWeights, float] | None = None,
    warmup: int = 1,
    reference: bool = True,
) -> CaseResult:
    """Fly the synthetic closed loop for ``steps`` steps; time PIQP and (optionally) Clarabel."""
    if case.problem not in ("P1", "P3"):
        raise ValueError(f"unknown problem {case.problem!r}")
    model, weights, d_min = setup if setup is not None else paper_setup()
    H, N = case.horizon, case.n_neighbours
    p3 = case.problem == "P3"
    L = min(TAIL_LENGTH, H)
    structure = QpStructure(H, N, (0,) if p3 else (), L if p3 else 0)
    qp = DrhcQp(model, weights, structure)
    tube = Tube(model, H, np.full(2, RATE))
    scene = _Scene(N, model.dt)
    x = START.copy()
    prev_states: FloatArray | None = None
    prev_inputs: FloatArray | None = None
    result = CaseResult(case, steps, warmup)
    taus = np.arange(1, H + 1)

    for k in range(steps):
        if prev_states is None:
            own_prev = np.tile(x, (H, 1))
            own_prev[:, :2] += taus[:, None] * model.dt * x[2:]
        else:
            own_prev = align(model, prev_states, 1, H)
        terms = []
        for j in range(N):
            faulty = p3 and j == 0
            age = TAIL_AGE if faulty else 1
            m = k - age  # the step the held plan was made at
            plan = scene.neighbour(j, np.arange(m, m + H + 1, dtype=np.float64))
            pred = align(model, plan, age, H)
            normals = _normals(own_prev, pred, x)
            margins = support(tube.over_horizon(age), normals) if faulty else np.zeros(H)
            slot, _ = scene.slot(j, np.array([float(k)]))
            offset = np.array([-slot[0, 0], -slot[0, 1], 0.0, 0.0])  # desired x_me - x_j
            term = NeighbourTerm(pred, offset, normals, margins)
            if faulty:
                term.tail_age = age
                term.tail_start = plan[H]
                first = k + H - age + 1  # absolute step of y_1
                term.tail_target = scene.neighbour_target(
                    j, np.arange(first, first + L, dtype=np.float64)
                )
            terms.append(term)
        u_lo = np.full((H, 2), -model.u_max)
        u_hi = np.full((H, 2), model.u_max)
        if p3 and prev_inputs is not None:
            prev = prev_inputs[1:]
            u_lo[: H - 1] = np.maximum(u_lo[: H - 1], prev - RATE)
            u_hi[: H - 1] = np.minimum(u_hi[: H - 1], prev + RATE)
        target = scene.reference(np.arange(k + 1, k + H + 1, dtype=np.float64))
        data = QpData(x, target, u_lo, u_hi, terms, d_min)

        res, wall = qp.time_solve(data)
        result.statuses[res.status] = result.statuses.get(res.status, 0) + 1
        piqp_solved = res.status == "solved"
        result.piqp_solved += piqp_solved
        if k >= warmup:
            result.step_s.append(wall)
            result.piqp_solve_s.append(res.solve_time)
            result.step_solved.append(piqp_solved)
        if reference:
            ref = solve_reference(qp.matrices())
            result.ref_solved += ref.solved
            if k >= warmup:
                result.ref_s.append(ref.wall_time)
            if piqp_solved and ref.solved:
                result.gaps.append(relative_gap(res.objective, ref.objective))

        if res.ok:
            states, inputs = res.states, res.inputs
        elif prev_inputs is not None:
            states, inputs, _ = shifted(model, x, prev_inputs, 1, H)
        else:
            inputs = np.zeros((H, 2))
            states = model.rollout(x, inputs)
        prev_states, prev_inputs = states, inputs
        x = model.step(x, inputs[0])
    return result


def run_controller_bench(
    cases: Sequence[Case], steps: int, warmup: int = 1, reference: bool = True
) -> list[CaseResult]:
    setup = paper_setup()
    return [run_case(c, steps, setup, warmup, reference) for c in cases]


COLUMNS = (
    "problem",
    "H",
    "N",
    "PIQP step\nmedian ms",
    "PIQP step\np99 ms",
    "PIQP solve\nmedian ms",
    "ref\nmedian ms",
    "ref\np99 ms",
    "ratio\nref/PIQP",
    "max obj.\ngap",
    "solved\nPIQP/ref/steps",
)


def table_rows(results: Sequence[CaseResult]) -> list[list[str]]:
    rows = []
    for r in results:
        gap = r.max_gap
        rows.append(
            [
                "Problem 1"
                if r.case.problem == "P1"
                else f"Problem 3 (L={TAIL_LENGTH}, a={TAIL_AGE})",
                str(r.case.horizon),
                str(r.case.n_neighbours),
                ms(median(r.step_s)),
                ms(p99(r.step_s)),
                ms(median(r.piqp_solve_s)),
                ms(median(r.ref_s)),
                ms(p99(r.ref_s)),
                f"{r.ratio:.2f}" if r.ref_s else "n/a",
                f"{gap:.1e}" if np.isfinite(gap) else "n/a",
                f"{r.piqp_solved}/{r.ref_solved}/{r.steps}",
            ]
        )
    return rows


def controller_table(results: Sequence[CaseResult]) -> Table:
    steps = results[0].steps if results else 0
    warmup = results[0].warmup if results else 0
    table = Table(
        title=f"1. Per-step controller QP, PIQP vs reference (Clarabel): {steps} closed-loop "
        f"steps, first {warmup} not timed; Problem 3: tail L={TAIL_LENGTH} at age {TAIL_AGE}, "
        f"input box = previous +- {RATE}",
        title_justify="left",
    )
    for i, name in enumerate(COLUMNS):
        table.add_column(name, justify="left" if i == 0 else "right")
    for row in table_rows(results):
        table.add_row(*row)
    return table


def unsolved_notes(results: Sequence[CaseResult]) -> list[str]:
    """One line per case with steps PIQP did not solve: the statuses, and the medians over the
    solved steps only (the table's timings include the unsolved steps)."""
    notes = []
    for r in results:
        if r.piqp_solved == r.steps:
            continue
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(r.statuses.items()))
        steps, refs = r.solved_only()
        notes.append(
            f"{r.case.label}: {statuses}; solved steps only: PIQP step median "
            f"{ms(median(steps))} ms, reference median {ms(median(refs))} ms"
        )
    return notes
