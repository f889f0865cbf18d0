"""A recorded run as a timeline for the dashboard (``fleet replay``): the rows of a run folder's
``telemetry.jsonl`` grouped by step, and its ``events.jsonl``, played into a
:class:`orchestrator.fleet_state.FleetState` up to any step. Pure: no clock, no terminal
(:mod:`orchestrator.replay_screen` is the terminal side).

A row of the file lacks what the bus message had but the dashboard does not need (the boot,
the message counters): it is rebuilt with boot 0 and no counters, so restarts show from the
events, not from a new boot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.scenario import Scenario, load_scenario
from bus.messages import TelemetryMsg, VehicleMode
from orchestrator.fleet_state import FleetState
from orchestrator.recorder import EVENTS_FILE
from orchestrator.results import TELEMETRY_FILE
from orchestrator.run_folder import SCENARIO_FILE, RunFolderError, read_jsonl

__all__ = ["Replay", "telemetry_of_row"]


def telemetry_of_row(row: dict[str, Any]) -> TelemetryMsg:
    """The :class:`TelemetryMsg` of one ``telemetry.jsonl`` row (boot 0, no counters)."""
    return TelemetryMsg(
        sender=int(row["vehicle"]),
        boot=0,
        step=int(row["step"]),
        t=float(row["t"]),
        state=np.array([np.nan if v is None else v for v in row["state"]], dtype=np.float64),
        applied=np.array([np.nan if v is None else v for v in row["applied"]], dtype=np.float64),
        mode=VehicleMode(row["mode"]),
        faulty_neighbours=tuple(int(j) for j in row.get("faulty_neighbours", ())),
        lost_neighbours=tuple(int(j) for j in row.get("lost_neighbours", ())),
        info_age={int(j): int(a) for j, a in row.get("info_age", {}).items()},
        solve_ms=float(row.get("solve_ms") or 0.0),
        qp_status=str(row.get("qp_status", "")),
        fast_ok=bool(row.get("fast_ok", True)),
        slow_ok=bool(row.get("slow_ok", True)),
        deadline_misses=int(row.get("deadline_misses", 0)),
        qp_failures=int(row.get("qp_failures", 0)),
        step_late_ms=float(row.get("step_late_ms") or 0.0),
        problem=str(row.get("problem") or "P1"),
    )


def _event_text(event: dict[str, Any]) -> str:
    vehicle = event.get("vehicle")
    words = [str(event.get("kind", "event"))]
    if vehicle is not None:
        words.append(f"vehicle {vehicle}")
    if event.get("source"):
        words.append(f"({event['source']})")
    return " ".join(words)


@dataclass(frozen=True)
class Replay:
    """A run folder's rows by step (``steps[k]``: the rows of step ``k``, by vehicle) and its
    events (time order); :meth:`state_at` is the dashboard state after step ``k``."""

    scenario: Scenario
    steps: tuple[tuple[TelemetryMsg, ...], ...]
    events: tuple[dict[str, Any], ...]

    @classmethod
    def from_folder(cls, folder: Path) -> Replay:
        """Read ``folder`` (a ``fleet sim``/``live`` folder or a case of ``fleet compare``)."""
        folder = Path(folder)
        for name in (SCENARIO_FILE, TELEMETRY_FILE):
            if not (folder / name).is_file():
                raise RunFolderError(f"{folder} has no {name} (a run folder of the current fleet)")
        scenario = load_scenario(folder / SCENARIO_FILE)
        try:
            rows = [telemetry_of_row(r) for r in read_jsonl(folder / TELEMETRY_FILE)]
        except (KeyError, TypeError, ValueError) as exc:
            raise RunFolderError(f"{folder / TELEMETRY_FILE}: a row lacks {exc}") from None
        rows = [r for r in rows if 0 <= r.step < scenario.steps]
        count = 1 + max((r.step for r in rows), default=-1)
        by_step: list[list[TelemetryMsg]] = [[] for _ in range(count)]
        for row in sorted(rows, key=lambda r: (r.step, r.sender)):
            by_step[row.step].append(row)
        events_path = folder / EVENTS_FILE
        events = read_jsonl(events_path) if events_path.is_file() else []
        events.sort(key=lambda e: float(e.get("t", 0.0)))
        return cls(scenario, tuple(tuple(s) for s in by_step), tuple(events))

    @property
    def duration(self) -> float:
        """s from step 0 to the last recorded step."""
        return max(len(self.steps) - 1, 0) * self.scenario.timing.dt

    def step_of(self, t: float) -> int:
        """The last recorded step at or before ``t`` (s), within ``[0, steps - 1]``."""
        k = int(np.floor(t / self.scenario.timing.dt + 1e-9))
        return min(max(k, 0), max(len(self.steps) - 1, 0))

    def state_at(self, k: int) -> FleetState:
        """The dashboard state after the rows of steps ``0 .. k`` and the events up to
        ``k dt``."""
        state = FleetState.from_scenario(self.scenario)
        self.advance(state, -1, k)
        return state

    def advance(self, state: FleetState, done: int, k: int) -> None:
        """Play steps ``done + 1 .. k`` into ``state`` (which has played ``0 .. done``)."""
        dt = self.scenario.timing.dt
        t_done = done * dt if done >= 0 else -math.inf  # events before step 0 come with it
        t_to = k * dt
        pending = [e for e in self.events if t_done < float(e.get("t", 0.0)) <= t_to + 1e-9]
        for step in range(done + 1, k + 1):
            t = step * dt
            while pending and float(pending[0].get("t", 0.0)) <= t + 1e-9:
                event = pending.pop(0)
                state.log(float(event.get("t", 0.0)), str(event.get("kind")), _event_text(event))
            for row in self.steps[step] if step < len(self.steps) else ():
                state.on_telemetry(row)
