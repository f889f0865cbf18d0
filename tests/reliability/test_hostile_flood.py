"""Oversized and flooding publishers, live, on ``paper_triangle`` without faults (``--insecure``:
the flood comes from a session on the fleet's router, as an insider's could).

Defences, outermost first:

1. Zenoh itself: every fleet session (router included) accepts messages of at most
   ``MAX_MESSAGE_SIZE`` (128 KiB, ``transport/link/rx/max_message_size``; Zenoh's default is
   1 GiB). A 1 MiB or 100 MiB payload is dropped by the router while it reassembles the
   fragments: no vehicle ever sees a byte of it.
2. The receiver's flood cap (``bus/rx_cap.py``, in ``DualChannel``): a payload above the codec's
   64 KiB cap is queued as its first 64 KiB + 1 bytes (still rejected OVERSIZE, counts exact),
   and one (sender, channel) holds at most 1024 payloads and 4 MiB (fast) / 8 MiB (slow) in
   flight; beyond that a new arrival is dropped (``rx_overflow``). Memory per receiver is
   bounded whatever the flood.
3. The codec's size cap (before unpacking) and the schema checks.

Measured here: what reaches the vehicles, VmRSS of the vehicle processes (peak growth, read from
``/proc/<pid>/status``), the steps, telemetry and detections of the run, deadline misses against
a baseline run. No timing is asserted.
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bus.messages import Channel
from bus.rx_cap import DEFAULT_MAX_BYTES, DEFAULT_MAX_COUNT
from bus.zenoh_config import MAX_MESSAGE_SIZE
from tests.integration.procs import ProcessTracker
from tests.reliability.clean_runs import until_clean
from tests.reliability.hostile_checks import (
    DEADLINE_SLACK,
    baseline_run,
    check_completed,
    check_own_messages,
    check_rejects,
    check_rejects_capped,
    false_detections,
    late_ms,
    vehicle_counters,
)
from tests.reliability.hostile_fleet import SCENARIO_PATH, FleetClock, attacker, finish, start_fleet
from tests.reliability.hostile_payloads import MAX_PAYLOAD, reason_of
from tests.reliability.rss_watch import RssWatch

pytestmark = pytest.mark.integration

RSS_LIMIT_MIB = 50.0
FLOODED = 1  # the vehicle whose fast key is flooded; its neighbours 2 and 3 receive it


@pytest.fixture(scope="module")
def baseline(live_baseline: dict[str, Any]) -> dict[str, Any]:
    """The session's baseline run (``tests/reliability/conftest.py``)."""
    return live_baseline


def _scenario_with_duration(tmp_path: Path, duration: float) -> Path:
    text = SCENARIO_PATH.read_text().replace("duration = 12.0", f"duration = {duration}")
    assert f"duration = {duration}" in text
    path = tmp_path / f"paper_triangle_{int(duration)}s.toml"
    path.write_text(text)
    return path


def _print_run(
    name: str,
    summary: dict[str, Any],
    rows: list[dict[str, Any]],
    rss: RssWatch,
    base: dict[str, Any] | None,
) -> None:
    counters = vehicle_counters(summary)
    growth = {v: round(g, 1) for v, g in rss.after_growth_mib().items()}
    peak = {v: round(g, 1) for v, g in rss.growth_mib().items()}
    print(
        f"\n[{name}] VmRSS growth MiB after {growth} (peak {peak}); messages {summary['messages']}"
        f"\n[{name}] rx cap: overflow { ({v: c.get('rx_overflow', 0) for v, c in counters.items()}) }"
        f" truncated { ({v: c.get('rx_truncated', 0) for v, c in counters.items()}) }"
        f"\n[{name}] deadline misses {summary['deadline_misses']}"
        f" (baseline {None if base is None else base['deadline_misses']}), step lateness p50/p99"
        f" {tuple(round(x, 2) for x in late_ms(rows))} ms (baseline"
        f" {None if base is None else tuple(round(x, 2) for x in base['late_ms'])}),"
        f" false-detection rows {len(false_detections(rows))}"
        f" {dict(Counter((v, what) for v, _, what in false_detections(rows)))}"
    )


# -- unit: the cap itself ---------------------------------------------------------------------


def test_rx_cap_bounds_one_flooded_key_and_spares_the_others() -> None:
    from bus.channel import ChannelParams, DualChannel
    from bus.codec import RejectReason, decode
    from bus.keys import KeyBuilder
    from bus.memory import InMemoryBus

    keys = KeyBuilder("cap")
    bus = InMemoryBus()
    now = [0.0]
    ch = DualChannel(
        bus.transport(),
        keys,
        1,
        [2, 3],
        ChannelParams(0.0),
        ChannelParams(0.45),
        lambda: now[0],
        np.random.default_rng(0),
    )
    evil = bus.transport()
    big = b"\xc1" * MAX_PAYLOAD
    for _ in range(5000):  # 5000 max-size payloads on 2's slow key within one slow latency
        evil.publish(keys.plan(2, Channel.SLOW), big)
    evil.publish(keys.plan(2, Channel.SLOW), b"\xc1" * (100 << 20))  # a 100 MiB one
    evil.publish(keys.plan(3, Channel.SLOW), b"from 3")
    evil.publish(keys.plan(2, Channel.FAST), b"2 fast")
    count, size = ch.rx_budget.in_flight(2, Channel.SLOW)
    assert count <= DEFAULT_MAX_COUNT and size <= DEFAULT_MAX_BYTES[Channel.SLOW]
    assert ch.rx_budget.overflow[Channel.SLOW] == 5001 - count
    assert ch.rx_budget.in_flight(3, Channel.SLOW) == (1, 6)  # another sender: untouched
    assert ch.rx_budget.in_flight(2, Channel.FAST) == (1, 6)  # the other channel: untouched
    now[0] = 1.0
    got = ch.poll()
    assert sum(1 for r in got if r.sender == 3) == 1
    assert sum(1 for r in got if r.channel is Channel.FAST) == 1
    assert ch.rx_budget.in_flight(2, Channel.SLOW) == (0, 0)
    # a clipped payload is still rejected as OVERSIZE by the codec
    payload = ch.rx_budget.clip(Channel.FAST, b"\x00" * (1 << 20))
    assert len(payload) == MAX_PAYLOAD + 1
    with pytest.raises(Exception) as info:
        decode(payload)
    assert getattr(info.value, "reason", None) is RejectReason.OVERSIZE
    ch.close()


# -- oversized payloads ----------------------------------------------------------------------


def _oversize(procs: ProcessTracker, out: Path, sizes: list[tuple[int, int]]) -> dict[str, Any]:
    """Publish ``count`` payloads of ``size`` bytes for each (size, count) on FLOODED's fast and
    slow keys during a run; returns the figures."""
    fleet = start_fleet(procs, out, insecure=True)
    clock = FleetClock(fleet)
    session = attacker(fleet)
    rng = np.random.default_rng(11)
    publish_s: dict[int, float] = {}
    try:
        clock.sync(1.5)
        rss = RssWatch({**fleet.vehicles(), 0: fleet.proc.pid})
        for size, count in sizes:
            payload = rng.bytes(size)
            t0 = time.monotonic()
            for _ in range(count):
                for ch in (Channel.FAST, Channel.SLOW):
                    session.publish(fleet.keys.plan(FLOODED, ch), payload)
                time.sleep(0.05)
            publish_s[size] = time.monotonic() - t0
            del payload
        time.sleep(1.0)  # let the slow channel release what got through
        rss.mark_after()
        assert clock.now() < fleet.scenario.timing.duration - 1.0
    finally:
        session.close()
    summary = finish(fleet)
    rss.stop()
    rows = check_completed(fleet, summary)
    return {"fleet": fleet, "summary": summary, "rows": rows, "rss": rss, "publish_s": publish_s}


def test_oversized_payloads_never_reach_a_vehicle(
    tracker: ProcessTracker,
    tmp_path: Path,
    baseline: dict[str, Any],
) -> None:
    def fly(out: Path) -> None:
        between = 100 * 1024  # above the codec's cap, below Zenoh's: reaches the codec
        r = _oversize(tracker, out, [(1 << 20, 20), (between, 20), (1 << 20, 5)])
        summary, rss = r["summary"], r["rss"]
        _print_run("oversize 1 MiB", summary, r["rows"], rss, baseline)
        print(f"[oversize 1 MiB] publish wall s per size {r['publish_s']}")
        assert MAX_PAYLOAD < between < MAX_MESSAGE_SIZE < 1 << 20
        # only the 100 KiB ones arrived (2 keys x 20, each at both neighbours): OVERSIZE, clipped
        check_rejects(summary, {"oversize": 2 * 20 * 2})
        counters = vehicle_counters(summary)
        for vid in (2, 3):
            assert counters[vid].get("rx_truncated") == 2 * 20
            assert counters[vid].get("rx_overflow") == 0
        assert all(g < RSS_LIMIT_MIB for v, g in rss.after_growth_mib().items() if v), (
            rss.growth_mib()
        )
        assert int(summary["deadline_misses"]) <= int(baseline["deadline_misses"]) + DEADLINE_SLACK
        check_own_messages(summary, baseline)

    until_clean("test_oversized_payloads_never_reach_a_vehicle", tmp_path, fly)


@pytest.mark.long
def test_100_mib_payloads_never_reach_a_vehicle(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    """100 MiB payloads (3 per key): the test process alone holds 100 MiB plus Zenoh's copy
    while publishing, hence a long test. The router drops each while reassembling it."""

    def fly(out: Path) -> None:
        r = _oversize(tracker, out, [(100 << 20, 3), (100 * 1024, 5)])
        summary, rss = r["summary"], r["rss"]
        _print_run("oversize 100 MiB", summary, r["rows"], rss, None)
        print(f"[oversize 100 MiB] publish wall s per size {r['publish_s']}")
        check_rejects(summary, {"oversize": 2 * 5 * 2})
        assert all(g < RSS_LIMIT_MIB for v, g in rss.after_growth_mib().items() if v), (
            rss.growth_mib()
        )

    until_clean("test_100_mib_payloads_never_reach_a_vehicle", tmp_path, fly)


# -- floods ----------------------------------------------------------------------------------


def _flood(
    procs: ProcessTracker,
    out: Path,
    seconds: float,
    size: int,
    rate: float | None,
    scenario_path: Path = SCENARIO_PATH,
) -> dict[str, Any]:
    """Flood FLOODED's fast key for ``seconds`` with random payloads of ``size`` bytes, at
    ``rate`` per second or as fast as the session can (None)."""
    fleet = start_fleet(procs, out, scenario_path=scenario_path, insecure=True)
    clock = FleetClock(fleet)
    session = attacker(fleet)
    rng = np.random.default_rng(7)
    pool = [rng.bytes(size) for _ in range(32)]
    reasons = [reason_of(p) for p in pool]
    assert None not in reasons
    expected: Counter[str] = Counter()
    key = fleet.keys.plan(FLOODED, Channel.FAST)
    published = 0
    try:
        clock.sync(1.5)
        rss = RssWatch(fleet.vehicles())
        t0 = time.monotonic()
        while (elapsed := time.monotonic() - t0) < seconds:
            if rate is not None and published >= elapsed * rate:
                time.sleep(0.001)
                continue
            session.publish(key, pool[published % len(pool)])
            expected[str(reasons[published % len(pool)])] += 2  # vehicles 2 and 3
            published += 1
        elapsed = time.monotonic() - t0
        time.sleep(0.5)
        rss.mark_after()
        assert clock.now() < fleet.scenario.timing.duration - 1.0
    finally:
        session.close()
    summary = finish(fleet)
    rss.stop()
    rows = fleet.telemetry()
    return {
        "fleet": fleet,
        "summary": summary,
        "rows": rows,
        "rss": rss,
        "published": published,
        "seconds": elapsed,
        "expected": expected,
    }


def _print_flood(name: str, r: dict[str, Any], base: dict[str, Any] | None) -> None:
    print(
        f"\n[{name}] published {r['published']:,} in {r['seconds']:.1f} s ="
        f" {r['published'] / r['seconds']:,.0f}/s"
    )
    _print_run(name, r["summary"], r["rows"], r["rss"], base)


def test_paced_flood_5s_fleet_unaffected(
    tracker: ProcessTracker,
    tmp_path: Path,
    baseline: dict[str, Any],
) -> None:
    """300 max-size (64 KiB) payloads/s on vehicle 1's fast key for 5 s: 30 per step, ~19 MiB/s
    (the fleet itself sends 60 plans/s of ~1 KiB). Everything is delivered (the attacker's
    publisher blocks rather than drop) and rejected exactly; the fleet flies as without it."""

    def fly(out: Path) -> None:
        rate, seconds = 300.0, 5.0
        r = _flood(tracker, out, seconds, MAX_PAYLOAD, rate)
        summary = r["summary"]
        _print_flood("flood paced 300/s x 64 KiB", r, baseline)
        rows = check_completed(r["fleet"], summary)  # every step, no false detection
        check_rejects_capped(summary, r["expected"])
        assert all(g < RSS_LIMIT_MIB for g in r["rss"].after_growth_mib().values()), r[
            "rss"
        ].growth_mib()
        assert int(summary["deadline_misses"]) <= int(baseline["deadline_misses"]) + DEADLINE_SLACK
        check_own_messages(summary, baseline)
        assert rows

    until_clean("test_paced_flood_5s_fleet_unaffected", tmp_path, fly)


@pytest.mark.parametrize(("size", "label"), [(MAX_PAYLOAD, "64KiB"), (200, "200B")])
def test_unpaced_flood_5s_bounded(
    tracker: ProcessTracker,
    tmp_path: Path,
    baseline: dict[str, Any],
    size: int,
    label: str,
) -> None:
    """As fast as one client session can publish, for 5 s, on vehicle 1's fast key. On this
    2-core machine the attacker, the router and the receivers share the CPU, so detections and
    deadline misses are measured and printed, not asserted; asserted: no crash, every vehicle
    ran and reported every step, bounded memory."""
    r = _flood(tracker, tmp_path / "run", 5.0, size, None)
    _print_flood(f"flood unpaced {label}", r, baseline)
    check_completed(r["fleet"], r["summary"], detections=True)
    assert all(g < RSS_LIMIT_MIB for g in r["rss"].after_growth_mib().values()), r[
        "rss"
    ].growth_mib()


@pytest.mark.long
def test_unpaced_flood_30s_bounded(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    path = _scenario_with_duration(tmp_path, 45.0)
    r = _flood(tracker, tmp_path / "run", 30.0, MAX_PAYLOAD, None, scenario_path=path)
    _print_flood("flood unpaced 30 s 64KiB", r, None)
    check_completed(r["fleet"], r["summary"], detections=True)
    assert all(g < RSS_LIMIT_MIB for g in r["rss"].after_growth_mib().values()), r[
        "rss"
    ].growth_mib()


@pytest.mark.long
def test_paced_flood_30s_fleet_unaffected(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    path = _scenario_with_duration(tmp_path, 45.0)
    base = baseline_run(tmp_path / "baseline", scenario_path=path, insecure=True)

    def fly(out: Path) -> None:
        r = _flood(tracker, out, 30.0, MAX_PAYLOAD, 300.0, scenario_path=path)
        _print_flood("flood paced 30 s 300/s x 64 KiB", r, base)
        check_completed(r["fleet"], r["summary"])
        check_rejects_capped(r["summary"], r["expected"])
        assert all(g < RSS_LIMIT_MIB for g in r["rss"].after_growth_mib().values()), r[
            "rss"
        ].growth_mib()
        assert int(r["summary"]["deadline_misses"]) <= int(base["deadline_misses"]) + DEADLINE_SLACK
        check_own_messages(r["summary"], base)

    until_clean("test_paced_flood_30s_fleet_unaffected", tmp_path, fly)
