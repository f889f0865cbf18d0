"""Solver failure and overrun: injected on one vehicle of paper_triangle in the
simulated runner, for 1, 5 and 20 consecutive steps.

Defined behaviour: a refused solve (failure status, iteration limit, NaN in the solution, a solve
slower than its budget) is never applied nor published. The vehicle follows the shifted last
solved plan (problem ``fallback``, plan marked ``degraded``), and once that plan has run out
(``H`` = 20 steps after it was made) the failsafe (braking here: the failsafe QP is faulted too).
The first step after the fault solves normally again. The degraded state is in the telemetry
(``problem``, ``qp_status``, ``mode``) and on the dashboard.
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console

import orchestrator.sim_fleet as sim_module
from agents.controller import Controller, Problem
from agents.dynamics import braking_input
from agents.mission import Mission, mission_for
from agents.qp import DrhcQp
from agents.qp_data import FaultKind, Neighbours, QpData, QpStructure, SolverFault
from agents.scenario import Scenario, load_scenario
from agents.vehicle import StepOutput
from bus.codec import decode, encode
from bus.messages import PlanMsg, VehicleMode
from orchestrator.dashboard import render
from orchestrator.fleet_state import FleetState, ProcessState
from orchestrator.metrics import distance_stats
from orchestrator.sim import RunRecord, run_sim
from tests import figures
from tests.controller_support import hover_plan, situation
from tests.reliability.link_fault_tools import with_duration

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml"
VICTIM = 1
FIRST = 25  # t = 2.5 s: during the formation change, vehicle 2's fast channel failed
STATUS = {
    FaultKind.STATUS: "piqp_primal_infeasible",
    FaultKind.MAX_ITER: "piqp_max_iter_reached",
    FaultKind.NAN: "non_finite_solution",
    FaultKind.OVERRUN: "overrun",
}
FIGURE_TABLE = "solver faults on vehicle 1 of paper_triangle from k = 25 (sim)"
FIGURE_HEAD = (
    "fault",
    "steps",
    "fallback",
    "failsafe",
    "min distance m",
    "max deviation of vehicle 1 m",
    "first step after",
)


AFTER_S = 3.5  # s flown after the longest fault (20 steps from FIRST): recovery and d_min


@pytest.fixture(scope="module")
def paper() -> Scenario:
    """paper_triangle cut to the longest fault's end plus AFTER_S (8 s of its 12 s)."""
    sc = load_scenario(PAPER)
    return with_duration(sc, round((FIRST + 20) * sc.timing.dt + AFTER_S, 6))


@pytest.fixture(scope="module")
def baseline(paper: Scenario) -> RunRecord:
    return run_sim(paper)


BUDGET_S = 5.0  # s of wall time: far above a real solve (milliseconds) even on a loaded host,
# which a budget of dt (100 ms, a live run's) is not: there a real solve can overrun too


def run_with_fault(paper: Scenario, fault: SolverFault) -> tuple[RunRecord, list[StepOutput]]:
    """Run paper_triangle with ``fault`` injected on VICTIM, under a solve budget of
    :data:`BUDGET_S` that an injected overrun exceeds (its delay set to twice that) and a real
    solve never does; returns the record and VICTIM's step outputs."""
    fault = dataclasses.replace(fault, delay_s=2.0 * BUDGET_S)

    def faulted(scenario: Scenario, vid: int) -> Mission:
        m = mission_for(scenario, vid)
        if vid != VICTIM:
            return m
        ctl = dataclasses.replace(m.controller, solver_fault=fault, solve_budget_s=BUDGET_S)
        return dataclasses.replace(m, controller=ctl)

    outs: list[StepOutput] = []

    def on_step(k: int, outputs: list[StepOutput]) -> None:
        outs.extend(o for o in outputs if o.plan.sender == VICTIM)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sim_module, "mission_for", faulted)
        record = run_sim(paper, on_step)
    return record, outs


def expected_shift(model: Any, x: np.ndarray, solved: PlanMsg, k: int) -> np.ndarray:
    """Inputs (H, 2) of the plan made at ``solved.step`` shifted to step ``k`` from state ``x``,
    extended by braking."""
    H = solved.horizon
    shift = k - solved.step
    out = np.empty((H, 2))
    state = x.copy()
    for t in range(H):
        out[t] = solved.inputs[shift + t] if shift + t < H else braking_input(model, state[2:])
        state = model.step(state, out[t])
    return out


@pytest.mark.parametrize("count", [1, 5, 20])
@pytest.mark.parametrize("kind", list(FaultKind))
def test_injected_solver_fault_follows_the_shifted_plan_then_the_failsafe(
    paper: Scenario, baseline: RunRecord, kind: FaultKind, count: int
) -> None:
    record, outs = run_with_fault(paper, SolverFault.consecutive(kind, FIRST, count))
    model = mission_for(paper, VICTIM).model
    H = paper.timing.horizon
    solved = outs[FIRST - 1].plan  # the last plan solved before the fault
    assert outs[FIRST - 1].decision.status == "solved" and not solved.degraded
    fallbacks = failsafes = 0
    for k in range(FIRST, FIRST + count):
        out = outs[k]
        d, plan, tele = out.decision, out.plan, out.telemetry
        assert plan.degraded and d.degraded, k
        assert d.rejected is not None and not d.rejected.ok, k
        # the published plan is the shifted last solved plan, never the refused solver output
        np.testing.assert_allclose(plan.inputs, expected_shift(model, tele.state, solved, k))
        assert not np.allclose(plan.inputs, d.rejected.inputs, equal_nan=False)
        assert np.all(np.isfinite(plan.states)) and np.all(np.isfinite(plan.inputs))
        # what travels on the wire says so
        assert decode(encode(plan)).degraded  # type: ignore[union-attr]
        if k - solved.step < H:
            fallbacks += 1
            assert d.problem == Problem.FALLBACK and tele.problem == "fallback", k
            assert tele.qp_status == f"fallback:{STATUS[kind]}", k
        else:  # the plan has run out: the failsafe (its QP is faulted too: braking)
            failsafes += 1
            assert d.problem == Problem.FAILSAFE and tele.mode == VehicleMode.FAILSAFE, k
            assert tele.qp_status == f"braking:{STATUS[kind]}", k
            np.testing.assert_allclose(d.applied, braking_input(model, tele.state[2:]))
    assert fallbacks == min(count, H - 1) and failsafes == count - fallbacks
    # right after the fault it solves its own problem again
    after = outs[FIRST + count]
    assert after.decision.status == "solved" and after.decision.problem in (Problem.P1, Problem.P3)
    assert not after.plan.degraded
    assert all(not o.plan.degraded for o in outs[FIRST + count :])
    stats = distance_stats(record.ids, record.positions, paper.safety.d_min)
    assert stats.steps_below_d_min == 0 and stats.min_distance >= paper.safety.d_min
    last = outs[-1].telemetry
    assert last.qp_failures == count + failsafes  # a failsafe step refuses two solves
    base = distance_stats(baseline.ids, baseline.positions, paper.safety.d_min)
    i = record.ids.index(VICTIM)
    dev = float(np.max(np.linalg.norm(record.positions[:, i] - baseline.positions[:, i], axis=1)))
    figures.record(
        FIGURE_TABLE,
        FIGURE_HEAD,
        [
            kind.value,
            str(count),
            str(fallbacks),
            str(failsafes),
            f"{stats.min_distance:.3f} (no solver fault: {base.min_distance:.3f})",
            f"{dev:.3f}",
            f"k={FIRST + count} {after.decision.problem.value}",
        ],
    )


def test_the_degraded_state_is_on_the_dashboard(paper: Scenario) -> None:
    _, outs = run_with_fault(paper, SolverFault.consecutive("max_iter", FIRST, 20))

    def text_at(k: int) -> str:
        state = FleetState.from_scenario(paper)
        for vid in paper.vehicle_ids:
            state.set_process(vid, ProcessState.RUNNING, 0.0)
        state.on_telemetry(outs[k].telemetry)
        buffer = io.StringIO()
        Console(file=buffer, width=140, color_system=None).print(render(state, paper, width=140))
        line = next(ln for ln in buffer.getvalue().splitlines() if ln.strip().startswith("1 "))
        return line

    assert "fallback:piqp" in text_at(FIRST + 3)
    exhausted = text_at(FIRST + 19)
    assert "failsafe" in exhausted and "braking:piqp" in exhausted
    assert "ok" in text_at(FIRST + 20)


class FakeClock:
    """An injected clock: reads ``now``; ``per_call`` is added on every read."""

    def __init__(self) -> None:
        self.now = 0.0
        self.per_call = 0.0

    def __call__(self) -> float:
        self.now += self.per_call
        return self.now


def test_an_overrun_is_measured_with_the_injected_clock(paper: Scenario) -> None:
    """No fault schedule: the controller's own clock says the solve took longer than dt."""
    m = mission_for(paper, VICTIM)
    clock = FakeClock()
    ctl = Controller(dataclasses.replace(m.controller, solve_budget_s=m.dt), clock=clock)
    plans = {2: hover_plan(m, (10, 0), 0), 3: hover_plan(m, (5, 8.66), 0)}
    x = m.initial_state()
    clock.per_call = 0.001  # 1 ms per read: within the budget
    first = ctl.step(x, situation(m, 1, plans))
    assert first.status == "solved"
    clock.per_call = 0.15  # every read 150 ms later: the solve took longer than dt = 100 ms
    d = ctl.step(m.model.step(x, first.applied), situation(m, 2, plans))
    assert d.problem == Problem.FALLBACK and d.status == "overrun" and d.degraded
    assert d.rejected is not None and d.rejected.status == "overrun"
    assert d.solve_ms > 1e3 * m.dt


def test_no_overrun_without_a_budget(paper: Scenario) -> None:
    """Simulated runs have no budget (wall time is not part of the model): nothing changes."""
    m = mission_for(paper, VICTIM)
    fault = SolverFault.consecutive("overrun", 1, 3)
    ctl = Controller(dataclasses.replace(m.controller, solver_fault=fault))
    plans = {2: hover_plan(m, (10, 0), 0), 3: hover_plan(m, (5, 8.66), 0)}
    d = ctl.step(m.initial_state(), situation(m, 1, plans))
    assert d.status == "solved"


class _SpySolver:
    """Stands in for piqp.SparseSolver: records what would have reached it."""

    def __init__(self, real: Any) -> None:
        self.real = real
        self.calls: list[str] = []
        self.settings = real.settings

    def __getattr__(self, name: str) -> Callable[..., Any]:
        attr = getattr(self.real, name)
        if name in ("setup", "update"):

            def wrapped(*args: Any, **kwargs: Any) -> Any:
                self.calls.append(name)
                return attr(*args, **kwargs)

            return wrapped
        return attr  # type: ignore[no-any-return]


def test_the_assertion_in_front_of_the_solver_stops_a_non_finite_value(
    paper: Scenario, monkeypatch: pytest.MonkeyPatch
) -> None:
    m = mission_for(paper, VICTIM)
    qp = DrhcQp(m.model, m.controller.weights, QpStructure(5, 0))
    spy = _SpySolver(qp.solver)
    qp.solver = spy  # type: ignore[assignment]
    box = np.ones((5, 2))
    good = QpData(np.zeros(4), np.zeros((5, 4)), -box, box, Neighbours.of([], 5), 4.0)
    qp.update(good)
    assert spy.calls == ["setup"]
    bad_target = np.zeros((5, 4))
    bad_target[2, 1] = np.nan
    bad = dataclasses.replace(good, target=bad_target)
    # the data check first ...
    with pytest.raises(ValueError, match="non-finite QP data"):
        qp.update(bad)
    # ... and, were it bypassed, the check of the assembled problem in front of PIQP
    monkeypatch.setattr("agents.qp._require_finite", lambda data: None)
    with pytest.raises(ValueError, match="in front of the solver"):
        qp.update(bad)
    assert spy.calls == ["setup"]  # PIQP never saw the NaN


def test_no_non_finite_value_reaches_the_solver_in_a_faulted_run(
    paper: Scenario, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A whole run with NaN solutions injected: the check in front of PIQP runs before every
    setup/update and never finds a non-finite value (it would raise and stop the run)."""
    checked: list[int] = []
    original = DrhcQp._check_solver_input

    def counting(self: DrhcQp, p: np.ndarray, g: np.ndarray) -> None:
        checked.append(1)
        original(self, p, g)

    monkeypatch.setattr(DrhcQp, "_check_solver_input", counting)
    updates: list[int] = []
    original_update = DrhcQp.update

    def counting_update(self: DrhcQp, data: QpData) -> None:
        updates.append(1)
        original_update(self, data)

    monkeypatch.setattr(DrhcQp, "update", counting_update)
    fault = SolverFault.at("nan", range(20, 60, 3))
    record, outs = run_with_fault(paper, fault)
    assert distance_stats(record.ids, record.positions, paper.safety.d_min).steps_below_d_min == 0
    assert len(checked) == len(updates) >= 3 * paper.steps  # one per vehicle and step
    assert all(np.all(np.isfinite(o.plan.states)) for o in outs)
    assert sum(o.plan.degraded for o in outs) == len(fault.steps)
