"""A vehicle's endpoint for its two plan channels (fast and slow) on top of any Transport.

The channel characteristics are modelled at the receiver: each incoming plan waits in its
channel's :class:`~bus.delay_line.DelayLine` and :meth:`DualChannel.poll` releases it once its
release time (s, on the injected ``clock``) has passed; nothing sleeps. A failed channel sends
nothing, drops what arrives and loses what was in flight; every drop is counted. See
``docs/transport.md``, "The two channels".
"""

from __future__ import annotations

import heapq
import math
import numbers
import operator
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from bus.delay_line import DEFAULT_REORDER_DELAY, DelayLine
from bus.keys import KeyBuilder
from bus.messages import Channel, FaultAction, FaultCmd
from bus.rx_cap import RxBudget
from bus.transport import Subscription, Transport

__all__ = ["ChannelParams", "ChannelStats", "DualChannel", "LinkCounters", "Received"]

_CHANNELS = (Channel.FAST, Channel.SLOW)


@dataclass(frozen=True, slots=True)
class ChannelParams:
    """How one channel behaves at the receiver (seeded, per channel; see
    :class:`~bus.delay_line.DelayLine` for the exact model): ``latency`` s (fixed delay),
    ``jitter`` s (extra uniform delay in ``[0, jitter]``), ``loss`` probability in ``[0, 1]`` per
    message, ``duplicate`` probability that a surviving message is delivered twice, ``reorder``
    probability that a delivered copy is released ``reorder_delay`` s after its FIFO slot, so
    that later messages overtake it."""

    latency: float
    jitter: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_delay: float = DEFAULT_REORDER_DELAY

    def __post_init__(self) -> None:
        for name in ("latency", "jitter", "loss", "duplicate", "reorder", "reorder_delay"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f"{name} must be a number, got {value!r}")
        for name in ("latency", "jitter", "reorder_delay"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0 (seconds), got {value!r}")
        for name in ("loss", "duplicate", "reorder"):
            value = float(getattr(self, name))
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")


@dataclass(frozen=True, slots=True)
class Received:
    """A plan payload released by a channel: ``sender`` is the vehicle id parsed from the key,
    ``released_at`` the release time (s, on the DualChannel's clock) the delay line assigned."""

    channel: Channel
    sender: int
    payload: bytes
    released_at: float


@dataclass(frozen=True, slots=True)
class LinkCounters:
    """Message counts of one channel of one vehicle (cumulative since construction).

    ``sent``: published; ``tx_dropped_fault``: not published because the channel was failed;
    ``rx_arrived``: delivered by the transport; ``rx_dropped_fault``: dropped on arrival or lost
    in flight because the channel was failed; ``rx_dropped_loss``: dropped by the loss model;
    ``released``: returned by poll; ``duplicated``: extra copies the duplication model injected;
    ``reordered``: copies the reordering model postponed (a duplicated message's two copies are
    drawn independently). ``rx_arrived + duplicated - rx_dropped_fault - rx_dropped_loss -
    released`` are still in flight.
    """

    sent: int = 0
    tx_dropped_fault: int = 0
    rx_arrived: int = 0
    rx_dropped_fault: int = 0
    rx_dropped_loss: int = 0
    released: int = 0
    duplicated: int = 0
    reordered: int = 0


@dataclass(frozen=True, slots=True)
class ChannelStats:
    """Snapshot of both channels' counters. ``rx_ignored`` counts deliveries whose key was not a
    neighbour's plan key (only a misbehaving transport produces them)."""

    fast: LinkCounters = field(default_factory=LinkCounters)
    slow: LinkCounters = field(default_factory=LinkCounters)
    rx_ignored: int = 0

    def __getitem__(self, channel: Channel) -> LinkCounters:
        return self.fast if Channel(channel) is Channel.FAST else self.slow


@dataclass(slots=True)
class _Counters:
    sent: int = 0
    tx_dropped_fault: int = 0
    rx_arrived: int = 0
    rx_dropped_fault: int = 0
    rx_dropped_loss: int = 0
    released: int = 0

    def snapshot(self, line: DelayLine[tuple[int, bytes]]) -> LinkCounters:
        return LinkCounters(
            sent=self.sent,
            tx_dropped_fault=self.tx_dropped_fault,
            rx_arrived=self.rx_arrived,
            rx_dropped_fault=self.rx_dropped_fault,
            rx_dropped_loss=self.rx_dropped_loss,
            released=self.released,
            duplicated=line.duplicated,
            reordered=line.reordered,
        )


def _released_at(r: Received) -> float:
    return r.released_at


class DualChannel:
    """Vehicle ``me``'s fast and slow plan channels.

    Publishes on ``keys.plan(me, FAST)`` and ``keys.plan(me, SLOW)``; subscribes to both plan
    keys of every vehicle in ``neighbours`` (and nothing else). ``clock()`` returns the current
    time in seconds (the time axis of every ``released_at``); ``rng`` seeds the two channels'
    independent loss/jitter streams.

    Thread safety: the transport handler may run on a transport thread; it only takes a lock,
    reads ``clock()`` and pushes into a delay line (it never blocks and never calls the
    transport). :meth:`send` does not hold the lock while publishing.
    """

    def __init__(
        self,
        transport: Transport,
        keys: KeyBuilder,
        me: int,
        neighbours: Sequence[int],
        fast: ChannelParams,
        slow: ChannelParams,
        clock: Callable[[], float],
        rng: np.random.Generator,
    ) -> None:
        me = operator.index(me)
        neighbour_ids = tuple(dict.fromkeys(operator.index(n) for n in neighbours))
        if len(neighbour_ids) != len(neighbours):
            raise ValueError(f"neighbours contains duplicates: {list(neighbours)}")
        if me in neighbour_ids:
            raise ValueError(f"vehicle {me} cannot be its own neighbour")
        self._transport = transport
        self._keys = keys
        self._me = me
        self._neighbours = neighbour_ids
        self._clock = clock
        self._own_keys = {ch: keys.plan(me, ch) for ch in _CHANNELS}  # validates `me`
        # (sender, channel) of every key subscribed to: what keys.parse_plan_key returns for
        # exactly these keys (and for no other key it returns a neighbour for)
        self._sources = {keys.plan(n, ch): (n, ch) for n in neighbour_ids for ch in _CHANNELS}
        fast_rng, slow_rng = rng.spawn(2)
        self._nominal = {Channel.FAST: fast, Channel.SLOW: slow}
        self._lock = threading.Lock()
        self._lines: dict[Channel, DelayLine[tuple[int, bytes]]] = {
            ch: DelayLine(
                p.latency,
                p.jitter,
                p.loss,
                ch_rng,
                duplicate=p.duplicate,
                reorder=p.reorder,
                reorder_delay=p.reorder_delay,
            )
            for ch, p, ch_rng in ((Channel.FAST, fast, fast_rng), (Channel.SLOW, slow, slow_rng))
        }
        self._failed = {ch: False for ch in _CHANNELS}
        self.rx_budget = RxBudget()  # flood cap per (sender, channel): bus/rx_cap.py
        self._counters = {ch: _Counters() for ch in _CHANNELS}
        self._rx_ignored = 0
        self._closed = False
        self._subs: list[Subscription] = []
        try:
            for n in neighbour_ids:
                for ch in _CHANNELS:
                    self._subs.append(transport.subscribe(keys.plan(n, ch), self._on_sample))
        except BaseException:
            self.close()
            raise

    @property
    def me(self) -> int:
        return self._me

    @property
    def neighbours(self) -> tuple[int, ...]:
        return self._neighbours

    # -- transmit ------------------------------------------------------------------------------

    def send(self, payload: bytes) -> None:
        """Publish ``payload`` on both own channels; a failed channel drops it (counted in
        ``tx_dropped_fault``). Raises RuntimeError after :meth:`close`."""
        with self._lock:
            if self._closed:
                raise RuntimeError("DualChannel is closed")
            up = [ch for ch in _CHANNELS if not self._failed[ch]]
            for ch in _CHANNELS:
                if self._failed[ch]:
                    self._counters[ch].tx_dropped_fault += 1
        for ch in up:  # publish outside the lock: a synchronous transport may call handlers
            self._transport.publish(self._own_keys[ch], payload)
            with self._lock:
                self._counters[ch].sent += 1

    # -- receive -------------------------------------------------------------------------------

    def _on_sample(self, key: str, payload: bytes) -> None:
        parsed = self._sources.get(key) if type(key) is str else None
        now = self._clock()
        with self._lock:
            if self._closed:
                return
            if parsed is None:  # not a neighbour's plan key
                self._rx_ignored += 1
                return
            sender, ch = parsed
            counters = self._counters[ch]
            counters.rx_arrived += 1
            if self._failed[ch]:
                counters.rx_dropped_fault += 1
                return
            # flood cap (bus/rx_cap.py): clip oversize payloads, bound what one key holds
            payload = self.rx_budget.clip(ch, bytes(payload))
            if not self.rx_budget.admit(sender, ch, len(payload)):
                return
            before = len(self._lines[ch])
            if not self._lines[ch].push((sender, payload), now):
                counters.rx_dropped_loss += 1
            self.rx_budget.added(sender, ch, len(payload), len(self._lines[ch]) - before)

    def poll(self) -> list[Received]:
        """Everything released by both channels up to ``clock()``, ordered by release time
        (fast first on ties; within a channel in release order, push order on ties)."""
        now = self._clock()
        with self._lock:
            batches = []
            for ch in _CHANNELS:
                due = self._lines[ch].pop_due_timed(now)
                if not due:
                    continue
                self._counters[ch].released += len(due)
                for _, (sender, payload) in due:
                    self.rx_budget.released(sender, ch, len(payload))
                batches.append(
                    [Received(ch, sender, payload, t) for t, (sender, payload) in due],
                )
        if len(batches) < 2:  # one channel released something: already in release order
            return batches[0] if batches else []
        return list(heapq.merge(*batches, key=_released_at))

    def next_release(self) -> float | None:
        """Earliest release time (s) of anything in flight on either channel, or None."""
        with self._lock:
            times = [
                t for t in (line.next_release() for line in self._lines.values()) if t is not None
            ]
        return min(times) if times else None

    def pending(self, channel: Channel) -> int:
        """Number of messages in flight on ``channel``."""
        with self._lock:
            return len(self._lines[Channel(channel)])

    # -- faults --------------------------------------------------------------------------------

    def set_failed(self, channel: Channel, failed: bool) -> None:
        """Fail or restore ``channel``. Failing it at ``clock()`` also loses whatever was still
        in flight on it then (release time later than now; counted in ``rx_dropped_fault``);
        what had already arrived (released, not yet polled) is still returned by :meth:`poll`."""
        ch = Channel(channel)
        now = self._clock()
        with self._lock:
            self._failed[ch] = bool(failed)
            if failed:
                dropped = self._lines[ch].drop_in_flight(now)
                self._counters[ch].rx_dropped_fault += len(dropped)
                self.rx_budget.reset(ch)

    def apply(self, cmd: FaultCmd) -> None:
        """Carry out an orchestrator's channel command: fail (:meth:`set_failed`), restore
        (:meth:`restore`: up again, nominal parameters) or degrade (:meth:`degrade`)."""
        ch = Channel(cmd.channel)
        if cmd.action == FaultAction.FAIL:
            self.set_failed(ch, True)
        elif cmd.action == FaultAction.RESTORE:
            self.restore(ch)
        else:
            self.degrade(
                ch,
                latency=cmd.latency,
                loss=cmd.loss,
                duplicate=cmd.duplicate,
                reorder=cmd.reorder,
            )

    def restore(self, channel: Channel) -> None:
        """Bring ``channel`` back up with its nominal parameters (those given at construction),
        undoing any :meth:`degrade`."""
        ch = Channel(channel)
        p = self._nominal[ch]
        with self._lock:
            self._failed[ch] = False
            self._lines[ch].set_params(
                latency=p.latency,
                jitter=p.jitter,
                loss=p.loss,
                duplicate=p.duplicate,
                reorder=p.reorder,
                reorder_delay=p.reorder_delay,
            )

    def is_failed(self, channel: Channel) -> bool:
        with self._lock:
            return self._failed[Channel(channel)]

    def degrade(
        self,
        channel: Channel,
        latency: float | None = None,
        loss: float | None = None,
        jitter: float | None = None,
        *,
        duplicate: float | None = None,
        reorder: float | None = None,
        reorder_delay: float | None = None,
    ) -> None:
        """Change ``channel``'s latency (s), loss probability, jitter (s), duplication and/or
        reordering probability and reorder delay (s) for messages arriving from now on (None
        keeps a value). Raises ValueError naming a bad parameter (and then changes nothing)."""
        with self._lock:
            self._lines[Channel(channel)].set_params(
                latency=latency,
                jitter=jitter,
                loss=loss,
                duplicate=duplicate,
                reorder=reorder,
                reorder_delay=reorder_delay,
            )

    def params(self, channel: Channel) -> ChannelParams:
        """Current parameters of ``channel``."""
        with self._lock:
            line = self._lines[Channel(channel)]
            return ChannelParams(
                line.latency,
                line.jitter,
                line.loss,
                duplicate=line.duplicate,
                reorder=line.reorder,
                reorder_delay=line.reorder_delay,
            )

    # -- bookkeeping ---------------------------------------------------------------------------

    def stats(self) -> ChannelStats:
        """A consistent snapshot of both channels' counters."""
        with self._lock:
            return ChannelStats(
                fast=self._counters[Channel.FAST].snapshot(self._lines[Channel.FAST]),
                slow=self._counters[Channel.SLOW].snapshot(self._lines[Channel.SLOW]),
                rx_ignored=self._rx_ignored,
            )

    def injected(self) -> tuple[int, int]:
        """``(duplicated, reordered)``: the copies the link models injected and postponed so
        far, both channels together (the same sums as from :meth:`stats`, without building
        the snapshot: the live runtime reads them every step)."""
        with self._lock:
            fast, slow = self._lines[Channel.FAST], self._lines[Channel.SLOW]
            return fast.duplicated + slow.duplicated, fast.reordered + slow.reordered

    def close(self) -> None:
        """Close the subscriptions (idempotent). Afterwards nothing more arrives, :meth:`send`
        raises RuntimeError, and :meth:`poll` still returns what was already in flight."""
        with self._lock:
            self._closed = True
            subs, self._subs = self._subs, []
        for sub in subs:
            sub.close()
