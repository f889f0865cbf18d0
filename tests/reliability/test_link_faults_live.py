"""Link faults of a live fleet: the same channel code as the simulated runner's
sweeps (``test_link_faults.py``), now with every vehicle its own process over Zenoh.

* Duplicates and reordering (10 % each, both channels, every vehicle), carried to the vehicles
  by the live fault command: every injected duplicate is counted exactly once, and the plans a
  vehicle applies only ever move forward (the applied step ``step - info_age`` of each
  neighbour never decreases).
* Bernoulli loss on the fast channel (long test: 1, 5, 20 %): 0 steps below d_min, and the
  false alarms measured from the telemetry beside the rate the detector's ``T_c`` predicts.

Assertions are protocol facts (counts, stamps, steps); the figures are printed.
"""

from __future__ import annotations

from dataclasses import replace
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest

from agents.scenario import Scenario, load_scenario
from bus.messages import Channel
from orchestrator.scenario_toml import dumps
from tests.integration.procs import ProcessTracker
from tests.reliability.link_fault_tools import (
    degrade_all,
    expected_link_alarms,
    losses_to_alarm,
    messages_to_recover,
    validated,
    with_duration,
    with_fast_loss,
)
from tests.reliability.process_fault_tools import (
    RUN_TIMEOUT,
    rows_of,
    start_live,
    summary,
    telemetry,
)

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
BOTH = (Channel.FAST, Channel.SLOW)


def _paper() -> Scenario:
    return load_scenario(REPO / "scenarios" / "paper_triangle.toml")


def _run_live(
    procs: ProcessTracker, tmp_path: Path, sc: Scenario
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    path = tmp_path / f"{sc.name}.toml"
    path.write_text(dumps(sc.to_dict()))
    out = tmp_path / "out"
    proc = start_live(procs, out, str(path))
    rc = proc.wait_exit(RUN_TIMEOUT)
    assert rc == 0, proc.output()
    return summary(out), telemetry(out)


def _final_counters(s: dict[str, Any], vid: int) -> dict[str, int]:
    """The vehicle's counters in its last telemetry row (``summary.json``)."""
    counters: dict[str, int] = s["vehicles"][str(vid)]["counters"]
    return counters


def test_duplicates_and_reordering_live(tracker: ProcessTracker, tmp_path: Path) -> None:
    """The paper's case (vehicle 2's fast channel fails at 1 s), 10 % duplicates and 10 %
    reordering on both channels of every vehicle from 1 s until 1.5 s before the end (so every
    injected copy is delivered within the run)."""
    paper = with_duration(_paper(), 8.0)
    end = paper.timing.duration - 1.5
    sc = validated(
        replace(
            paper,
            faults=(
                *paper.faults,
                *degrade_all(paper, 1.0, BOTH, duplicate=0.1, reorder=0.1),
                *degrade_all(paper, end, BOTH, duplicate=0.0, reorder=0.0),
            ),
        )
    )
    s, rows = _run_live(tracker, tmp_path, sc)
    injected = {v: _final_counters(s, v).get("rx_duplicated", 0) for v in sc.vehicle_ids}
    reordered = {v: _final_counters(s, v).get("rx_reordered", 0) for v in sc.vehicle_ids}
    counted = {v: _final_counters(s, v).get("rejected_duplicate", 0) for v in sc.vehicle_ids}
    late = {v: _final_counters(s, v).get("rejected_stale", 0) for v in sc.vehicle_ids}
    backwards = []
    checked = 0
    for v in sc.vehicle_ids:
        for j in sc.neighbours(v):
            applied = [
                r["step"] - r["info_age"][str(j)]
                for r in rows_of(rows, v)
                if str(j) in r["info_age"]
            ]
            checked += len(applied)
            backwards += [(v, j, a, b) for a, b in pairwise(applied) if b < a]
    print(
        f"\n[live dup/reorder] injected duplicates {injected}, counted DUPLICATE {counted};"
        f" reordered copies {reordered}, rejected late (STALE) {late}; {checked} applied plan"
        f" stamps checked, {len(backwards)} going backwards; min distance {s['min_distance']:.3f} m"
    )
    assert sum(injected.values()) > 0 and sum(reordered.values()) > 0  # the models did act
    for v in sc.vehicle_ids:
        if _final_counters(s, v).get("stalls", 0):
            # the host stalled this vehicle (VehicleNode.begin_step): every plan sent before
            # it resumed is rejected STALE before the duplicate check, a copy among them too
            assert counted[v] <= injected[v] <= counted[v] + late[v], (v, counted, injected, late)
        else:
            assert counted[v] == injected[v], (v, counted, injected)
    assert backwards == []
    assert s["min_distance"] >= sc.safety.d_min


def _alarm_onsets(rows: list[dict[str, Any]], vid: int) -> int:
    """How often ``vid`` put a neighbour into V_F (onsets, per link)."""
    onsets, previous = 0, set()
    for r in rows_of(rows, vid):
        now = set(r["faulty_neighbours"])
        onsets += len(now - previous)
        previous = now
    return onsets


@pytest.mark.long
@pytest.mark.parametrize("p", [0.01, 0.05, 0.2])
def test_loss_sweep_live(tracker: ProcessTracker, tmp_path: Path, p: float) -> None:
    """No scripted fault, Bernoulli loss ``p`` on every fast channel for 30 s: 0 steps below
    d_min; the measured false alarms are printed beside the prediction of the simulated
    sweep's exact chain (a live run adds the host's own timing hiccups on top)."""
    paper = _paper()
    sc = validated(with_duration(with_fast_loss(paper.without_faults(), p), 30.0))
    s, rows = _run_live(tracker, tmp_path, sc)
    m = losses_to_alarm(sc.timing.dt, sc.channels.t_c)
    h = messages_to_recover(sc.timing.dt, sc.reconfiguration.recovery_hold)
    links = sum(len(sc.neighbours(v)) for v in sc.vehicle_ids)
    predicted = links * expected_link_alarms(p, m, h, sc.steps)
    measured = sum(_alarm_onsets(rows, v) for v in sc.vehicle_ids)
    print(
        f"\n[live loss {100 * p:g} %] {links} links x {sc.steps} steps: false alarms measured"
        f" {measured}, predicted {predicted:.1f}; deadline misses {s['deadline_misses']};"
        f" min distance {s['min_distance']:.3f} m"
    )
    assert s["min_distance"] >= sc.safety.d_min
