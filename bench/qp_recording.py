"""Record the QP sequence of a real closed-loop run, as pure data.

:func:`record_run` flies a scenario on the deterministic lockstep runner
(:func:`orchestrator.sim.run_sim`) and captures, for every solve of every vehicle, the QP that
``agents.qp.DrhcQp`` hands to PIQP (``DrhcQp.problem()`` right before ``solve()``), tagged
with the vehicle, the step, the problem kind and the solver instance (sequence) it belongs to.
Nothing in ``agents/`` is modified: for the duration of the call only, three methods are wrapped
(``VehicleNode.control`` to know the vehicle and the step, ``Controller.step`` to know the
situation, ``DrhcQp.solve`` to capture the data) and restored afterwards, also on an exception.

Problem kinds: ``"P1"`` (Problem 1: no reconfiguration), ``"P3"`` (Problem 3: reconfigured, the
vehicle sees a faulty or lost neighbour or its own fast channel failed: tubes, tails, the rate
box), ``"FS"`` (the failsafe QP: stop at a rest point). The kind of a solve is decided the way
``Controller.step`` decides it and checked against the controller's decision whenever the solve
succeeded.

A *sequence* is what one ``DrhcQp`` instance solved, in order: its sparsity pattern is fixed,
which is what a warm (update-only) solver needs. Units: positions m, velocities m/s, inputs
m/s^2, the objective in the QP's own (unitless) cost scale.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from agents.controller import Controller, Decision, Situation
from agents.qp import DrhcQp
from agents.qp_data import FaultKind, QpResult, QpStructure
from agents.qp_problem import QpProblem
from agents.scenario import Algorithm, Scenario, load_scenario
from agents.vehicle import StepOutput, VehicleNode
from orchestrator.sim import run_sim

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_triangle.toml"
KINDS = ("P1", "P3", "FS")


@dataclass(frozen=True, slots=True)
class RecordedQp:
    """One QP as PIQP received it, plus what PIQP returned in the run.

    ``problem`` is in PIQP's form (``bench.qp_reference``): ``min 0.5 z'Pz + c'z`` s.t.
    ``A z = b``, ``h_l <= G z <= h_u``, ``x_l <= z <= x_u``, with ``P`` the full symmetric
    matrix (CSC copies, the caller owns them). ``states`` are the indices of the predicted-state
    variables (own ``x_1..x_H`` and every tail ``y_1..y_L``): exactly the variables the dynamics
    equalities determine from the others, so ``A[:, states]`` is square and invertible.
    """

    vehicle: int
    step: int  # control step k (t = k dt)
    kind: str  # "P1", "P3" or "FS"
    sequence: int  # index of the DrhcQp instance that solved it, unique within a recording
    structure: QpStructure
    problem: QpProblem
    states: IntArray  # (n_eq,) indices of the dependent (state) variables of z
    run_status: str  # DrhcQp's status in the run ("solved", ...)
    run_objective: float  # PIQP's primal objective in the run
    run_iterations: int  # PIQP's iterations in the run

    @property
    def horizon(self) -> int:
        return self.structure.horizon


@dataclass(frozen=True, slots=True)
class Recording:
    """All QPs of one run, in solve order."""

    scenario: str  # scenario name
    algorithm: str
    horizon: int  # H, steps
    steps: int  # control steps of the run
    dt: float  # s
    qps: tuple[RecordedQp, ...]
    wall_s: float  # s, wall time of the recorded run (recording overhead included)

    def count(self, kind: str) -> int:
        return sum(q.kind == kind for q in self.qps)

    def sequences(self, kind: str | None = None) -> dict[tuple[int, int, str], list[RecordedQp]]:
        """The QPs grouped by ``(vehicle, sequence, kind)`` in solve order (one solver
        instance's history restricted to one kind), optionally only those of ``kind``."""
        out: dict[tuple[int, int, str], list[RecordedQp]] = {}
        for q in self.qps:
            if kind is None or q.kind == kind:
                out.setdefault((q.vehicle, q.sequence, q.kind), []).append(q)
        return out


@dataclass
class _Context:
    """What the wrappers know while the runner calls into the vehicles."""

    vehicle: int | None = None
    step: int | None = None
    controller: Controller | None = None
    reconfigure: bool = False
    pending: list[int] = field(default_factory=list)  # indices of this step's normal-QP solves
    qps: list[RecordedQp] = field(default_factory=list)
    instances: dict[int, tuple[DrhcQp, int, IntArray]] = field(default_factory=dict)


def state_indices(qp: DrhcQp) -> IntArray:
    """Indices of the state variables of ``qp``'s decision vector (``x_1..x_H`` and every tail
    ``y_1..y_L``), in the order of ``qp``'s equality rows."""
    parts = [np.arange(qp.layout.x_index(1), qp.layout.x_index(qp.H) + 4)]
    for slot in range(len(qp.structure.tails)):
        first = qp.layout.y_index(slot, 1)
        parts.append(np.arange(first, qp.layout.y_index(slot, qp.L) + 4))
    return np.concatenate(parts).astype(np.int64)


@contextmanager
def _recording_hooks(ctx: _Context) -> Iterator[None]:
    """Wrap ``VehicleNode.control``, ``Controller.step`` and ``DrhcQp.solve`` while inside."""
    orig_control = VehicleNode.control
    orig_step = Controller.step
    orig_solve = DrhcQp.solve

    def control(
        self: VehicleNode, k: int, now: float, x: FloatArray, step_late_ms: float = 0.0
    ) -> StepOutput:
        ctx.vehicle, ctx.step = self.vid, k
        try:
            return orig_control(self, k, now, x, step_late_ms)
        finally:
            ctx.vehicle = ctx.step = None

    def step(self: Controller, x: FloatArray, s: Situation) -> Decision:
        c = self.config
        ctx.controller = self
        ctx.reconfigure = c.algorithm == Algorithm.RECONFIGURABLE and bool(
            s.faulty or s.lost or s.own_fault
        )
        ctx.pending = []
        try:
            decision = orig_step(self, x, s)
        finally:
            ctx.controller = None
        solved = decision.problem.value in ("P1", "P3") and decision.status.startswith("solved")
        if solved and ctx.pending:
            kind = ctx.qps[ctx.pending[-1]].kind
            if kind != decision.problem.value:
                raise AssertionError(f"recorded {kind}, controller says {decision.problem}")
        return decision

    def solve(self: DrhcQp, x0: FloatArray, fault: FaultKind | None = None) -> QpResult:
        problem = self.problem()
        result = orig_solve(self, x0, fault)
        controller = ctx.controller
        if controller is None or ctx.vehicle is None or ctx.step is None:
            return result  # a solve outside a vehicle's control step: not part of the run
        entry = ctx.instances.get(id(self))
        if entry is None:
            entry = ctx.instances[id(self)] = (self, len(ctx.instances), state_indices(self))
        if self is controller._failsafe_qp:
            kind = "FS"
        else:
            kind = "P3" if ctx.reconfigure else "P1"
            ctx.pending.append(len(ctx.qps))
        ctx.qps.append(
            RecordedQp(
                vehicle=ctx.vehicle,
                step=ctx.step,
                kind=kind,
                sequence=entry[1],
                structure=self.structure,
                problem=problem,
                states=entry[2],
                run_status=result.status,
                run_objective=result.objective,
                run_iterations=result.iterations,
            )
        )
        return result

    setattr(VehicleNode, "control", control)  # noqa: B010 (a method swap, restored below)
    setattr(Controller, "step", step)  # noqa: B010
    setattr(DrhcQp, "solve", solve)  # noqa: B010
    try:
        yield
    finally:
        setattr(VehicleNode, "control", orig_control)  # noqa: B010
        setattr(Controller, "step", orig_step)  # noqa: B010
        setattr(DrhcQp, "solve", orig_solve)  # noqa: B010


def variant(
    scenario: Scenario,
    *,
    algorithm: Algorithm | str | None = None,
    horizon: int | None = None,
    steps: int | None = None,
) -> Scenario:
    """``scenario`` with another algorithm, horizon ``H`` (steps) and/or run length (steps)."""
    out = scenario if algorithm is None else scenario.with_algorithm(algorithm)
    timing = out.timing
    if horizon is not None:
        timing = replace(timing, horizon=int(horizon))
    if steps is not None:
        timing = replace(timing, duration=int(steps) * timing.dt)
    return replace(out, timing=timing)


def record_run(
    scenario: Scenario, on_step: Callable[[int, list[StepOutput]], None] | None = None
) -> Recording:
    """Fly ``scenario`` on the simulated runner and record every QP solve of every vehicle."""
    ctx = _Context()
    t0 = time.perf_counter()
    with _recording_hooks(ctx):
        run_sim(scenario, on_step)
    wall = time.perf_counter() - t0
    return Recording(
        scenario=scenario.name,
        algorithm=scenario.algorithm.value,
        horizon=scenario.timing.horizon,
        steps=scenario.steps,
        dt=scenario.timing.dt,
        qps=tuple(ctx.qps),
        wall_s=wall,
    )


def paper_recording(
    horizon: int | None = None, steps: int | None = None, path: Path = SCENARIO
) -> Recording:
    """The recording of ``scenarios/paper_triangle.toml`` flown with Algorithm 2
    (reconfigurable): vehicle 2's fast channel fails at 1 s, so Problem 3 QPs appear on the
    vehicles involved. ``horizon`` (steps) replaces the scenario's H, ``steps`` its duration."""
    scenario = variant(
        load_scenario(path), algorithm=Algorithm.RECONFIGURABLE, horizon=horizon, steps=steps
    )
    return record_run(scenario)


def describe(recording: Recording) -> str:
    """One line: how many QPs of each kind, from how many sequences."""
    parts = []
    for kind in KINDS:
        n = recording.count(kind)
        if n:
            seqs = len(recording.sequences(kind))
            parts.append(f"{kind} {n} QPs in {seqs} sequences")
    return (
        f"{recording.scenario} ({recording.algorithm}), H={recording.horizon}, "
        f"{recording.steps} steps: " + ", ".join(parts)
    )


def _main() -> None:  # pragma: no cover - a manual look at a recording
    for h in (None, 50):
        rec = paper_recording(horizon=h)
        print(describe(rec), f"({rec.wall_s:.1f} s)")
        for key, seq in rec.sequences().items():
            first = seq[0]
            statuses: dict[str, int] = {}
            for q in seq:
                statuses[q.run_status] = statuses.get(q.run_status, 0) + 1
            print(
                f"  vehicle {key[0]} seq {key[1]} {key[2]}: {len(seq)} QPs, steps "
                f"{first.step}..{seq[-1].step}, tails {first.structure.tails}, n={first.problem.n}"
                f", statuses {statuses}"
            )


if __name__ == "__main__":  # pragma: no cover
    _main()
