"""Forged control and a plan hijack, live: an attacker client on the fleet's router
(``--insecure``, an open bus, so that the vehicles' own checks are what stops it) while
``paper_triangle`` flies without faults.

* Control forgeries without the run's id: ``ctl/stop`` ("end of scenario"), ``ctl/fault``
  failing both channels of vehicle 1, ``hang`` of vehicle 1 and a ``ctl/start`` an hour ahead.
  Every vehicle ignores and counts each (``ctl_foreign``), and the run ends by itself.
* Plan hijack: on each real plan ``(n, q)`` of vehicle 1 the attacker publishes ``(n + 1, q +
  1)`` under vehicle 1's boot, shifted 5 m, on both its keys. Vehicles 2 and 3 count the
  equivocations and the fleet keeps ``d_min``.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from bus.codec import decode, encode
from bus.messages import (
    Channel,
    FaultAction,
    FaultCmd,
    HangCmd,
    PlanMsg,
    StartMsg,
    StopMsg,
    TelemetryMsg,
)
from tests.integration.procs import ProcessTracker, wait_for
from tests.reliability.clean_runs import until_clean
from tests.reliability.hostile_checks import check_completed, vehicle_counters
from tests.reliability.hostile_fleet import FleetClock, attacker, finish, start_fleet

pytestmark = pytest.mark.integration

VICTIM = 1  # heard by vehicles 2 and 3
SHIFT = 5.0  # m
ROUNDS = 20


def test_forged_control_is_ignored_and_counted_live(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    def fly(out: Path) -> None:
        fleet = start_fleet(tracker, out, insecure=True)
        clock = FleetClock(fleet)
        session = attacker(fleet)
        keys = fleet.keys
        forged = [
            (keys.ctl("stop"), StopMsg("end of scenario", "forged")),
            (keys.fault(VICTIM), FaultCmd(VICTIM, Channel.FAST, FaultAction.FAIL, run_id="forged")),
            (keys.fault(VICTIM), FaultCmd(VICTIM, Channel.SLOW, FaultAction.FAIL, run_id="forged")),
            (keys.fault(VICTIM), HangCmd(VICTIM, "forged")),
            (keys.ctl("start"), StartMsg(time.time() + 3600.0, "forged")),
        ]
        seen: dict[int, int] = {}  # vehicle -> ctl_foreign of its latest row

        def on_row(_key: str, payload: bytes) -> None:
            row = decode(payload)
            if isinstance(row, TelemetryMsg):
                seen[row.sender] = max(seen.get(row.sender, 0), row.counters.get("ctl_foreign", 0))

        want = ROUNDS * len(forged)
        try:
            session.subscribe(keys.telemetry_all(), on_row)
            clock.sync(1.0)
            for _ in range(ROUNDS):
                for key, msg in forged:
                    session.publish(key, encode(msg))
            # closing a session drops what its queues still hold: close once all got there
            wait_for(
                lambda: len(seen) == 3 and min(seen.values()) >= want,
                30.0,
                f"every vehicle counts the {want} forged messages ({seen})",
            )
        finally:
            session.close()
        summary = finish(fleet)
        check_completed(fleet, summary)
        counters = vehicle_counters(summary)
        print(
            f"\n[trust live] {ROUNDS} x {len(forged)} forged control messages;"
            f" ctl_foreign per vehicle { ({v: c.get('ctl_foreign') for v, c in counters.items()}) };"
            f" stop reason {summary.get('stop_reason')!r}"
        )
        for vid, c in counters.items():
            assert c.get("ctl_foreign") == ROUNDS * len(forged), (vid, c)
            assert c.get("ctl_implausible_start", 0) == 0

    until_clean("test_forged_control_is_ignored_and_counted_live", tmp_path, fly)


def test_plan_hijack_is_caught_live(tracker: ProcessTracker, tmp_path: Path) -> None:
    fleet = start_fleet(tracker, tmp_path / "run", insecure=True)
    clock = FleetClock(fleet)
    session = attacker(fleet)
    boot: list[int] = []
    hijacked = [0]
    lock = threading.Lock()
    active = threading.Event()

    def on_plan(key: str, payload: bytes) -> None:
        parsed = fleet.keys.parse_plan_key(key)
        if parsed != (VICTIM, Channel.FAST) or not active.is_set():
            return
        msg = decode(payload)
        assert isinstance(msg, PlanMsg)
        with lock:
            if not boot:
                boot.append(msg.boot)
            if msg.boot != boot[0] or msg.sent_at == -1.0:  # our own forgery, echoed
                return
        states = msg.states.copy()
        states[:, 0] -= SHIFT
        fake = PlanMsg(
            msg.sender, msg.boot, msg.seq + 1, msg.step + 1, -1.0, states, msg.inputs, msg.mode
        )
        for ch in (Channel.FAST, Channel.SLOW):
            session.publish(fleet.keys.plan(VICTIM, ch), encode(fake))
        with lock:
            hijacked[0] += 1

    session.subscribe(fleet.keys.plan(VICTIM, Channel.FAST), on_plan)
    try:
        clock.sync(1.0)
        active.set()
        wait_for(lambda: hijacked[0] >= 30, 30.0, "30 hijacked plans")
        clock.sync(fleet.scenario.timing.duration - 3.0)
        active.clear()
    finally:
        session.close()
    summary = finish(fleet)
    check_completed(fleet, summary, detections=True)
    counters = vehicle_counters(summary)
    print(
        f"\n[hijack live] {hijacked[0]} plans of vehicle {VICTIM} hijacked on both keys;"
        f" equivocations { ({v: c.get('equivocations') for v, c in counters.items()}) };"
        f" rejected {summary['messages']['rejected_by_reason']};"
        f" min distance {summary['min_distance']} m (d_min {summary['d_min']});"
        f" steps below d_min {summary['steps_below_d_min']}"
    )
    assert summary["steps_below_d_min"] == 0
    assert summary["min_distance"] >= summary["d_min"]
    for vid in (2, 3):
        assert counters[vid].get("equivocations", 0) >= hijacked[0] // 2, counters[vid]
