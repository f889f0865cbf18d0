"""A FIFO delay line: models a link's latency, jitter and loss with injected time.

Nothing here sleeps or reads a clock: the caller passes ``now`` (seconds, any monotonic time
axis) to :meth:`DelayLine.push` and :meth:`DelayLine.pop_due`. Not thread-safe on its own; the
owner (e.g. :class:`bus.channel.DualChannel`) guards it with a lock.
"""

from __future__ import annotations

import math
import numbers
from collections import deque
from typing import Generic, TypeVar

import numpy as np

__all__ = ["DelayLine"]

T = TypeVar("T")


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
    has passed, in the order they went in.

    Each pushed item is dropped with probability ``loss``; otherwise it is released at
    ``now + latency + U(0, jitter)`` (seconds), but never before the previously pushed item, so
    the line is FIFO like a serial link (a short delay queues behind a long one).

    ``rng`` draws the loss and jitter samples (a draw is made only when ``loss > 0`` resp.
    ``jitter > 0``); pass a seeded generator for reproducible runs. ``None`` means a fresh,
    unseeded generator.
    """

    __slots__ = ("_items", "_jitter", "_last_release", "_latency", "_loss", "_rng")

    def __init__(
        self,
        latency: float,
        jitter: float = 0.0,
        loss: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        self._latency = _check_non_negative("latency", latency)
        self._jitter = _check_non_negative("jitter", jitter)
        self._loss = _check_probability("loss", loss)
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self._rng = rng if rng is not None else np.random.default_rng()
        self._items: deque[tuple[float, T]] = deque()
        self._last_release = -math.inf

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

    def set_params(
        self,
        latency: float | None = None,
        jitter: float | None = None,
        loss: float | None = None,
    ) -> None:
        """Change the parameters given (None keeps the current value). Applies to items pushed
        from now on; items already in the line keep their release times. All values are
        validated before any is changed."""
        new_latency = self._latency if latency is None else _check_non_negative("latency", latency)
        new_jitter = self._jitter if jitter is None else _check_non_negative("jitter", jitter)
        new_loss = self._loss if loss is None else _check_probability("loss", loss)
        self._latency, self._jitter, self._loss = new_latency, new_jitter, new_loss

    def push(self, item: T, now: float) -> bool:
        """Offer ``item`` at time ``now`` (s). Returns False if the link lost it, True if it is
        queued for release."""
        if isinstance(now, bool) or not isinstance(now, numbers.Real) or not math.isfinite(now):
            raise ValueError(f"now must be a finite number, got {now!r}")
        if self._loss > 0.0 and self._rng.random() < self._loss:
            return False
        release = float(now) + self._latency
        if self._jitter > 0.0:
            release += float(self._rng.uniform(0.0, self._jitter))
        release = max(release, self._last_release)
        self._last_release = release
        self._items.append((release, item))
        return True

    def pop_due_timed(self, now: float) -> list[tuple[float, T]]:
        """Remove and return ``(release_time, item)`` for every item with release time <= now
        (s), in FIFO order (release times are non-decreasing)."""
        out: list[tuple[float, T]] = []
        items = self._items
        while items and items[0][0] <= now:
            out.append(items.popleft())
        return out

    def pop_due(self, now: float) -> list[T]:
        """Remove and return every item with release time <= ``now`` (s), in FIFO order."""
        return [item for _, item in self.pop_due_timed(now)]

    def clear(self) -> list[T]:
        """Remove and return every queued item (e.g. when the link breaks)."""
        out = [item for _, item in self._items]
        self._items.clear()
        return out

    def next_release(self) -> float | None:
        """Release time (s) of the oldest queued item, or None when empty."""
        return self._items[0][0] if self._items else None

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return (
            f"DelayLine(latency={self._latency}, jitter={self._jitter}, loss={self._loss}, "
            f"queued={len(self._items)})"
        )
