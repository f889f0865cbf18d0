"""Two fleets on one machine at once: different namespaces and router ports, the same
vehicle ids (1, 2, 3), flying ``paper_triangle`` (no faults) side by side for its 12 s
(several minutes in the long test). ``--insecure``, so that namespaces alone keep them apart
(with credentials each router would refuse the other fleet outright).

0 cross-talk samples, checked four ways:

* a monitoring client on each fleet's router subscribed to ``**`` (data and liveliness) sees
  only keys of its own namespace (and does see those: positive control);
* every vehicle's rejected count is 0 (a plan of the other fleet's vehicle 2 on this fleet's
  keys would be a duplicate, old boot or boot conflict);
* each fleet's telemetry names only its own vehicles, one boot each, and each vehicle reports
  information ages only for its own neighbours;
* every vehicle process has TCP connections only to its own fleet's router port.
"""

from __future__ import annotations

import os
import threading
import uuid
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from bus.zenoh_transport import ZenohTransport
from tests.integration.procs import ProcessTracker
from tests.integration.sockets import sockets_of
from tests.reliability.clean_runs import until_clean
from tests.reliability.hostile_checks import (
    TIMING_REASONS,
    check_completed,
    timing_slack,
    vehicle_counters,
)
from tests.reliability.hostile_fleet import SCENARIO_PATH, Fleet, FleetClock, finish, start_fleet

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc"),
]


CROSS_TALK_REASONS = (
    "boot_conflict",
    "equivocation",
    "old_boot",
    "duplicate",
    "sender_mismatch",
    "malformed",
    "schema",
    "shape",
    "version",
)


class Monitor:
    """A client on one fleet's router that records every data and liveliness key it sees."""

    def __init__(self, fleet: Fleet) -> None:
        self.session = ZenohTransport.client([fleet.endpoint])
        self.keys: Counter[str] = Counter()
        self.tokens: Counter[str] = Counter()
        self._lock = threading.Lock()
        self.session.subscribe("**", self._on_data)
        self.session.subscribe_liveliness("**", self._on_token)

    def _on_data(self, key: str, _payload: bytes) -> None:
        with self._lock:
            self.keys[key] += 1

    def _on_token(self, key: str, _alive: bool) -> None:
        with self._lock:
            self.tokens[key] += 1

    def foreign(self, namespace: str) -> dict[str, int]:
        prefix = f"fleet/{namespace}/"
        with self._lock:
            seen = {**self.keys, **{f"token:{k}": n for k, n in self.tokens.items()}}
        return {k: n for k, n in seen.items() if not k.removeprefix("token:").startswith(prefix)}

    def total(self) -> int:
        with self._lock:
            return sum(self.keys.values())

    def close(self) -> None:
        self.session.close()


def _scenario(tmp_path: Path, duration: float) -> Path:
    text = SCENARIO_PATH.read_text().replace("duration = 12.0", f"duration = {duration}")
    assert f"duration = {duration}" in text
    path = tmp_path / f"paper_triangle_{int(duration)}s.toml"
    path.write_text(text)
    return path


def _router_port(fleet: Fleet) -> int:
    return int(fleet.endpoint.rsplit(":", 1)[1])


def _remote_ports(pid: int) -> set[int]:
    """Remote ports of the established TCP connections of ``pid``."""
    return {s.remote_port for s in sockets_of(pid) if s.tcp and s.established}


def _check_isolated(fleet: Fleet, other: Fleet, summary: dict[str, Any]) -> dict[str, Any]:
    check_completed(fleet, summary)
    # A plan of the other fleet's vehicle j on this fleet's key of j carries another boot: it
    # would be rejected as boot_conflict (or old_boot), before any step check. So every reason
    # but the two timing ones counts as cross-talk and must be 0. FUTURE / STALE can only be
    # this fleet's own plans meeting a receiver that ran late (a scheduling hiccup on this
    # 2-core machine): allowed, a few, and printed.
    by_reason = dict(summary["messages"]["rejected_by_reason"])
    timing = {r: by_reason.pop(r) for r in list(by_reason) if r in TIMING_REASONS}
    assert by_reason == {}, summary["messages"]
    assert sum(timing.values()) <= timing_slack(summary), timing
    counters = vehicle_counters(summary)
    for vid, c in counters.items():
        assert all(c.get(f"rejected_{r}", 0) == 0 for r in CROSS_TALK_REASONS), (vid, c)
    rows = fleet.telemetry()
    assert {int(r["vehicle"]) for r in rows} == set(fleet.scenario.vehicle_ids)
    for r in rows:
        ages = {int(j) for j in r["info_age"]}
        assert ages <= set(fleet.scenario.neighbours(int(r["vehicle"]))), r
    boots = {int(v): d["boots"] for v, d in summary["vehicles"].items()}
    assert all(len(b) == 1 for b in boots.values()), boots
    return {"rows": len(rows), "received": summary["messages"]["received"], "boots": boots}


def _two_fleets(procs: ProcessTracker, tmp_path: Path, duration: float) -> None:
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = _scenario(tmp_path, duration)
    tag = uuid.uuid4().hex[:6]
    a = start_fleet(
        procs, tmp_path / "a", scenario_path=path, namespace=f"fleetA{tag}", insecure=True
    )
    b = start_fleet(
        procs, tmp_path / "b", scenario_path=path, namespace=f"fleetB{tag}", insecure=True
    )
    assert _router_port(a) != _router_port(b)
    mon_a, mon_b = Monitor(a), Monitor(b)
    try:
        FleetClock(a).sync(2.0, timeout=120.0)
        FleetClock(b).sync(2.0, timeout=120.0)
        # every vehicle talks to its own router only
        conns = {}
        for fleet, other in ((a, b), (b, a)):
            for vid, pid in fleet.vehicles().items():
                ports = _remote_ports(pid)
                conns[(fleet.namespace, vid)] = sorted(ports)
                assert _router_port(fleet) in ports, (fleet.namespace, vid, ports)
                assert _router_port(other) not in ports, (fleet.namespace, vid, ports)
        summary_a, summary_b = finish(a), finish(b)
        foreign_a, foreign_b = mon_a.foreign(a.namespace), mon_b.foreign(b.namespace)
        seen_a, seen_b = mon_a.total(), mon_b.total()
    finally:
        mon_a.close()
        mon_b.close()
    fig_a = _check_isolated(a, b, summary_a)
    fig_b = _check_isolated(b, a, summary_b)
    print(
        f"\n[two fleets {duration:g} s] monitor on A's router saw {seen_a:,} samples, foreign"
        f" {sum(foreign_a.values())}; on B's router {seen_b:,}, foreign {sum(foreign_b.values())}"
        f"\n[two fleets] A: {fig_a['rows']} telemetry rows, {fig_a['received']} plans accepted,"
        f" rejected {summary_a['messages']['rejected_by_reason']}, deadline misses"
        f" {summary_a['deadline_misses']}; B: {fig_b['rows']} rows, {fig_b['received']} plans,"
        f" rejected {summary_b['messages']['rejected_by_reason']}, deadline misses"
        f" {summary_b['deadline_misses']}"
        f"\n[two fleets] router ports A {_router_port(a)} B {_router_port(b)}; vehicle"
        f" connections (remote ports) {conns}"
    )
    assert foreign_a == {} and foreign_b == {}
    assert seen_a > 0 and seen_b > 0  # the monitors did see their own fleet


def test_two_fleets_side_by_side(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    """The scenario's 12 s in the normal suite: cross-talk would show from the first plans on
    (the same keys every step), so a longer flight adds samples, not cases; several minutes in
    the long variant."""
    until_clean("two fleets 12 s", tmp_path, lambda out: _two_fleets(tracker, out, 12.0))


@pytest.mark.long
def test_two_fleets_several_minutes(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    until_clean("two fleets 240 s", tmp_path, lambda out: _two_fleets(tracker, out, 240.0))
