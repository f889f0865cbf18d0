"""Bounded hand-over from Zenoh callbacks to the orchestrator's main loop.

:class:`BudgetQueue` holds per owner (a vehicle id) at most ``max_count`` items and
``max_bytes`` bytes, dropping and counting the rest; :class:`TelemetryInbox` is the telemetry
handler (foreign keys and ids counted, oversized payloads clipped); :class:`Tally` counts by
name. Why and the memory bound: ``docs/orchestrator.md``, "What the orchestrator receives".
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Iterable
from typing import Generic, TypeVar

from bus.codec import DEFAULT_LIMITS
from bus.keys import KeyBuilder

__all__ = [
    "DEFAULT_MAX_BYTES",
    "DEFAULT_MAX_COUNT",
    "BudgetQueue",
    "Tally",
    "TelemetryInbox",
]

DEFAULT_MAX_COUNT = 1024
"""Items per owner waiting for the main loop (a vehicle sends one telemetry row per step, and
the main loop drains every 20 ms: a legitimate backlog is a few rows)."""

DEFAULT_MAX_BYTES = 4 * 1024 * 1024
"""Bytes per owner waiting for the main loop (a telemetry row is about 1 KiB)."""

T = TypeVar("T")


class Tally:
    """Thread-safe counters by name (all start at 0)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}

    def add(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._counts[name] = self._counts.get(name, 0) + n

    def get(self, name: str) -> int:
        with self._lock:
            return self._counts.get(name, 0)

    def total(self, names: Iterable[str]) -> int:
        with self._lock:
            return sum(self._counts.get(name, 0) for name in names)

    def snapshot(self) -> dict[str, int]:
        """Every counter added to so far, sorted by name."""
        with self._lock:
            return dict(sorted(self._counts.items()))


class BudgetQueue(Generic[T]):
    """A thread-safe FIFO of ``(owner, item)`` with a budget per owner (see the module
    docstring). Owners not given at construction are refused."""

    def __init__(
        self,
        owners: Iterable[int],
        max_count: int = DEFAULT_MAX_COUNT,
        max_bytes: int = DEFAULT_MAX_BYTES,
    ) -> None:
        if max_count < 1 or max_bytes < 1:
            raise ValueError(f"budgets must be >= 1, got {max_count} items, {max_bytes} bytes")
        self.max_count = max_count
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._items: deque[tuple[int, T, int]] = deque()
        self._count = dict.fromkeys(owners, 0)
        self._bytes = dict.fromkeys(self._count, 0)

    def put(self, owner: int, item: T, size: int = 0) -> bool:
        """Queue ``item`` (``size`` bytes) of ``owner``; False (nothing queued) when ``owner``
        is unknown or its budget is spent. Never blocks."""
        with self._lock:
            count = self._count.get(owner)
            if count is None or count >= self.max_count:
                return False
            if self._bytes[owner] + size > self.max_bytes:
                return False
            self._count[owner] = count + 1
            self._bytes[owner] += size
            self._items.append((owner, item, size))
            return True

    def drain(self) -> list[tuple[int, T]]:
        """Everything queued, in arrival order (the queue is then empty)."""
        with self._lock:
            items, self._items = self._items, deque()
            for owner in self._count:
                self._count[owner] = 0
                self._bytes[owner] = 0
        return [(owner, item) for owner, item, _ in items]

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

    def queued_bytes(self) -> int:
        with self._lock:
            return sum(self._bytes.values())


class TelemetryInbox:
    """The telemetry subscription's handler (:meth:`put`) and the main loop's source
    (:meth:`drain`, :meth:`drain_stamped`). Counts into ``tally``: ``queued``,
    ``foreign_key``, ``foreign_id``, ``clipped``, ``inbox_full``."""

    def __init__(
        self,
        keys: KeyBuilder,
        vehicle_ids: Iterable[int],
        tally: Tally,
        *,
        max_count: int = DEFAULT_MAX_COUNT,
        max_bytes: int = DEFAULT_MAX_BYTES,
        max_payload: int = DEFAULT_LIMITS.max_bytes,
    ) -> None:
        self.keys = keys
        self.tally = tally
        self.max_payload = max_payload
        self._ids = frozenset(vehicle_ids)
        # (payload, arrival in wall ns: time.time_ns) per sample
        self.queue: BudgetQueue[tuple[bytes, int]] = BudgetQueue(self._ids, max_count, max_bytes)

    def put(self, key: str, payload: bytes) -> None:
        """Called on Zenoh's thread with one sample; never blocks, never raises."""
        vid = self.keys.parse_telemetry_key(key)
        if vid is None:
            self.tally.add("foreign_key")
            return
        if vid not in self._ids:
            self.tally.add("foreign_id")
            return
        if len(payload) > self.max_payload:
            payload = payload[: self.max_payload + 1]
            self.tally.add("clipped")
        if self.queue.put(vid, (payload, time.time_ns()), len(payload)):
            self.tally.add("queued")
        else:
            self.tally.add("inbox_full")

    def drain(self) -> list[tuple[int, bytes]]:
        """``(vehicle id of the key, payload)`` of everything queued, in arrival order."""
        return [(vid, payload) for vid, payload, _ in self.drain_stamped()]

    def drain_stamped(self) -> list[tuple[int, bytes, int]]:
        """:meth:`drain` with each sample's arrival (wall ns, ``time.time_ns``)."""
        return [(vid, payload, ns) for vid, (payload, ns) in self.queue.drain()]
