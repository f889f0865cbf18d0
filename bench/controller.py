"""Per-step controller cost on the real code path: PIQP's solve against everything else.

A synthetic closed loop with the model, weights and ``d_min`` of the paper scenario, flown by a
real :class:`agents.vehicle.VehicleNode` (vehicle 1 of a generated scenario with ``N``
neighbours and horizon ``H``): our vehicle starts 3 m from its slot while the reference point
moves at 1 m/s; the ``N`` neighbours sit on a ring around our slot that closes from 9 m to 5.5 m
over the first 8 s (the first one on our way in, so the collision rows bind for a while) and
wobble slowly (0.6 m, period 6 s). Each step the node receives every neighbour's plan (its true
future states) as a decoded :class:`bus.messages.PlanMsg` on the fast channel (made at the
previous step) and on the slow one (made 5 steps earlier), then runs
:meth:`VehicleNode.control` (fault detector, situation, :meth:`Controller.step`: alignment,
tubes, rate box, ``DrhcQp.update``, PIQP, plan extraction, telemetry) and the plan is encoded
(:func:`bus.codec.encode`), as the runtime does before publishing it. The plant integrates the
applied input.

Problem 1: every neighbour heard on the fast channel (plans of age 1); Algorithm 2 keeps its
certificate there too (the 19f input box, the 19f tube of each plan's age, hardened rows).
Problem 3: neighbour 0's fast channel is silent (the detector's grace period is over
before step 0), so the node uses its slow-channel plan at age 5 with a tail of length
``L = min(10, H)``, tube margins, and the rate limit 19f (``mu = 0.3``) on the input box. Every
neighbour's plans then say they were made under 19f (their ``r`` flag: they reconfigured too),
so each gets the 19f tube of its plan's age, as in Problem 1.

Timed per step: the whole step (``control`` + ``encode``), the wall time inside PIQP's solve
call (``Decision.solver_ms``) and the controller's own step (``Decision.solve_ms``). Overhead is
the whole step minus the solve. Each QP solved is also solved by the reference solver (Clarabel)
right after the timed step (interleaved, untimed for the step), and its objective compared to
PIQP's.
"""

from __future__ import annotations

import gc
import math
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from rich.table import Table

from agents.dynamics import NX
from agents.mission import mission_for
from agents.scenario import Scenario, load_scenario, parse_scenario
from agents.vehicle import StepOutput, VehicleNode
from bench.qp_reference import relative_gap, solve_reference
from bench.stats import median, ms, p99
from bus.codec import encode
from bus.messages import Channel, PlanMsg

FloatArray = npt.NDArray[np.float64]

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_triangle.toml"
TAIL_LENGTH = 10  # L, steps (the paper scenario's max_age; min(L, H) is used)
TAIL_AGE = 5  # a, steps: age of the faulty neighbour's plan (slow-channel delay)
RATE = 0.3  # m/s^2: mu of the paper scenario (rate limit 19f, tube growth)
RING = 5.5  # m: neighbour slots around ours, once the formation has closed
RING_START = 9.0  # m: the ring's radius at the start
RING_CLOSE = 8.0  # s: the ring closes linearly from RING_START to RING over this time
WOBBLE = 0.6  # m: amplitude of the neighbours' slow motion around their slots
WOBBLE_PERIOD = 6.0  # s
START = np.array([0.0, -3.0, 1.0, 0.0])  # our initial state (m, m/s), the slot is at the origin
REF_VELOCITY = np.array([1.0, 0.0])  # m/s
ME = 1  # our vehicle id; neighbour j (0-based) has id j + 2
SEQ_OFFSET = 1000  # neighbours' plan seq = step + SEQ_OFFSET (one plan per step)
DETECTOR_HEADSTART = 1.0  # s: the detector's grace period starts this long before step 0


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
    """Timings (s) of the timed steps (all steps after ``warmup``) and the reference check."""

    case: Case
    steps: int
    warmup: int  # leading steps excluded from the timings (the first one runs PIQP's setup)
    step_s: list[float] = field(default_factory=list)  # control + encode wall time per step
    solve_s: list[float] = field(default_factory=list)  # wall time inside PIQP's solve call(s)
    piqp_update_s: list[float] = field(default_factory=list)  # inside PIQP's update call(s)
    controller_s: list[float] = field(default_factory=list)  # Controller.step wall time
    piqp_solve_s: list[float] = field(default_factory=list)  # PIQP's own update + solve time
    ref_s: list[float] = field(default_factory=list)  # Clarabel setup + solve wall time
    step_solved: list[bool] = field(default_factory=list)  # PIQP solved, per timed step
    gaps: list[float] = field(default_factory=list)  # relative objective gap, both solved
    piqp_solved: int = 0
    ref_solved: int = 0
    statuses: dict[str, int] = field(default_factory=dict)
    problems: Counter[str] = field(default_factory=Counter)  # what the controller solved
    replay_mismatches: int = 0  # steps where the reference flight did not repeat the timed one

    @property
    def overhead_s(self) -> list[float]:
        """Everything but PIQP's solve, per timed step (s)."""
        return [t - s for t, s in zip(self.step_s, self.solve_s, strict=True)]

    @property
    def python_s(self) -> list[float]:
        """Controller.step outside PIQP (alignment, tubes, QP vectors, checks, extraction), s."""
        return [
            c - s - u
            for c, s, u in zip(self.controller_s, self.solve_s, self.piqp_update_s, strict=True)
        ]

    @property
    def node_s(self) -> list[float]:
        """The step outside Controller.step (detector, situation, messages, encode), s."""
        return [t - c for t, c in zip(self.step_s, self.controller_s, strict=True)]

    @property
    def overhead_ratios(self) -> list[float]:
        """Overhead over solve, per timed step (paired: both from the same step)."""
        return [o / s for o, s in zip(self.overhead_s, self.solve_s, strict=True) if s > 0]

    @property
    def max_gap(self) -> float:
        return max(self.gaps) if self.gaps else float("nan")

    def solved_only(self) -> tuple[list[float], list[float]]:
        """Step and reference times of the timed steps PIQP solved."""
        keep = self.step_solved
        steps = [t for t, ok in zip(self.step_s, keep, strict=True) if ok]
        refs = [t for t, ok in zip(self.ref_s, keep, strict=False) if ok]
        return steps, refs

    @property
    def ratio(self) -> float:
        """Reference median over the step median (> 1: the whole PIQP step is faster than a
        cold reference solve)."""
        return median(self.ref_s) / median(self.step_s)


def paper_scenario() -> Scenario:
    return load_scenario(SCENARIO)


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

    def direction(self, j: int) -> FloatArray:
        return np.array([math.cos(self.angles[j]), math.sin(self.angles[j])])

    def reference(self, steps: FloatArray) -> FloatArray:
        """States of the reference point at absolute steps (n,)."""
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

    def neighbour(self, j: int, steps: FloatArray) -> FloatArray:
        """Neighbour ``j``'s true states at absolute steps (n,)."""
        t = steps * self.dt
        w, ph = self.omega, self.phases[j]
        radius, rate = self._ring(t)
        u = self.direction(j)
        out = self.reference(steps)
        out[:, :2] += radius[:, None] * u
        out[:, 2:] += rate[:, None] * u
        out[:, 0] += WOBBLE * np.sin(w * t + ph)
        out[:, 1] += WOBBLE * np.cos(w * t + ph)
        out[:, 2] += WOBBLE * w * np.cos(w * t + ph)
        out[:, 3] -= WOBBLE * w * np.sin(w * t + ph)
        return out


def case_scenario(case: Case, base: Scenario | None = None) -> Scenario:
    """The paper scenario with horizon ``H`` and our vehicle 1 linked to ``N`` neighbours
    (2..N+1, linked in a ring among themselves so each has two neighbours), the formation being
    the closed ring, no fault script: the bench feeds the node itself."""
    if case.problem not in ("P1", "P3"):
        raise ValueError(f"unknown problem {case.problem!r}")
    if case.n_neighbours < 2:
        raise ValueError("a vehicle needs at least two neighbours")
    data: dict[str, Any] = (base or paper_scenario()).to_dict()
    N = case.n_neighbours
    dt = float(data["timing"]["dt"])
    scene = _Scene(N, dt)
    ids = [j + 2 for j in range(N)]
    vehicles = [{"id": ME, "position": list(START[:2]), "velocity": list(START[2:])}]
    for j, vid in enumerate(ids):
        x = scene.neighbour(j, np.zeros(1))[0]
        vehicles.append({"id": vid, "position": list(x[:2]), "velocity": list(x[2:])})
    pairs = {(ME, vid) for vid in ids}
    pairs |= {tuple(sorted((ids[j], ids[(j + 1) % N]))) for j in range(N)}  # type: ignore[misc]
    slots = {str(ME): [0.0, 0.0]} | {
        str(vid): list(RING * scene.direction(j)) for j, vid in enumerate(ids)
    }
    data.update(
        name=f"bench_{case.problem}_H{case.horizon}_N{N}",
        algorithm="reconfigurable",
        vehicles=vehicles,
        links=[{"between": list(p)} for p in sorted(pairs)],
        formations=[{"at": 0.0, "slots": slots}],
        faults=[],
    )
    data["timing"] = {**data["timing"], "horizon": case.horizon}
    data["target"] = {"position": [0.0, 0.0], "velocity": list(REF_VELOCITY)}
    return parse_scenario(data, f"<bench {case.label}>")


def _plan(scene: _Scene, j: int, step: int, horizon: int, rate_limited: bool) -> PlanMsg:
    """Neighbour ``j``'s plan made at ``step``: its true states at ``step..step+H``, its ``r``
    flag ``rate_limited``."""
    states = scene.neighbour(j, np.arange(step, step + horizon + 1, dtype=np.float64))
    states.setflags(write=False)  # as decoded plans are
    return PlanMsg(
        sender=j + 2,
        boot=2000 + j,
        seq=step + SEQ_OFFSET,
        step=step,
        sent_at=step * scene.dt,
        states=states,
        inputs=np.zeros((horizon, 2)),
        rate_limited=rate_limited,
    )


def _fly(
    case: Case, steps: int, base: Scenario | None
) -> Iterator[tuple[VehicleNode, StepOutput, float]]:
    """The synthetic closed loop: per step, the node, its step's output and the wall time (s)
    of ``control`` + ``encode`` (deterministic apart from that time: no solve budget)."""
    scenario = case_scenario(case, base)
    mission = mission_for(scenario, ME)
    dt, H = mission.dt, case.horizon
    node = VehicleNode(mission, boot=1000 + ME, start=-DETECTOR_HEADSTART)
    scene = _Scene(case.n_neighbours, dt)
    faulty = {0} if case.problem == "P3" else set()
    # Problem 3: every neighbour reconfigured too, its plans made under (19f) (the costlier
    # case: each gets the 19f tube of its plan's age); Problem 1: nobody rate-limited
    rated = case.problem == "P3"
    x = START.copy()
    clock = time.perf_counter
    for k in range(steps):
        now = k * dt
        node.begin_step(k, now)
        for j in range(case.n_neighbours):  # what the channels release by t_k (untimed)
            if j not in faulty:
                node.on_plan(Channel.FAST, j + 2, _plan(scene, j, k - 1, H, rated), now)
            node.on_plan(Channel.SLOW, j + 2, _plan(scene, j, k - TAIL_AGE, H, rated), now)

        t0 = clock()
        out = node.control(k, now, x)
        encode(out.plan)
        wall = clock() - t0

        yield node, out, wall
        x = mission.model.step(x, out.decision.applied)


def _check_reference(result: CaseResult, node: VehicleNode, timed: bool) -> None:
    """Solve the QP the node solved last with Clarabel; record its time and the gap."""
    qp, res = node.controller.last_qp, node.controller.last_result
    if qp is None or res is None:
        return
    ref = solve_reference(qp.problem())
    result.ref_solved += ref.solved
    if timed:
        result.ref_s.append(ref.wall_time)
    if res.status == "solved" and ref.solved:
        result.gaps.append(relative_gap(res.objective, ref.objective))


def run_case(
    case: Case,
    steps: int,
    base: Scenario | None = None,
    warmup: int = 1,
    reference: bool = True,
    interleaved: bool = False,
) -> CaseResult:
    """Fly the synthetic closed loop for ``steps`` steps through a real ``VehicleNode`` and time
    every step after ``warmup``. With ``reference``, every QP is cross-checked with Clarabel:
    by default in a second, untimed flight of the same (deterministic) loop, so that the
    reference solver does not sit between the timed steps; ``interleaved`` solves it right
    after each timed step instead (a cache-cold regime: the step then pays for the reference
    solver's traffic)."""
    result = CaseResult(case, steps, warmup)
    applied = []
    gc.collect()
    for k, (node, out, wall) in enumerate(_fly(case, steps, base)):
        d = out.decision
        res = node.controller.last_result
        applied.append(d.applied)
        result.problems[d.problem.value] += 1
        status = res.status if res is not None else d.status
        result.statuses[status] = result.statuses.get(status, 0) + 1
        piqp_solved = res is not None and res.status == "solved"
        result.piqp_solved += piqp_solved
        if k >= warmup:
            result.step_s.append(wall)
            result.solve_s.append(d.solver_ms / 1e3)
            result.piqp_update_s.append(d.solver_update_ms / 1e3)
            result.controller_s.append(d.solve_ms / 1e3)
            result.piqp_solve_s.append(res.solve_time if res is not None else 0.0)
            result.step_solved.append(piqp_solved)
        if reference and interleaved:
            _check_reference(result, node, k >= warmup)
    if reference and not interleaved:
        for k, (node, out, _wall) in enumerate(_fly(case, steps, base)):
            if not np.array_equal(out.decision.applied, applied[k]):
                result.replay_mismatches += 1  # the flights differ: the check is not valid
            _check_reference(result, node, k >= warmup)
    return result


def run_controller_bench(
    cases: Sequence[Case],
    steps: int,
    warmup: int = 1,
    reference: bool = True,
    interleaved: bool = False,
) -> list[CaseResult]:
    base = paper_scenario()
    return [run_case(c, steps, base, warmup, reference, interleaved) for c in cases]


COLUMNS = (
    "problem",
    "H",
    "N",
    "step\nmed ms",
    "step\np99 ms",
    "solve\nmed ms",
    "solve\np99 ms",
    "overhead\nmed ms",
    "overhead\np99 ms",
    "ovh/solve\nmed",
    "ovh/solve\np99",
    "PIQP upd\nmed ms",
    "ctl Py\nmed ms",
    "node+enc\nmed ms",
    "obj.\ngap",
    "solved\nPIQP/ref/all",
)
"""Columns of table 1: overhead = step - solve = PIQP upd (PIQP's update call: vectors and the
G values, with its re-equilibration) + ctl Py (Controller.step outside PIQP) + node+enc (the
node around the controller, and the plan's encoding); ovh/solve is the per-step ratio."""


def _ratio(value: float) -> str:
    return f"{value:.2f}" if np.isfinite(value) else "n/a"


def table_rows(results: Sequence[CaseResult]) -> list[list[str]]:
    rows = []
    for r in results:
        gap = r.max_gap
        L = min(TAIL_LENGTH, r.case.horizon)
        rows.append(
            [
                "Problem 1" if r.case.problem == "P1" else f"Problem 3 (L={L}, a={TAIL_AGE})",
                str(r.case.horizon),
                str(r.case.n_neighbours),
                ms(median(r.step_s)),
                ms(p99(r.step_s)),
                ms(median(r.solve_s)),
                ms(p99(r.solve_s)),
                ms(median(r.overhead_s)),
                ms(p99(r.overhead_s)),
                _ratio(median(r.overhead_ratios)),
                _ratio(p99(r.overhead_ratios)),
                ms(median(r.piqp_update_s)),
                ms(median(r.python_s)),
                ms(median(r.node_s)),
                f"{gap:.1e}" if np.isfinite(gap) else "n/a",
                f"{r.piqp_solved}/{r.ref_solved}/{r.steps}",
            ]
        )
    return rows


def controller_table(results: Sequence[CaseResult]) -> Table:
    steps = results[0].steps if results else 0
    warmup = results[0].warmup if results else 0
    table = Table(
        title=f"1. Per-step controller QP on the real path (VehicleNode.control + encode of the "
        f"plan): PIQP's solve vs everything else (overhead = PIQP update + controller Python + "
        f"node and encode), objective checked against Clarabel: {steps} closed-loop steps, "
        f"first {warmup} not timed; Problem 3: tail at age {TAIL_AGE}, rate limit mu = {RATE}",
        title_justify="left",
    )
    for i, name in enumerate(COLUMNS):
        table.add_column(name, justify="left" if i == 0 else "right")
    for row in table_rows(results):
        table.add_row(*row)
    return table


def unsolved_notes(results: Sequence[CaseResult]) -> list[str]:
    """One line per case with steps PIQP did not solve (or where the controller did not solve
    the intended problem): the statuses, the problems, and the step median over the solved
    steps only (the table's timings include every timed step)."""
    notes = []
    for r in results:
        intended = r.problems.get(r.case.problem, 0)
        if r.replay_mismatches:
            notes.append(
                f"{r.case.label}: the reference flight differed from the timed one on "
                f"{r.replay_mismatches} steps (objective gaps not comparable)"
            )
        if r.piqp_solved == r.steps and intended == r.steps:
            continue
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(r.statuses.items()))
        problems = ", ".join(f"{k} {v}" for k, v in sorted(r.problems.items()))
        steps, refs = r.solved_only()
        notes.append(
            f"{r.case.label}: {statuses}; problems {problems}; solved steps only: step median "
            f"{ms(median(steps))} ms, reference median {ms(median(refs))} ms"
        )
    return notes
