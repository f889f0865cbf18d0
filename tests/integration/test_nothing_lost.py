"""What a live run leaves behind when it does not end normally.

* ``kill -9`` of the orchestrator mid-run: ``telemetry.jsonl`` holds every row the orchestrator
  had taken (the headless progress line's ``rows N`` counts rows already written), each line
  complete; per vehicle the rows are contiguous from step 0 (a vehicle reports every step, in
  order, with congestion control BLOCK on a reliable link: any hole would be a lost row); the
  summary is the placeholder that says incomplete; the vehicles end by themselves (their
  lifeline) and the folder's lock died with the orchestrator.
* a second ``fleet live`` on the folder of a running one refuses at once: exit 2, naming it.
* SIGINT during start-up (vehicles spawned, not yet flying: they need seconds to start, then
  the start epoch lies 1 s ahead): exit 130, ``stop_reason`` "interrupted", no verdict.
"""

from __future__ import annotations

import json
import os
import re
import signal
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from orchestrator.folder_lock import locked_folder
from orchestrator.supervisor import pid_alive
from tests.integration.procs import SCENARIO, Proc, ProcessTracker, fleet_pids, wait_for

pytestmark = pytest.mark.integration

ROWS_RE = re.compile(r"rows (\d+)$")
ORPHAN_EXIT_S = 10.0  # s for orphaned vehicles to end by themselves (lifeline + its grace)


def _vehicles(out: Path, proc: Proc, want: int = 3) -> dict[int, int]:
    def listed() -> dict[int, int] | None:
        orch, vehicles = fleet_pids(out)
        return vehicles if orch == proc.pid and len(vehicles) >= want else None

    found: dict[int, int] = wait_for(listed, 60.0, f"processes.json with {want} vehicles")
    return found


def _rows_printed(proc: Proc) -> int:
    """The largest ``rows N`` of the progress lines printed so far."""
    found = [ROWS_RE.search(line.strip()) for line in proc.lines()]
    return max((int(m.group(1)) for m in found if m), default=0)


def _telemetry(out: Path) -> list[dict[str, Any]]:
    text = (out / "telemetry.jsonl").read_text()
    assert text.endswith("\n"), "the last line of telemetry.jsonl is incomplete"
    return [json.loads(line) for line in text.splitlines()]  # every line parses


def test_kill_9_of_the_orchestrator_loses_no_row(tracker: ProcessTracker, tmp_path: Path) -> None:
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = tracker.live(out)
    vehicles = _vehicles(out, proc)

    # a second run on the same folder is refused while the first holds it
    second = tracker.spawn(
        [sys.executable, "-m", "orchestrator", "live", SCENARIO, "--out", str(out), "--headless"]
    )
    assert second.wait_exit(60.0) == 2, second.output()
    assert f"error: {out}: output folder in use" in second.output(), second.output()

    proc.wait_progress(3.0, timeout=90.0)
    printed = _rows_printed(proc)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait_exit(10.0) == -signal.SIGKILL
    wait_for(
        lambda: not any(pid_alive(pid) for pid in vehicles.values()),
        ORPHAN_EXIT_S,
        f"orphaned vehicles {vehicles} gone by themselves",
    )
    rows = _telemetry(out)
    steps: dict[int, list[int]] = {}
    for r in rows:
        steps.setdefault(int(r["vehicle"]), []).append(int(r["step"]))
    print(
        f"\n[kill -9] rows printed before the kill {printed}, rows on disk {len(rows)}"
        f" ({ {v: len(s) for v, s in sorted(steps.items())} } per vehicle),"
        f" test {time.monotonic() - t0:.1f} s"
    )
    assert printed >= 3 * 20  # it was flying: at least 2 s of the three vehicles
    assert len(rows) >= printed
    assert sorted(steps) == [1, 2, 3]
    for vid, seen in steps.items():
        assert seen == list(range(len(seen))), f"vehicle {vid}: not contiguous from 0: {seen}"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["stop_reason"] == "running"
    with locked_folder(out):  # the lock ended with the orchestrator
        pass


def test_sigint_during_start_up_exits_130(tracker: ProcessTracker, tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = tracker.live(out)
    _vehicles(out, proc, want=1)  # spawning: the first vehicle is not even ready yet
    os.kill(proc.pid, signal.SIGINT)
    rc = proc.wait_exit(60.0)
    output = proc.output()
    summary = json.loads((out / "summary.json").read_text())
    print(f"\n[SIGINT at start-up] exit {rc}, summary {summary['stop_reason']}, {output[-200:]}")
    assert rc == 130, output
    assert summary["stop_reason"] == "interrupted"
    assert summary["interrupted_by"] == "SIGINT"
    assert summary["complete"] is False
    assert summary["verdict"] is None
    assert "no safety verdict" in output
    assert "VIOLATED" not in output and "min distance" not in output
