"""The paper's three cases flown live (one OS process per vehicle over Zenoh): the same verdicts
as the simulated runner, and every involved vehicle detects the fault within T_c + 2 dt."""

from __future__ import annotations

import importlib.util
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from agents.scenario import load_scenario
from tests.integration.procs import REPO, RUN_TIMEOUT, SCENARIO, ProcessTracker, fleet_pids

pytestmark = pytest.mark.integration

HAVE_MATPLOTLIB = importlib.util.find_spec("matplotlib") is not None

CASES: dict[str, tuple[str, ...]] = {
    "no_faults": ("--no-faults",),
    "naive": ("--algorithm", "naive", "--fail-on-violation"),
    "reconfigurable": ("--algorithm", "reconfigurable", "--fail-on-violation"),
}
EXIT = {"naive": 1}  # --fail-on-violation: Algorithm 1 breaks d_min; every other run exits 0


@dataclass
class LiveResult:
    name: str
    returncode: int
    output: str
    out: Path
    summary: dict[str, Any] | None


@pytest.fixture(scope="module")
def runs(
    module_tracker: ProcessTracker, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, LiveResult]:
    """The three runs, one after the other (two cores: never concurrently)."""
    results: dict[str, LiveResult] = {}
    for name, args in CASES.items():
        out = tmp_path_factory.mktemp(f"live-{name}")
        proc = module_tracker.live(out, *args, pictures=True)
        rc = proc.wait_exit(RUN_TIMEOUT)
        path = out / "summary.json"
        summary = json.loads(path.read_text()) if path.exists() else None
        results[name] = LiveResult(name, rc, proc.output(), out, summary)
        _print_figures(results[name])
    return results


def _print_figures(r: LiveResult) -> None:
    s = r.summary
    if s is None:
        print(f"\n[{r.name}] exit {r.returncode}, no summary.json")
        return
    dets = ", ".join(
        f"{d['vehicle']}->{d['suspect']} {d['latency_s']}" for d in s.get("detections", [])
    )
    print(
        f"\n[{r.name}] exit {r.returncode}  min_distance {s.get('min_distance')}"
        f"  detections (vehicle->suspect latency_s): {dets or '-'}"
        f"\n  solve_ms {s.get('solve_ms')}\n  fast_latency_ms {s.get('fast_latency_ms')}"
        f"\n  deadline_misses {s.get('deadline_misses')}  process_exits {s.get('process_exits')}"
    )


def rows_of(out: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (out / "telemetry.jsonl").read_text().splitlines()]


def _summary(r: LiveResult) -> dict[str, Any]:
    assert r.returncode == EXIT.get(r.name, 0), r.output
    assert r.summary is not None, f"no summary.json in {r.out}\n{r.output}"
    assert r.summary["mode"] == "live"
    return r.summary


@pytest.mark.parametrize("name", list(CASES))
def test_run_completes_with_live_results(runs: dict[str, LiveResult], name: str) -> None:
    r = runs[name]
    s = _summary(r)
    pictures = ("paths.png", "distances.png") if HAVE_MATPLOTLIB else ()
    for f in ("summary.json", "telemetry.jsonl", "processes.json", "scenario.toml", *pictures):
        assert (r.out / f).is_file(), f
    assert sorted(p.name for p in (r.out / "logs").iterdir()) == [
        "1-vehicle-1.log",
        "2-vehicle-2.log",
        "3-vehicle-3.log",
    ]
    orch, vehicles = fleet_pids(r.out)
    assert orch is not None and sorted(vehicles) == [1, 2, 3]
    assert s["stop_reason"] == "end of scenario"
    timing = json.loads((r.out / "timing.json").read_text())
    sc = load_scenario(REPO / SCENARIO)
    # the shared clock is wall time (speed 1): step k flies at k dt after the epoch
    assert timing["wall_s"] >= (s["steps"] - 1) * sc.timing.dt
    assert timing["vehicle_steps"] == len(rows_of(r.out))
    assert timing["vehicle_steps_per_s"] == pytest.approx(
        timing["vehicle_steps"] / timing["wall_s"], rel=1e-3
    )
    # every vehicle that ended during the run ended by itself, cleanly
    assert all(e["returncode"] == 0 for e in s["process_exits"]), s["process_exits"]
    rows = rows_of(r.out)
    steps: dict[int, set[int]] = {}
    for row in rows:
        steps.setdefault(row["vehicle"], set()).add(row["step"])
    assert sorted(steps) == [1, 2, 3]
    for vid, seen in steps.items():  # generous: telemetry of a loaded host may be late or lost
        assert len(seen) >= s["steps"] // 2, (vid, len(seen), s["steps"])


def test_fault_free_is_safe(runs: dict[str, LiveResult]) -> None:
    s = _summary(runs["no_faults"])
    assert s["min_distance"] >= 4.0
    assert s["detections"] == []


def test_naive_violates_d_min(runs: dict[str, LiveResult]) -> None:
    assert _summary(runs["naive"])["min_distance"] < 4.0


def test_reconfigurable_is_safe(runs: dict[str, LiveResult]) -> None:
    assert _summary(runs["reconfigurable"])["min_distance"] >= 4.0


@pytest.mark.parametrize("name", ["naive", "reconfigurable"])
def test_every_involved_vehicle_detects_the_fault(runs: dict[str, LiveResult], name: str) -> None:
    sc = load_scenario(REPO / SCENARIO)
    bound = sc.channels.t_c + 2 * sc.timing.dt
    (fault,) = sc.faults
    s = _summary(runs[name])
    involved = {fault.vehicle, *sc.neighbours(fault.vehicle)}
    assert involved == {1, 2, 3}
    found = {
        d["vehicle"]: d
        for d in s["detections"]
        if d["suspect"] == fault.vehicle and d["injected_at"] == pytest.approx(fault.at)
    }
    assert set(found) == involved, s["detections"]
    for vid, d in sorted(found.items()):
        assert d["latency_s"] is not None, f"vehicle {vid} missed the fault"
        assert 0.0 <= d["latency_s"] <= bound + 1e-9, (vid, d, bound)
