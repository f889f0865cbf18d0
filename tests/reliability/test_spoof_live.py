"""Spoofing, live: a client on the fleet's router (``--insecure``, an open bus, so that the
vehicles' own checks are what stops it) forges messages on vehicle 2's keys while
``paper_triangle`` flies without faults, built from the fleet's own real plans it captures:

* vehicle 3's real plans re-published on vehicle 2's keys (wrong sender field);
* vehicle 2's real plans under a fake boot id, with seqs ahead of the real ones (a forger trying
  to displace the live vehicle);
* vehicle 2's real plans replayed a few steps later (old seqs of the live boot).

Vehicle 2's neighbours (1 and 3) must reject every one of them (SENDER_MISMATCH, BOOT_CONFLICT,
DUPLICATE), counted exactly, and keep flying as without them: every step, no detection, vehicle
2 never displaced (its one boot), its own plans still accepted.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from bus.codec import decode, encode
from bus.messages import Channel, PlanMsg
from tests.integration.procs import ProcessTracker, wait_for
from tests.reliability.clean_runs import until_clean
from tests.reliability.hostile_checks import (
    DEADLINE_SLACK,
    check_completed,
    check_own_messages,
    check_rejects,
    false_detections,
    vehicle_counters,
)
from tests.reliability.hostile_fleet import FleetClock, attacker, finish, start_fleet

pytestmark = pytest.mark.integration

VICTIM = 2  # heard by vehicles 1 and 3
FAKE_BOOT = 12345
REPLAY_LAG = 3  # steps


@pytest.fixture(scope="module")
def baseline(live_baseline: dict[str, Any]) -> dict[str, Any]:
    """The session's baseline run (``tests/reliability/conftest.py``)."""
    return live_baseline


def test_forged_plans_rejected_live(
    tracker: ProcessTracker,
    tmp_path: Path,
    baseline: dict[str, Any],
) -> None:
    def fly(out: Path) -> None:
        fleet = start_fleet(tracker, out, insecure=True)
        clock = FleetClock(fleet)
        session = attacker(fleet)
        # real plans by sender and seq (Zenoh also echoes our own forgeries to this session's
        # subscription: only the sender's own plans under its first boot are kept)
        captured: dict[int, dict[int, PlanMsg]] = {2: {}, 3: {}}
        real_boot: dict[int, int] = {}
        lock = threading.Lock()

        def on_plan(key: str, payload: bytes) -> None:
            parsed = fleet.keys.parse_plan_key(key)
            if parsed is None or parsed[1] is not Channel.FAST or parsed[0] not in captured:
                return
            msg = decode(payload)
            assert isinstance(msg, PlanMsg)
            if msg.sender != parsed[0] or msg.boot == FAKE_BOOT:
                return
            with lock:
                if real_boot.setdefault(msg.sender, msg.boot) == msg.boot:
                    captured[msg.sender][msg.seq] = msg

        def newest(vid: int, back: int = 0) -> PlanMsg | None:
            with lock:
                if not captured[vid]:
                    return None
                return captured[vid].get(max(captured[vid]) - back)

        session.subscribe(fleet.keys.plans(Channel.FAST), on_plan)
        sent: Counter[str] = Counter()
        try:
            clock.sync(1.5)
            wait_for(lambda: newest(2, REPLAY_LAG) and newest(3), 10.0, "real plans")
            done = 0
            last_seen = None
            deadline = fleet.scenario.timing.duration - 2.5
            while clock.now() < deadline and done < 60:
                newest2, newest3, old2 = newest(2), newest(3), newest(2, REPLAY_LAG)
                if newest2 is None or newest3 is None or old2 is None or newest2.seq == last_seen:
                    time.sleep(0.01)
                    continue
                last_seen = newest2.seq
                forged = [
                    ("sender_mismatch", newest3),  # vehicle 3's plan on vehicle 2's key
                    ("boot_conflict", replace(newest2, boot=FAKE_BOOT, seq=newest2.seq + 100)),
                    ("duplicate", old2),  # replayed, 3 steps old
                ]
                for reason, msg in forged:
                    for ch in (Channel.FAST, Channel.SLOW):
                        session.publish(fleet.keys.plan(VICTIM, ch), encode(msg))
                        sent[reason] += 2  # at vehicles 1 and 3
                done += 1
            assert done >= 30, f"only {done} rounds before t={clock.now():.1f} s"
        finally:
            session.close()
        summary = finish(fleet)
        rows = fleet.telemetry()
        print(f"\n[spoof live] detections {Counter((v, w) for v, _, w in false_detections(rows))}")
        counters = vehicle_counters(summary)
        boots = {int(v): d["boots"] for v, d in summary["vehicles"].items()}
        print(
            f"\n[spoof live] {done} rounds of forgeries on vehicle {VICTIM}'s fast and slow keys;"
            f" expected {dict(sent)}; fleet rejected {summary['messages']['rejected_by_reason']}"
            f"\n[spoof live] per vehicle rejected: { ({v: c.get('rejected') for v, c in counters.items()}) };"
            f" plans accepted {summary['messages']['received']} (baseline"
            f" {baseline['messages']['received']}); deadline misses {summary['deadline_misses']}"
            f" (baseline {baseline['deadline_misses']}); boots {boots}"
        )
        check_completed(fleet, summary)
        check_rejects(summary, sent)
        assert counters[VICTIM].get("rejected", 0) <= 5  # vehicle 2 hears 1 and 3 only
        assert all(len(b) == 1 for b in boots.values())
        assert int(summary["deadline_misses"]) <= int(baseline["deadline_misses"]) + DEADLINE_SLACK
        check_own_messages(summary, baseline)  # vehicle 2's own plans were still accepted

    until_clean("test_forged_plans_rejected_live", tmp_path, fly)
