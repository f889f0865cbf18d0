"""Stopping a live run from outside: SIGINT / SIGTERM stop everyone in order (exit code 128 +
the signal, the summary and the printout saying at which step of how many);
SIGKILL of the orchestrator leaves no vehicle behind (they notice the parent's death)."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from orchestrator.supervisor import pid_alive
from tests.integration.procs import Proc, ProcessTracker, fleet_pids, wait_for

pytestmark = pytest.mark.integration

ORDERLY_EXIT_S = 15.0
ORPHAN_EXIT_S = 5.0


def _start(tracker: ProcessTracker, out: Path) -> tuple[Proc, dict[int, int]]:
    """A headless paper_triangle run (12 s of scenario), flying for at least 1 s."""
    proc = tracker.live(out)

    def three_vehicles() -> dict[int, int] | None:
        orch, vehicles = fleet_pids(out)
        return vehicles if orch == proc.pid and sorted(vehicles) == [1, 2, 3] else None

    vehicles: dict[int, int] = wait_for(three_vehicles, 60.0, "processes.json with 3 vehicles")
    proc.wait_progress(1.0, timeout=60.0)
    assert proc.popen.poll() is None, proc.output()
    assert all(pid_alive(pid) for pid in vehicles.values()), vehicles
    return proc, vehicles


def _all_gone(pids: dict[int, int]) -> bool:
    return not any(pid_alive(pid) for pid in pids.values())


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_the_fleet_in_order(
    tracker: ProcessTracker, tmp_path: Path, sig: signal.Signals
) -> None:
    out = tmp_path / "run"
    proc, vehicles = _start(tracker, out)
    os.kill(proc.pid, sig)
    rc = proc.wait_exit(ORDERLY_EXIT_S)
    assert rc == 128 + sig.value, proc.output()
    # the orchestrator reaped its vehicles before exiting
    wait_for(lambda: _all_gone(vehicles), 5.0, f"vehicles {vehicles} gone")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "live"
    assert summary["stop_reason"] == sig.name and summary["complete"] is False
    cut = summary["interrupted"]
    assert cut["by"] == sig.name and cut["of_steps"] == summary["steps"] == 120
    assert 10 <= cut["steps_flown"] < 120  # signalled after step 10 (1 s), long before the end
    assert f"interrupted ({sig.name}) at step {cut['steps_flown']} of 120" in proc.output()
    assert f"{cut['steps_flown']} of 120 steps" in proc.output()
    print(
        f"\n[{sig.name}] orchestrator exit {rc}, stop_reason {summary['stop_reason']},"
        f" process_exits {summary['process_exits']}"
    )


def test_sigkill_of_the_orchestrator_orphans_nobody(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    proc, vehicles = _start(tracker, out)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait_exit(5.0) == -signal.SIGKILL
    wait_for(
        lambda: _all_gone(vehicles),
        ORPHAN_EXIT_S,
        f"orphaned vehicles {vehicles} gone by themselves",
    )
