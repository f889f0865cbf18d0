"""Garbage during a live run: random byte strings and mutated real plans published on
every vehicle's fast and slow keys while ``paper_triangle`` flies live (no faults).

A test client joins the orchestrator's router (``--listen`` on a known port, ``--namespace``
known, ``--insecure`` so that the vehicles' decoders are what stops it), captures a few real plans from the fleet, and publishes, on each of the 6 plan keys,
N random byte strings (0-64 KiB) and N guaranteed-invalid mutations of the real plans (bit
flips, truncation, appended bytes, splices), interleaved, from t >= 1 s and done well before the
end (a slow-channel payload is only decoded 0.45 s after it arrives). Every payload's reject
reason is computed before it is sent with the vehicles' own decoder, and every vehicle
subscribes to its two neighbours' keys, so the fleet must reject exactly ``2 x 12 N`` payloads,
by reason. Asserted: the run completes, no vehicle crashed, every vehicle ran every step,
``messages.rejected`` and ``messages.rejected_by_reason`` in summary.json equal the expectation
exactly, no false detection, and deadline misses within a few of a baseline run's.
N = 400 in the normal suite (4,800 payloads, about 75 MiB: what this shared 2-core machine gets
through its fleet within the 12 s flight while other tests run beside it), 10,000 in the long
test (on a 100 s variant of the scenario).
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.integration.procs import ProcessTracker
from tests.reliability.clean_runs import HostStalled, until_clean
from tests.reliability.hostile_checks import (
    DEADLINE_SLACK,
    baseline_run,
    check_completed,
    check_own_messages,
    check_rejects_capped,
    false_detections,
    late_ms,
)
from tests.reliability.hostile_fleet import (
    SCENARIO_PATH,
    Fleet,
    FleetClock,
    attacker,
    capture_plans,
    finish,
    start_fleet,
)
from tests.reliability.hostile_payloads import Barrage, garbage, mutate, paced

pytestmark = pytest.mark.integration

START_AT = 1.2  # s of fleet time: publish only once every vehicle is flying
END_MARGIN = 2.5  # s before the end of the scenario: stop publishing by then
N = 400  # random and mutated payloads per plan key in the normal suite
LONG_S = 100.0  # s: the long test's scenario (120,000 payloads at 1,500/s take 80 s)


def barrage(fleet: Fleet, n: int, seed: int, rate: float, until: float) -> Barrage:
    """Publish n random + n mutated payloads on every plan key of ``fleet`` (interleaved,
    keys round robin) at ``rate`` payloads/s, starting when the fleet is at START_AT s; raises
    ``HostStalled`` (after the run ended) if the fleet reaches ``until`` s before everything is
    out."""
    rng = np.random.default_rng(seed)
    clock = FleetClock(fleet)
    session = attacker(fleet)
    result = Barrage()
    try:
        clock.sync(START_AT)
        real = capture_plans(session, fleet, 16, timeout=10.0)
        keys = fleet.plan_keys()
        jobs = [(vid, key, i % 2 == 0) for i in range(2 * n) for vid, key in keys]
        assert result.expected is not None and result.kinds is not None
        t0 = time.monotonic()
        for vid, key, random_bytes in paced(jobs, rate):
            if random_bytes:
                payload, reason = garbage(rng)
                result.kinds["random"] += 1
            else:
                payload, kind, reason = mutate(real[int(rng.integers(0, len(real)))], rng)
                result.kinds[kind] += 1
            session.publish(key, payload)
            result.published += 1
            result.bytes_published += len(payload)
            subscribers = fleet.subscribers(vid)
            result.delivered += subscribers
            result.expected[reason] += subscribers
            if result.published % 500 == 0 and clock.now() >= until:
                break
        result.seconds = time.monotonic() - t0
        on_time = result.published == len(jobs) and clock.now() < until
        late_at = clock.now()
    finally:
        session.close()
    if not on_time:  # the last payloads may not be decoded before the end: no exact count
        finish(fleet)  # the run ends by itself before it is flown again
        raise HostStalled(
            f"fleet at t={late_at:.1f} s with {result.published}/{len(jobs)} published:"
            f" the host was too slow for {rate:g}/s"
        )
    return result


def _report(name: str, b: Barrage, summary: dict[str, object], base: dict[str, object]) -> None:
    msgs = summary["messages"]
    assert isinstance(msgs, dict)
    print(
        f"\n[{name}] published {b.published:,} payloads ({b.bytes_published / 2**20:.1f} MiB) in"
        f" {b.seconds:.1f} s = {b.published / max(b.seconds, 1e-9):,.0f}/s; kinds {dict(b.kinds or {})}"
        f"\n[{name}] expected rejects {b.delivered:,} {dict(sorted((b.expected or {}).items()))}"
        f"\n[{name}] summary rejected {msgs['rejected']:,} {msgs['rejected_by_reason']};"
        f" fleet's own plans: sent {msgs['sent']} accepted {msgs['received']} (baseline"
        f" {base['messages']['sent']} / {base['messages']['received']})"  # type: ignore[index]
        f"\n[{name}] deadline misses {summary['deadline_misses']} (baseline"
        f" {base['deadline_misses']}), solve p50/p99 {summary['solve_ms']} (baseline"
        f" {base['solve_ms']})"
    )


@pytest.fixture(scope="module")
def baseline(live_baseline: dict[str, Any]) -> dict[str, Any]:
    """The session's baseline run (``tests/reliability/conftest.py``)."""
    return live_baseline


def test_garbage_rejected_exactly(
    tracker: ProcessTracker,
    tmp_path: Path,
    baseline: dict[str, object],
) -> None:
    def fly(out: Path) -> None:
        fleet = start_fleet(tracker, out, insecure=True)
        until = fleet.scenario.timing.duration - END_MARGIN
        b = barrage(fleet, n=N, seed=4, rate=3000.0, until=until)
        summary = finish(fleet)
        _report(f"garbage N={N}", b, summary, baseline)
        rows = check_completed(fleet, summary)
        print(
            f"[garbage N={N}] step lateness p50/p99 {late_ms(rows)} ms (baseline"
            f" {baseline['late_ms']})"
        )
        msgs = summary["messages"]
        assert isinstance(msgs, dict)
        assert b.delivered == sum((b.expected or Counter()).values()) == 2 * 12 * N
        # rejected by reason exactly (a slow key holds 0.45 s of this barrage, ~1 MiB, against
        # its 8 MiB budget: the flood cap drops nothing unless a receiver fell behind)
        check_rejects_capped(summary, b.expected or Counter())
        assert int(summary["deadline_misses"]) <= int(baseline["deadline_misses"]) + DEADLINE_SLACK  # type: ignore[call-overload]
        check_own_messages(summary, baseline)

    until_clean("test_garbage_rejected_exactly", tmp_path, fly)


def _long_scenario(tmp_path: Path, duration: float) -> Path:
    text = SCENARIO_PATH.read_text().replace("duration = 12.0", f"duration = {duration}")
    assert f"duration = {duration}" in text
    path = tmp_path / "paper_triangle_long.toml"
    path.write_text(text)
    return path


@pytest.mark.long
def test_garbage_rejected_exactly_long(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    n = 10_000
    path = _long_scenario(tmp_path, LONG_S)
    base_summary = baseline_run(tmp_path / "baseline", scenario_path=path, insecure=True)

    def fly(out: Path) -> None:
        fleet = start_fleet(tracker, out, scenario_path=path, insecure=True)
        b = barrage(fleet, n=n, seed=5, rate=1500.0, until=LONG_S - END_MARGIN)
        summary = finish(fleet)
        _report("garbage N=10000", b, summary, base_summary)
        rows = check_completed(fleet, summary, detections=True)
        print(
            f"[garbage N=10000] detections {len(false_detections(rows))} rows"
            f" {dict(Counter((v, w) for v, _, w in false_detections(rows)))}"
        )
        assert b.delivered == sum((b.expected or Counter()).values()) == 2 * 12 * n
        check_rejects_capped(summary, b.expected or Counter())
        misses, base_misses = int(summary["deadline_misses"]), int(base_summary["deadline_misses"])  # type: ignore[call-overload]
        assert misses <= base_misses + 2 * DEADLINE_SLACK
        check_own_messages(summary, base_summary)

    until_clean("test_garbage_rejected_exactly_long", tmp_path, fly)
