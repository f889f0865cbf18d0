"""A delay line: models a link's latency, jitter, loss, duplication and reordering with
injected time.

Nothing here sleeps or reads a clock: the caller passes ``now`` (seconds, any monotonic time
axis) to :meth:`DelayLine.push` and :meth:`DelayLine.pop_due`. Not thread-safe on its own; the
owner (e.g. :class:`bus.channel.DualChannel`) guards it with a lock.
"""

from __future__ import annotations

import heapq
import math
import numbers
from collections import deque
from typing import Generic, TypeVar

import numpy as np

__all__ = ["DEFAULT_REORDER_DELAY", "DelayLine"]

T = TypeVar("T")

DEFAULT_REORDER_DELAY = 0.15  # s, extra delay of a message selected for reordering


def _check_non_negative(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return float(value)


def _check_probability(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not 0.0 <= value <= 1.0:  # also rejects NaN
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return float(value)


class DelayLine(Generic[T]):
    """Items go in with :meth:`push` and come out of :meth:`pop_due` once their release time
    has passed, in release-time order (push order on ties).

    Per pushed item, in this order (each random draw is made only when its probability resp.
    width is > 0, so a line without duplication or reordering draws only loss and jitter):

    1. *loss*: dropped with probability ``loss`` (no copy of it is ever released);
    2. *FIFO slot*: ``slot = max(now + latency + U(0, jitter), slot of the previous item)`` (s),
       so the line is FIFO like a serial link (a short delay queues behind a long one);
    3. *duplication*: with probability ``duplicate`` the item is delivered twice (a second,
       identical copy shares its slot);
    4. *reordering*: each copy independently, with probability ``reorder``, is released at
       ``slot + reorder_delay`` instead of at ``slot``. It leaves the FIFO stream: later items
       keep their own slots, so those pushed less than about ``reorder_delay`` later overtake it.

    Invariant: the line keeps order (release times non-decreasing in push order, every item
    released at its slot) except for the copies explicitly selected for reordering, each of
    which is released exactly ``reorder_delay`` after its slot. Items never selected are not
    affected by the selected ones in any way. Cumulative counts of injected copies and
    reordered copies are :attr:`duplicated` and :attr:`reordered`.

    ``rng`` draws the samples; pass a seeded generator for reproducible runs. ``None`` means a
    fresh, unseeded generator.
    """

    __slots__ = (
        "_count",
        "_duplicate",
        "_duplicated",
        "_fifo",
        "_jitter",
        "_last_release",
        "_late",
        "_latency",
        "_loss",
        "_reorder",
        "_reorder_delay",
        "_reordered",
        "_rng",
    )

    def __init__(
        self,
        latency: float,
        jitter: float = 0.0,
        loss: float = 0.0,
        rng: np.random.Generator | None = None,
        *,
        duplicate: float = 0.0,
        reorder: float = 0.0,
        reorder_delay: float = DEFAULT_REORDER_DELAY,
    ) -> None:
        self._latency = _check_non_negative("latency", latency)
        self._jitter = _check_non_negative("jitter", jitter)
        self._loss = _check_probability("loss", loss)
        self._duplicate = _check_probability("duplicate", duplicate)
        self._reorder = _check_probability("reorder", reorder)
        self._reorder_delay = _check_non_negative("reorder_delay", reorder_delay)
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self._rng = rng if rng is not None else np.random.default_rng()
        # (release, push counter, item): the FIFO stream (release non-decreasing) and the heap
        # of copies selected for reordering.
        self._fifo: deque[tuple[float, int, T]] = deque()
        self._late: list[tuple[float, int, T]] = []
        self._count = 0
        self._last_release = -math.inf
        self._duplicated = 0
        self._reordered = 0

    @property
    def latency(self) -> float:
        """Fixed part of the delay, s."""
        return self._latency

    @property
    def jitter(self) -> float:
        """Width of the uniform random extra delay, s."""
        return self._jitter

    @property
    def loss(self) -> float:
        """Probability that a pushed item is dropped."""
        return self._loss

    @property
    def duplicate(self) -> float:
        """Probability that a surviving item is delivered twice."""
        return self._duplicate

    @property
    def reorder(self) -> float:
        """Probability that a copy is postponed by :attr:`reorder_delay` out of FIFO order."""
        return self._reorder

    @property
    def reorder_delay(self) -> float:
        """Extra delay of a copy selected for reordering, s."""
        return self._reorder_delay

    @property
    def duplicated(self) -> int:
        """Extra copies injected so far (cumulative, counted at push)."""
        return self._duplicated

    @property
    def reordered(self) -> int:
        """Copies selected for reordering so far (cumulative, counted at push)."""
        return self._reordered

    def set_params(
        self,
        latency: float | None = None,
        jitter: float | None = None,
        loss: float | None = None,
        *,
        duplicate: float | None = None,
        reorder: float | None = None,
        reorder_delay: float | None = None,
    ) -> None:
        """Change the parameters given (None keeps the current value). Applies to items pushed
        from now on; items already in the line keep their release times. All values are
        validated before any is changed."""
        new = (
            self._latency if latency is None else _check_non_negative("latency", latency),
            self._jitter if jitter is None else _check_non_negative("jitter", jitter),
            self._loss if loss is None else _check_probability("loss", loss),
            self._duplicate if duplicate is None else _check_probability("duplicate", duplicate),
            self._reorder if reorder is None else _check_probability("reorder", reorder),
            self._reorder_delay
            if reorder_delay is None
            else _check_non_negative("reorder_delay", reorder_delay),
        )
        (
            self._latency,
            self._jitter,
            self._loss,
            self._duplicate,
            self._reorder,
            self._reorder_delay,
        ) = new

    def push(self, item: T, now: float) -> bool:
        """Offer ``item`` at time ``now`` (s). Returns False if the link lost it, True if it is
        queued for release (once, or twice when duplicated: see :attr:`duplicated`)."""
        if type(now) is not float and (isinstance(now, bool) or not isinstance(now, numbers.Real)):
            raise ValueError(f"now must be a finite number, got {now!r}")
        if not math.isfinite(now):
            raise ValueError(f"now must be a finite number, got {now!r}")
        rng = self._rng
        if self._loss > 0.0 and rng.random() < self._loss:
            return False
        slot = float(now) + self._latency
        if self._jitter > 0.0:
            slot += float(rng.uniform(0.0, self._jitter))
        slot = max(slot, self._last_release)
        self._last_release = slot
        copies = 1
        if self._duplicate > 0.0 and rng.random() < self._duplicate:
            copies = 2
            self._duplicated += 1
        for _ in range(copies):
            self._count += 1
            if self._reorder > 0.0 and rng.random() < self._reorder:
                self._reordered += 1
                heapq.heappush(self._late, (slot + self._reorder_delay, self._count, item))
            else:
                self._fifo.append((slot, self._count, item))
        return True

    def _head(self) -> tuple[float, int, T] | None:
        fifo, late = self._fifo, self._late
        if fifo and late:
            return fifo[0] if fifo[0][:2] < late[0][:2] else late[0]
        if fifo:
            return fifo[0]
        return late[0] if late else None

    def pop_due_timed(self, now: float) -> list[tuple[float, T]]:
        """Remove and return ``(release_time, item)`` for every item with release time <= now
        (s), ordered by release time (push order on ties)."""
        out: list[tuple[float, T]] = []
        fifo, late = self._fifo, self._late
        while True:
            take_fifo = bool(fifo) and fifo[0][0] <= now
            take_late = bool(late) and late[0][0] <= now
            if take_fifo and take_late:
                take_fifo = fifo[0][:2] < late[0][:2]
                take_late = not take_fifo
            if take_fifo:
                release, _, item = fifo.popleft()
            elif take_late:
                release, _, item = heapq.heappop(late)
            else:
                return out
            out.append((release, item))

    def pop_due(self, now: float) -> list[T]:
        """Remove and return every item with release time <= ``now`` (s), in release order."""
        return [item for _, item in self.pop_due_timed(now)]

    def clear(self) -> list[T]:
        """Remove and return every queued item in push order (e.g. when the link breaks)."""
        entries = sorted([*self._fifo, *self._late], key=lambda e: e[1])
        self._fifo.clear()
        self._late.clear()
        return [item for _, _, item in entries]

    def drop_in_flight(self, now: float) -> list[T]:
        """Remove and return, in push order, every queued item still in flight at ``now`` (s),
        i.e. with release time > ``now`` (e.g. when the link breaks at ``now``). Items already
        due had arrived before the break: they stay for the next :meth:`pop_due`."""
        dropped = sorted([e for e in (*self._fifo, *self._late) if e[0] > now], key=lambda e: e[1])
        if dropped:
            self._fifo = deque(e for e in self._fifo if e[0] <= now)
            self._late = [e for e in self._late if e[0] <= now]
            heapq.heapify(self._late)
        return [item for _, _, item in dropped]

    def next_release(self) -> float | None:
        """Release time (s) of the next item to be released, or None when empty."""
        head = self._head()
        return None if head is None else head[0]

    def __len__(self) -> int:
        return len(self._fifo) + len(self._late)

    def __repr__(self) -> str:
        return (
            f"DelayLine(latency={self._latency}, jitter={self._jitter}, loss={self._loss}, "
            f"duplicate={self._duplicate}, reorder={self._reorder}, "
            f"reorder_delay={self._reorder_delay}, queued={len(self)})"
        )
