"""Tests of the bounded hand-over from Zenoh callbacks (orchestrator/inbox.py)."""

from __future__ import annotations

import threading
import time

import pytest

from bus.keys import KeyBuilder
from orchestrator.inbox import BudgetQueue, Tally, TelemetryInbox

KEYS = KeyBuilder("ns")


def test_tally_counts_from_many_threads() -> None:
    tally = Tally()

    def work() -> None:
        for _ in range(1000):
            tally.add("a")

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    tally.add("b", 5)
    assert tally.snapshot() == {"a": 4000, "b": 5}
    assert tally.get("missing") == 0
    assert tally.total(("a", "b", "c")) == 4005


def test_budget_is_per_owner_by_count_and_bytes() -> None:
    q: BudgetQueue[str] = BudgetQueue((1, 2), max_count=3, max_bytes=10)
    assert [q.put(1, f"x{n}", 1) for n in range(4)] == [True, True, True, False]
    assert q.put(2, "big", 10) and not q.put(2, "more", 1)  # bytes spent
    assert not q.put(3, "stranger", 0)  # unknown owner
    assert len(q) == 4 and q.queued_bytes() == 13
    assert q.drain() == [(1, "x0"), (1, "x1"), (1, "x2"), (2, "big")]
    assert len(q) == 0 and q.queued_bytes() == 0
    assert q.put(1, "again", 1)  # the budget is free again after a drain
    with pytest.raises(ValueError):
        BudgetQueue((1,), max_count=0)


def test_inbox_counts_foreign_keys_and_ids_and_never_queues_them() -> None:
    tally = Tally()
    inbox = TelemetryInbox(KEYS, (1, 2, 3), tally, max_count=2, max_bytes=1000, max_payload=8)
    inbox.put(KEYS.telemetry(99), b"x")  # a vehicle the scenario does not define
    inbox.put("fleet/ns/telemetry/07", b"x")  # not canonical
    inbox.put("fleet/other/telemetry/1", b"x")  # another namespace
    inbox.put("fleet/ns/telemetry/1/extra", b"x")
    inbox.put(KEYS.telemetry(1), b"0123456789abcdef")  # longer than max_payload: clipped
    inbox.put(KEYS.telemetry(1), b"ok")
    inbox.put(KEYS.telemetry(1), b"full")  # vehicle 1's budget is spent
    inbox.put(KEYS.telemetry(2), b"two")  # ...not vehicle 2's
    assert inbox.drain() == [(1, b"012345678"), (1, b"ok"), (2, b"two")]
    assert tally.snapshot() == {
        "clipped": 1,
        "foreign_id": 1,
        "foreign_key": 3,
        "inbox_full": 1,
        "queued": 3,
    }


def test_inbox_stamps_each_arrival_with_the_wall_clock() -> None:
    inbox = TelemetryInbox(KEYS, (1, 2), Tally())
    before = time.time_ns()
    inbox.put(KEYS.telemetry(2), b"a")
    inbox.put(KEYS.telemetry(1), b"b")
    after = time.time_ns()
    stamped = inbox.drain_stamped()
    assert [(vid, payload) for vid, payload, _ in stamped] == [(2, b"a"), (1, b"b")]
    stamps = [ns for _, _, ns in stamped]
    assert before <= stamps[0] <= stamps[1] <= after
    assert inbox.drain_stamped() == []
