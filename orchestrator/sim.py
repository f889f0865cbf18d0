"""The simulated-time runner: all vehicles in one process, in lockstep, deterministic.

Each step ``k`` at ``t_k = k dt``: the fault script's actions due at ``k``
(:class:`orchestrator.fault_player.FaultPlayer`) are applied to the channels and processes;
every vehicle takes the payloads its channels release by ``t_k``; then every vehicle solves
(none sees another's step-``k`` plan: the one-step delay of the paper's Remark 1); then all
plans are published and every plant integrates its applied input over ``[t_k, t_k+1)``.
The vehicle code is exactly the live code; only the transport (in-memory) and the clock
(simulated) differ.

The vehicles, their channels and what process faults do to them:
:class:`orchestrator.sim_fleet.SimFleet`.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from agents.scenario import Scenario
from agents.vehicle import StepOutput
from orchestrator.fault_player import FaultPlayer
from orchestrator.run_record import RunRecord
from orchestrator.sim_fleet import SimFleet

__all__ = ["RunRecord", "run_sim"]


def run_sim(
    scenario: Scenario, on_step: Callable[[int, list[StepOutput]], None] | None = None
) -> RunRecord:
    """Run ``scenario`` on simulated time; deterministic for a given scenario (and its seed)."""
    wall0 = time.perf_counter()
    dt, ids, steps = scenario.timing.dt, scenario.vehicle_ids, scenario.steps
    fleet = SimFleet(scenario)
    positions = np.empty((steps + 1, len(ids), 2))
    times = np.arange(steps + 1, dtype=np.float64) * dt
    record = RunRecord(scenario, "sim", ids, times, positions)
    script = FaultPlayer.of(scenario)
    for k in range(steps):
        fleet.now = now = k * dt
        for action in script.at_step(k):
            record.events.append({"t": now, "kind": action.kind, "vehicle": action.vehicle})
            fleet.apply(action)
        running = fleet.running()
        for n, vid in enumerate(ids):
            positions[k, n] = fleet.states[vid][:2]
        fleet.receive(k)
        outputs = fleet.control(k, running)
        for out in outputs:
            record.telemetry.append(out.telemetry)
            record.problems.append(out.decision.problem.value)
        for row in fleet.idle(k):
            record.telemetry.append(row)
            record.problems.append(row.problem)
        if on_step is not None:
            on_step(k, outputs)
    for n, vid in enumerate(ids):
        positions[steps, n] = fleet.states[vid][:2]
    record.messages, record.rejected_by_reason = fleet.close()
    record.wall_s = time.perf_counter() - wall0
    return record
