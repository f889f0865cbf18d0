"""A run folder read back as a :class:`orchestrator.run_result.RunResult`, and what it needs.

Beside the result files of :mod:`orchestrator.results` (``summary.json``, ``telemetry.jsonl``)
a run folder holds ``scenario.toml`` (the scenario flown: algorithm, fault script and seed as
run) and ``events.jsonl`` (the injected faults; a live run streams it,
:mod:`orchestrator.recorder`). :func:`write_run_inputs` writes both for a record;
:func:`load_run` reads a folder back. Positions are rebuilt from the telemetry states as a live
run's are (:func:`orchestrator.live_record.ground_truth`), so a simulated run read back lacks
only the state after its last step.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.dynamics import discretize
from agents.scenario import Scenario, load_scenario
from orchestrator.live_record import ground_truth
from orchestrator.recorder import EVENTS_FILE
from orchestrator.results import SUMMARY_FILE, TELEMETRY_FILE
from orchestrator.run_record import RunRecord
from orchestrator.run_result import RunResult, TelemetryFields, result_of_rows
from orchestrator.scenario_toml import write_scenario

__all__ = ["SCENARIO_FILE", "RunFolderError", "load_run", "read_jsonl", "write_run_inputs"]

SCENARIO_FILE = "scenario.toml"


class RunFolderError(Exception):
    """A folder that lacks a file :func:`load_run` needs, or holds one it cannot read."""


def write_run_inputs(record: RunRecord, out_dir: Path, scenario: Scenario | None = None) -> None:
    """Write ``scenario.toml`` (``scenario``, default the record's) into ``out_dir`` and, for a
    simulated run, ``events.jsonl`` (a live run streamed its own)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_scenario(scenario if scenario is not None else record.scenario, out_dir / SCENARIO_FILE)
    if record.mode == "sim":
        with (out_dir / EVENTS_FILE).open("w", encoding="utf-8") as fh:
            for event in record.events:
                fh.write(json.dumps(event, sort_keys=True, allow_nan=False) + "\n")


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The JSON objects of a JSONL file, one per line; :class:`RunFolderError` names a bad line."""
    rows = []
    with path.open(encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise RunFolderError(f"{path}:{n}: not JSON ({exc.msg})") from None
            if isinstance(row, dict):
                rows.append(row)
    return rows


def _fields(row: dict[str, Any]) -> TelemetryFields:
    return TelemetryFields(
        step=int(row["step"]),
        vehicle=int(row["vehicle"]),
        state=row["state"],
        applied=row["applied"],
        mode=str(row["mode"]),
        problem=str(row.get("problem") or ""),
        faulty=tuple(row.get("faulty_neighbours", ())),
        lost=tuple(row.get("lost_neighbours", ())),
        info_age={int(j): int(age) for j, age in row.get("info_age", {}).items()},
    )


def load_run(folder: Path) -> RunResult:
    """The run written into ``folder`` by ``fleet sim``, ``fleet live`` or a case of
    ``fleet compare``; :class:`RunFolderError` when a file is missing or unreadable."""
    folder = Path(folder)
    for name in (SCENARIO_FILE, TELEMETRY_FILE):
        if not (folder / name).is_file():
            raise RunFolderError(f"{folder} has no {name} (a run folder of the current fleet)")
    scenario = load_scenario(folder / SCENARIO_FILE)
    summary: dict[str, Any] = {}
    if (folder / SUMMARY_FILE).is_file():
        summary = json.loads((folder / SUMMARY_FILE).read_text(encoding="utf-8"))
    try:
        rows = [_fields(row) for row in read_jsonl(folder / TELEMETRY_FILE)]
    except (KeyError, TypeError, ValueError) as exc:
        raise RunFolderError(f"{folder / TELEMETRY_FILE}: a row lacks {exc}") from None
    events = read_jsonl(folder / EVENTS_FILE) if (folder / EVENTS_FILE).is_file() else []
    ids = scenario.vehicle_ids
    steps = 1 + max((r.step for r in rows if 0 <= r.step < scenario.steps), default=0)
    reported = {
        (r.vehicle, r.step): np.array([np.nan if v is None else v for v in r.state], dtype=float)
        for r in rows
        if r.vehicle in ids and 0 <= r.step < steps
    }
    sc = scenario
    model = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
    positions = ground_truth(ids, steps, reported, model.A)
    times = np.arange(steps, dtype=np.float64) * sc.timing.dt
    mode = str(summary.get("mode", "sim"))
    return result_of_rows(scenario, mode, ids, times, positions, rows, summary, events)
