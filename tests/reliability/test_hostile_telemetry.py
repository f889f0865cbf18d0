"""Hostile input to the orchestrator, live: a foreign Zenoh session on its router (``--insecure``,
an open bus, so that the orchestrator's own checks are what stops it) during a short fault-free
run (``process_hang.toml`` without its fault, 6 s).

* Forgeries: a liveliness token of a vehicle the scenario does not define (declared while the
  fleet starts, withdrawn and declared again mid-run) and one on a key that is no vehicle id;
  vehicle 1's rows published on vehicle 3's key, placed on vehicle 2 (a faked collision);
  vehicle 1's rows for steps at least 2.4 s ahead; vehicle 2's real rows replayed; telemetry on the key of
  vehicle 99 and on a non-id key. The run completes, every real row is kept and no forged one,
  the verdict is the fleet's own, and each kind is counted exactly in the summary's ``intake``.
* Flood: 100 KiB payloads (above the codec's 64 KiB cap, below Zenoh's 128 KiB message cap) on
  vehicle 1's telemetry key and on vehicle 99's, as fast as the router takes them. The
  orchestrator's memory stays bounded (VmRSS from ``/proc``, peak growth against a generous
  bound; the structural bound is 3 x 4 MiB of queued payloads), every payload is counted, and
  vehicles 2 and 3 (other keys, other budgets) lose no row.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bus.codec import decode, encode
from bus.messages import TelemetryMsg
from tests.integration.procs import ProcessTracker, wait_for
from tests.reliability.hostile_checks import steps_per_vehicle
from tests.reliability.hostile_fleet import FleetClock, attacker, finish, start_fleet
from tests.reliability.process_fault_tools import SCENARIOS
from tests.reliability.rss_watch import RssWatch

pytestmark = pytest.mark.integration

SCENARIO = SCENARIOS / "process_hang.toml"  # run with --no-faults: 6 s, fault-free
RSS_LIMIT_MIB = 256.0  # generous: queued payloads are bounded by 12 MiB, rows by 180; Zenoh's
# in-flight buffers and the allocator add what the flood rate makes them (peaks of 40-104 MiB
# measured), while an orchestrator that kept the flood would grow by the 1-2.5 GiB sent
FLOOD_S = 2.5  # s of flooding
BIG = 100 * 1024


def _capture(session: Any, key: str) -> tuple[dict[int, TelemetryMsg], threading.Lock]:
    """Real rows published on ``key``, by step (Zenoh echoes our own replays: kept once)."""
    got: dict[int, TelemetryMsg] = {}
    lock = threading.Lock()

    def on(_key: str, payload: bytes) -> None:
        msg = decode(payload)
        if isinstance(msg, TelemetryMsg):
            with lock:
                got.setdefault(msg.step, msg)

    session.subscribe(key, on)
    return got, lock


def test_forged_and_foreign_input_is_counted_and_ignored(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    fleet = start_fleet(tracker, tmp_path / "run", scenario_path=SCENARIO, insecure=True)
    keys, sc = fleet.keys, fleet.scenario
    clock = FleetClock(fleet)
    session = attacker(fleet)
    sent = {"duplicate": 0, "sender_mismatch": 0, "future": 0, "foreign_id": 0, "foreign_key": 0}
    try:
        token = session.declare_liveliness(keys.alive(99))  # while the fleet starts
        session.declare_liveliness(f"fleet/{keys.namespace}/alive/v/nobody")
        real2, lock = _capture(session, keys.telemetry(2))
        clock.sync(1.0)
        token.undeclare()
        token = session.declare_liveliness(keys.alive(99))
        done: set[int] = set()
        while clock.now() < sc.timing.duration - 2.5:
            with lock:
                fresh = sorted(set(real2) - done)
                batch = [real2[k] for k in fresh]
            if not batch:
                time.sleep(0.01)
                continue
            for r in batch:
                done.add(r.step)
                on_2 = replace(r, sender=1, state=np.array(r.state))  # vehicle 1 "at" vehicle 2
                session.publish(keys.telemetry(2), encode(r))  # replay
                session.publish(keys.telemetry(3), encode(on_2))
                # the run's last step: >= 2.4 s ahead of the fleet clock while this loop runs,
                # however stale the replayed row (a batch captured before a stall of ours)
                ahead = replace(on_2, step=sc.steps - 1)
                session.publish(keys.telemetry(1), encode(ahead))
                session.publish(keys.telemetry(99), encode(replace(r, sender=99)))
                session.publish(f"fleet/{keys.namespace}/telemetry/x1", encode(r))
                for name in sent:
                    sent[name] += 1
        assert sent["duplicate"] >= 20, sent
    finally:
        session.close()
    summary = finish(fleet)
    intake = summary["intake"]
    rows = fleet.telemetry()
    print(
        f"\n[forgeries] sent {sent}; intake {intake}; min distance {summary['min_distance']}"
        f" verdict {summary['verdict']}"
    )
    for name, n in sent.items():
        assert intake[name] == n, (name, intake[name], n)
    assert intake["foreign_tokens"] >= 4  # two declared, one withdrawn and declared again
    assert intake["undecodable"] == intake["out_of_range"] == intake["inbox_full"] == 0
    # every real row kept, once; none of the forged ones
    assert steps_per_vehicle(rows) == {v: sc.steps for v in sc.vehicle_ids}
    assert len(rows) == summary["telemetry_rows"] == intake["accepted"] == 3 * sc.steps
    assert summary["complete"] is True and summary["verdict"] == "safe"
    assert summary["min_distance"] >= sc.safety.d_min


def test_telemetry_flood_keeps_the_orchestrator_bounded(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    fleet = start_fleet(tracker, tmp_path / "run", scenario_path=SCENARIO, insecure=True)
    keys, sc = fleet.keys, fleet.scenario
    clock = FleetClock(fleet)
    session = attacker(fleet)
    rng = np.random.default_rng(10)
    payloads = [rng.bytes(BIG) for _ in range(8)]
    sent = {1: 0, 99: 0}
    try:
        clock.sync(1.0)
        rss = RssWatch({0: fleet.proc.pid}, interval=0.05)
        t0 = time.monotonic()
        while time.monotonic() - t0 < FLOOD_S:
            for vid in sent:
                session.publish(keys.telemetry(vid), payloads[sent[vid] % len(payloads)])
                sent[vid] += 1
        flood_s = time.monotonic() - t0
        wait_for(lambda: clock.now() > sc.timing.duration - 1.0, 30.0, "the run near its end")
        rss.mark_after()
        assert clock.now() < sc.timing.duration + 3.0
    finally:
        session.close()
    summary = finish(fleet)
    rss.stop()
    intake = summary["intake"]
    rows = fleet.telemetry()
    peak, after = rss.growth_mib()[0], rss.after_growth_mib()[0]
    rate = (sent[1] + sent[99]) * BIG / flood_s / 2**20
    print(
        f"\n[flood] {sent} payloads of {BIG // 1024} KiB in {flood_s:.1f} s ({rate:.0f} MiB/s);"
        f" orchestrator VmRSS first {rss.first[0] / 1024:.1f} MiB, growth peak {peak:.1f} MiB,"
        f" after {after:.1f} MiB; intake {intake}; rows per vehicle {steps_per_vehicle(rows)}"
    )
    assert sent[1] >= 100, sent
    assert peak < RSS_LIMIT_MIB, (peak, RSS_LIMIT_MIB)
    assert intake["foreign_id"] == sent[99]
    assert intake["clipped"] == sent[1]  # every flood payload on vehicle 1's key got in
    # each flood payload was refused by the decoder or dropped on arrival, and so were only
    # the real rows of vehicle 1 that met its spent budget
    real1 = sum(1 for r in rows if r["vehicle"] == 1)
    assert intake["undecodable"] + intake["inbox_full"] == sent[1] + sc.steps - real1
    counts = steps_per_vehicle(rows)
    assert counts[2] == counts[3] == sc.steps  # other keys, other budgets: nothing lost
    assert summary["complete"] is True
