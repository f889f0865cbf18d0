"""Shared machinery of the process-fault and shutdown tests (no tests of its own).

Live runs use the shortened scenarios of ``tests/reliability/scenarios/`` (paper_triangle
without its channel fault, a few seconds long). Every process is started through a
:class:`tests.integration.procs.ProcessTracker`, which kills by PID whatever is left at the end
and asserts that nothing of a run (``processes.json`` lists every spawn) is still alive.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from tests.integration.procs import Proc, ProcessTracker, fleet_pids, wait_for

SCENARIOS = Path(__file__).resolve().parent / "scenarios"
START_TIMEOUT = 60.0  # s for three vehicles to be spawned and flying (a loaded 2-core host)
RUN_TIMEOUT = 120.0  # s for a whole short run


def start_live(
    tracker: ProcessTracker,
    out: Path,
    scenario: str,
    *args: str,
    env: dict[str, str] | None = None,
    headless: bool = True,
) -> Proc:
    """``fleet live tests/reliability/scenarios/<scenario> --out out [--headless] args...``."""
    tracker.watch(out)
    argv = [sys.executable, "-m", "orchestrator", "live", str(SCENARIOS / scenario)]
    argv += ["--out", str(out), "--no-pictures", *(["--headless"] if headless else []), *args]
    return tracker.spawn(argv, env=env or {})


def wait_vehicles(out: Path, orch_pid: int, ids: tuple[int, ...] = (1, 2, 3)) -> dict[int, int]:
    """The vehicles' PIDs once ``processes.json`` of orchestrator ``orch_pid`` lists them all."""

    def listed() -> dict[int, int] | None:
        orch, vehicles = fleet_pids(out)
        return vehicles if orch == orch_pid and sorted(vehicles) == list(ids) else None

    found: dict[int, int] = wait_for(listed, START_TIMEOUT, f"processes.json with {ids}")
    return found


def summary(out: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return data


def telemetry(out: Path) -> list[dict[str, Any]]:
    """``telemetry.jsonl``: one row per vehicle and step (the newest boot)."""
    with (out / "telemetry.jsonl").open() as fh:
        return [json.loads(line) for line in fh]


def rows_of(rows: list[dict[str, Any]], vid: int) -> list[dict[str, Any]]:
    return sorted((r for r in rows if r["vehicle"] == vid), key=lambda r: r["step"])


def event(s: dict[str, Any], kind: str, vehicle: int) -> dict[str, Any]:
    """The orchestrator's (first) event of ``kind`` for ``vehicle`` in a summary."""
    for ev in s["events"]:
        if ev["kind"] == kind and ev["vehicle"] == vehicle:
            return dict(ev)
    raise AssertionError(f"no {kind} event for vehicle {vehicle} in {s['events']}")


def first_lost(
    rows: list[dict[str, Any]], observer: int, suspect: int, after: float
) -> dict[str, Any]:
    """``observer``'s first row at ``t >= after`` with ``suspect`` among its lost neighbours."""
    for r in rows_of(rows, observer):
        if r["t"] >= after - 1e-9 and suspect in r["lost_neighbours"]:
            return r
    raise AssertionError(f"vehicle {observer} never declared {suspect} lost after t={after}")


def first_in_vf(
    rows: list[dict[str, Any]], observer: int, suspect: int, after: float
) -> dict[str, Any]:
    """``observer``'s first row at ``t >= after`` with ``suspect`` in its V_F."""
    for r in rows_of(rows, observer):
        if r["t"] >= after - 1e-9 and suspect in r["faulty_neighbours"]:
            return r
    raise AssertionError(f"vehicle {observer} never put {suspect} in V_F after t={after}")
