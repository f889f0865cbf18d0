from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from itertools import pairwise

import numpy as np
import pytest

from bus.channel import ChannelParams, ChannelStats, DualChannel, LinkCounters, Received
from bus.keys import KeyBuilder
from bus.memory import InMemoryBus, InMemoryTransport
from bus.messages import Channel, FaultAction, FaultCmd
from bus.transport import Handler

FAST = Channel.FAST
SLOW = Channel.SLOW
KEYS = KeyBuilder("test")


class FakeClock:
    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class Fleet:
    """Three vehicles on one in-memory bus: 1 - 2 - 3 (3 is not a neighbour of 1)."""

    def __init__(self, fast: ChannelParams, slow: ChannelParams, seed: int = 0) -> None:
        self.clock = FakeClock(10.0)
        self.bus = InMemoryBus()
        topology = {1: [2], 2: [1, 3], 3: [2]}
        self.v = {
            me: DualChannel(
                InMemoryTransport(self.bus),
                KEYS,
                me,
                nbrs,
                fast,
                slow,
                self.clock,
                np.random.default_rng(seed + me),
            )
            for me, nbrs in topology.items()
        }

    def close(self) -> None:
        for ch in self.v.values():
            ch.close()


@pytest.fixture
def fleet() -> Iterator[Fleet]:
    f = Fleet(ChannelParams(latency=0.0), ChannelParams(latency=0.75))
    yield f
    f.close()


def summary(received: list[Received]) -> list[tuple[Channel, int, bytes, float]]:
    return [(r.channel, r.sender, r.payload, r.released_at) for r in received]


# -- parameters --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"latency": -1.0}, "latency"),
        ({"latency": math.nan}, "latency"),
        ({"latency": 0.1, "jitter": -0.1}, "jitter"),
        ({"latency": 0.1, "loss": 1.5}, "loss"),
        ({"latency": 0.1, "loss": math.nan}, "loss"),
        ({"latency": 0.1, "duplicate": 1.5}, "duplicate"),
        ({"latency": 0.1, "duplicate": -0.1}, "duplicate"),
        ({"latency": 0.1, "reorder": math.nan}, "reorder"),
        ({"latency": 0.1, "reorder_delay": -0.1}, "reorder_delay"),
        ({"latency": 0.1, "reorder_delay": math.inf}, "reorder_delay"),
    ],
)
def test_channel_params_validate(kwargs: dict[str, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        ChannelParams(**kwargs)


def test_constructor_validates_neighbours() -> None:
    bus = InMemoryBus()
    args = (ChannelParams(0.0), ChannelParams(1.0), FakeClock(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="own neighbour"):
        DualChannel(InMemoryTransport(bus), KEYS, 1, [2, 1], *args)
    with pytest.raises(ValueError, match="duplicates"):
        DualChannel(InMemoryTransport(bus), KEYS, 1, [2, 2], *args)
    with pytest.raises(ValueError, match="vehicle id"):
        DualChannel(InMemoryTransport(bus), KEYS, 1, [-2], *args)
    assert bus.subscription_count == 0  # nothing left subscribed by the failed constructors


def test_subscribes_only_to_neighbours_plan_keys() -> None:
    bus = InMemoryBus()
    ch = DualChannel(
        InMemoryTransport(bus),
        KEYS,
        2,
        [1, 3],
        ChannelParams(0.0),
        ChannelParams(1.0),
        FakeClock(),
        np.random.default_rng(0),
    )
    assert ch.me == 2
    assert ch.neighbours == (1, 3)
    assert sorted(bus.key_exprs()) == sorted(KEYS.plan(n, c) for n in (1, 3) for c in (FAST, SLOW))
    ch.close()
    assert bus.subscription_count == 0


# -- delivery ----------------------------------------------------------------------------------


def test_fast_is_immediate_and_slow_released_exactly_at_latency(fleet: Fleet) -> None:
    fleet.v[1].send(b"plan-1")
    got = fleet.v[2].poll()
    assert summary(got) == [(FAST, 1, b"plan-1", 10.0)]
    fleet.clock.t = 10.749
    assert fleet.v[2].poll() == []
    assert fleet.v[2].next_release() == 10.75
    fleet.clock.t = 10.75
    assert summary(fleet.v[2].poll()) == [(SLOW, 1, b"plan-1", 10.75)]
    assert fleet.v[2].poll() == []
    assert fleet.v[2].next_release() is None


def test_only_neighbours_receive_and_nobody_hears_itself(fleet: Fleet) -> None:
    fleet.v[1].send(b"from-1")
    fleet.clock.t = 20.0
    assert [r.sender for r in fleet.v[2].poll()] == [1, 1]
    assert fleet.v[3].poll() == []  # 3 is not 1's neighbour
    assert fleet.v[1].poll() == []  # own plans are not received
    fleet.v[3].send(b"from-3")
    fleet.clock.t = 30.0
    got = fleet.v[2].poll()
    assert [(r.channel, r.sender, r.payload) for r in got] == [
        (FAST, 3, b"from-3"),
        (SLOW, 3, b"from-3"),
    ]
    assert fleet.v[1].poll() == []


def test_poll_merges_channels_in_release_order() -> None:
    f = Fleet(ChannelParams(latency=0.1), ChannelParams(latency=0.3))
    f.clock.t = 0.0
    f.v[1].send(b"a")
    f.clock.t = 0.25
    f.v[1].send(b"b")
    f.clock.t = 1.0
    got = f.v[2].poll()
    assert [(r.channel, r.payload) for r in got] == [
        (FAST, b"a"),  # 0.1
        (SLOW, b"a"),  # 0.3
        (FAST, b"b"),  # 0.35
        (SLOW, b"b"),  # 0.55
    ]
    assert [r.released_at for r in got] == pytest.approx([0.1, 0.3, 0.35, 0.55])
    f.close()


def test_received_is_frozen() -> None:
    r = Received(FAST, 1, b"x", 0.0)
    with pytest.raises(AttributeError):
        r.sender = 2  # type: ignore[misc]


# -- faults ------------------------------------------------------------------------------------


def test_sender_fault_drops_its_transmissions_and_counts(fleet: Fleet) -> None:
    fleet.v[1].set_failed(FAST, True)
    assert fleet.v[1].is_failed(FAST)
    assert not fleet.v[1].is_failed(SLOW)
    fleet.v[1].send(b"p")
    fleet.v[1].send(b"q")
    assert fleet.v[2].poll() == []
    fleet.clock.t += 0.75
    assert [(r.channel, r.payload) for r in fleet.v[2].poll()] == [(SLOW, b"p"), (SLOW, b"q")]
    s1 = fleet.v[1].stats()
    assert s1.fast == LinkCounters(sent=0, tx_dropped_fault=2)
    assert s1.slow == LinkCounters(sent=2)
    s2 = fleet.v[2].stats()
    assert s2.fast == LinkCounters()
    assert s2.slow == LinkCounters(rx_arrived=2, released=2)


def test_receiver_fault_drops_arrivals_and_counts(fleet: Fleet) -> None:
    fleet.v[2].set_failed(FAST, True)
    fleet.v[1].send(b"p")
    assert fleet.v[2].poll() == []
    assert fleet.v[1].stats().fast.sent == 1
    assert fleet.v[2].stats().fast == LinkCounters(rx_arrived=1, rx_dropped_fault=1)
    fleet.clock.t += 0.75
    assert [r.channel for r in fleet.v[2].poll()] == [SLOW]


def test_failed_channel_drops_both_ways(fleet: Fleet) -> None:
    fleet.v[2].set_failed(SLOW, True)
    fleet.v[2].send(b"out")  # 2 -> 1 and 3
    fleet.v[1].send(b"in")  # 1 -> 2
    fleet.clock.t += 5.0
    assert [(r.channel, r.sender) for r in fleet.v[1].poll()] == [(FAST, 2)]
    assert [(r.channel, r.sender) for r in fleet.v[3].poll()] == [(FAST, 2)]
    assert [(r.channel, r.sender) for r in fleet.v[2].poll()] == [(FAST, 1)]
    s2 = fleet.v[2].stats()
    assert s2.slow.tx_dropped_fault == 1
    assert s2.slow.sent == 0
    assert s2.slow.rx_arrived == 1
    assert s2.slow.rx_dropped_fault == 1
    assert s2.fast == LinkCounters(sent=1, rx_arrived=1, released=1)


def test_failing_loses_what_is_in_flight_and_restore_resumes(fleet: Fleet) -> None:
    fleet.v[1].send(b"early")
    assert fleet.v[2].pending(SLOW) == 1
    fleet.v[2].set_failed(SLOW, True)
    assert fleet.v[2].pending(SLOW) == 0
    fleet.clock.t += 1.0
    assert [r.channel for r in fleet.v[2].poll()] == [FAST]
    assert fleet.v[2].stats().slow == LinkCounters(rx_arrived=1, rx_dropped_fault=1)
    fleet.v[2].set_failed(SLOW, False)
    assert not fleet.v[2].is_failed(SLOW)
    fleet.v[1].send(b"late")
    fleet.clock.t += 0.75
    assert [(r.channel, r.payload) for r in fleet.v[2].poll()] == [(FAST, b"late"), (SLOW, b"late")]


def test_failing_keeps_what_had_already_arrived(fleet: Fleet) -> None:
    """A message released before the failure had arrived: polled after it, not lost. Only what
    is still in flight (release time later than the failure) is lost."""
    fleet.v[1].send(b"arrived")  # fast: released at once; slow: in flight for 0.75 s
    fleet.clock.t += 0.1
    fleet.v[2].set_failed(FAST, True)
    fleet.v[2].set_failed(SLOW, True)
    assert summary(fleet.v[2].poll()) == [(FAST, 1, b"arrived", 10.0)]
    s = fleet.v[2].stats()
    assert (s.fast.rx_dropped_fault, s.slow.rx_dropped_fault) == (0, 1)


def test_failed_flags_are_per_channel_and_per_vehicle(fleet: Fleet) -> None:
    fleet.v[1].set_failed(SLOW, True)
    assert fleet.v[1].is_failed(SLOW)
    assert not fleet.v[1].is_failed(FAST)
    assert not fleet.v[2].is_failed(SLOW)


# -- degrade -----------------------------------------------------------------------------------


def test_degrade_latency_applies_to_later_arrivals(fleet: Fleet) -> None:
    fleet.v[2].degrade(FAST, latency=0.5)
    assert fleet.v[2].params(FAST) == ChannelParams(latency=0.5)
    fleet.v[1].send(b"x")
    assert fleet.v[2].poll() == []
    fleet.clock.t = 10.5
    assert summary(fleet.v[2].poll()) == [(FAST, 1, b"x", 10.5)]
    fleet.clock.t = 10.75
    assert [r.channel for r in fleet.v[2].poll()] == [SLOW]


def test_degrade_loss_drops_and_counts(fleet: Fleet) -> None:
    fleet.v[2].degrade(SLOW, loss=1.0)
    for i in range(5):
        fleet.v[1].send(bytes([i]))
    fleet.clock.t += 10.0
    got = fleet.v[2].poll()
    assert [r.channel for r in got] == [FAST] * 5
    assert fleet.v[2].stats().slow == LinkCounters(rx_arrived=5, rx_dropped_loss=5)


def test_degrade_jitter_and_partial_loss_are_seeded() -> None:
    def run(seed: int) -> tuple[list[tuple[int, float]], ChannelStats]:
        f = Fleet(ChannelParams(0.0), ChannelParams(1.0), seed=seed)
        f.v[2].degrade(SLOW, jitter=0.2, loss=0.5)
        for i in range(100):
            f.clock.t = 10.0 + i
            f.v[1].send(bytes([i]))
        f.clock.t = 1000.0
        got = [
            (r.payload[0], r.released_at - 10.0 - r.payload[0])
            for r in f.v[2].poll()
            if r.channel is SLOW
        ]
        stats = f.v[2].stats()
        f.close()
        return got, stats

    got, stats = run(5)
    assert run(5) == (got, stats)
    assert run(6)[0] != got
    assert all(1.0 - 1e-9 <= delay <= 1.2 + 1e-9 for _, delay in got)
    assert stats.slow.rx_arrived == 100
    assert stats.slow.rx_dropped_loss + stats.slow.released == 100
    assert 25 <= stats.slow.released <= 75
    assert stats.fast.released == 100  # the fast channel is untouched


def test_channels_draw_from_independent_random_streams() -> None:
    """Changing one channel's loss must not change the other channel's loss pattern."""

    def slow_pattern(fast_loss: float) -> list[int]:
        f = Fleet(ChannelParams(0.0, loss=fast_loss), ChannelParams(0.5, loss=0.5), seed=9)
        for i in range(200):
            f.v[1].send(i.to_bytes(2, "big"))
        f.clock.t += 1.0
        got = [int.from_bytes(r.payload, "big") for r in f.v[2].poll() if r.channel is SLOW]
        f.close()
        return got

    baseline = slow_pattern(0.0)
    assert 50 < len(baseline) < 150
    assert slow_pattern(0.7) == baseline


def test_degrade_validates(fleet: Fleet) -> None:
    with pytest.raises(ValueError, match="loss"):
        fleet.v[1].degrade(FAST, loss=2.0)
    with pytest.raises(ValueError, match="latency"):
        fleet.v[1].degrade(FAST, latency=-1.0)
    assert fleet.v[1].params(FAST) == ChannelParams(0.0)


def test_duplicates_and_reordering_are_data_and_counted() -> None:
    f = Fleet(ChannelParams(0.0, duplicate=0.2, reorder=0.2), ChannelParams(0.75), seed=4)
    assert f.v[2].params(FAST) == ChannelParams(0.0, duplicate=0.2, reorder=0.2)
    assert f.v[2].params(FAST).reorder_delay == 0.15
    got: list[Received] = []
    for i in range(200):
        f.clock.t = 10.0 + 0.1 * i
        f.v[1].send(i.to_bytes(2, "big"))
        got.extend(r for r in f.v[2].poll() if r.channel is FAST)
    f.clock.t = 100.0
    got.extend(r for r in f.v[2].poll() if r.channel is FAST)
    c = f.v[2].stats().fast
    seqs = [int.from_bytes(r.payload, "big") for r in got]
    assert c.rx_arrived == 200
    assert len(seqs) == c.released == 200 + c.duplicated
    assert len(seqs) - len(set(seqs)) == c.duplicated > 0
    assert c.reordered > 0
    overtaken = sum(1 for a, b in pairwise(seqs) if b < a)
    assert 0 < overtaken <= c.reordered
    assert f.v[2].stats().slow.duplicated == f.v[2].stats().slow.reordered == 0
    f.close()


def test_injected_is_the_sum_of_both_channels_link_model_counts() -> None:
    f = Fleet(
        ChannelParams(0.0, duplicate=0.3, reorder=0.2),
        ChannelParams(0.2, duplicate=0.5, reorder=0.4),
        seed=5,
    )
    assert f.v[2].injected() == (0, 0)
    for i in range(100):
        f.clock.t = 10.0 + 0.1 * i
        f.v[1].send(i.to_bytes(2, "big"))
        f.v[2].poll()
    s = f.v[2].stats()
    assert f.v[2].injected() == (
        s.fast.duplicated + s.slow.duplicated,
        s.fast.reordered + s.slow.reordered,
    )
    assert s.fast.duplicated > 0 and s.slow.duplicated > 0 and s.slow.reordered > 0
    f.close()


def test_degrade_sets_duplication_and_restore_brings_back_nominal(fleet: Fleet) -> None:
    fleet.v[2].degrade(FAST, latency=0.5, loss=0.1, duplicate=1.0, reorder=0.3)
    assert fleet.v[2].params(FAST) == ChannelParams(0.5, loss=0.1, duplicate=1.0, reorder=0.3)
    with pytest.raises(ValueError, match="reorder"):
        fleet.v[2].degrade(FAST, latency=0.0, reorder=2.0)
    assert fleet.v[2].params(FAST).latency == 0.5  # nothing changed
    fleet.v[2].apply(FaultCmd(2, FAST, FaultAction.FAIL))
    fleet.v[2].apply(FaultCmd(2, FAST, FaultAction.RESTORE))
    assert fleet.v[2].params(FAST) == ChannelParams(latency=0.0)
    assert not fleet.v[2].is_failed(FAST)
    fleet.v[2].apply(FaultCmd(2, SLOW, FaultAction.DEGRADE, duplicate=1.0))
    assert fleet.v[2].params(SLOW) == ChannelParams(0.75, duplicate=1.0)
    fleet.v[1].send(b"x")
    fleet.clock.t += 1.0
    assert [r.channel for r in fleet.v[2].poll()] == [FAST, SLOW, SLOW]
    assert fleet.v[2].stats().slow.duplicated == 1


# -- stats and lifecycle -----------------------------------------------------------------------


def test_stats_are_immutable_snapshots(fleet: Fleet) -> None:
    before = fleet.v[2].stats()
    fleet.v[1].send(b"x")
    after = fleet.v[2].stats()
    assert before == ChannelStats()
    assert after.fast == LinkCounters(rx_arrived=1)
    assert after[FAST] is after.fast
    assert after[SLOW] is after.slow
    fleet.v[2].poll()
    assert fleet.v[2].stats().fast.released == 1
    assert after.fast.released == 0
    with pytest.raises(AttributeError):
        after.fast.sent = 3  # type: ignore[misc]


def test_counters_balance(fleet: Fleet) -> None:
    fleet.v[2].degrade(FAST, latency=0.3, loss=0.3, duplicate=0.2, reorder=0.2)
    fleet.v[2].degrade(SLOW, duplicate=0.3, reorder=0.5)
    for i in range(50):
        fleet.clock.t = 10.0 + 0.1 * i
        fleet.v[1].send(bytes([i]))
        if i == 25:
            fleet.v[2].set_failed(SLOW, True)
        if i == 35:
            fleet.v[2].set_failed(SLOW, False)
        fleet.v[2].poll()
    for ch in (FAST, SLOW):
        c = fleet.v[2].stats()[ch]
        assert c.rx_arrived == 50
        in_flight = fleet.v[2].pending(ch)
        assert c.rx_arrived + c.duplicated == (
            c.rx_dropped_fault + c.rx_dropped_loss + c.released + in_flight
        )
    assert fleet.v[2].stats().slow.rx_dropped_fault > 0
    assert fleet.v[2].stats().fast.rx_dropped_loss > 0


def test_close_stops_reception_and_sending(fleet: Fleet) -> None:
    fleet.v[1].send(b"in-flight")
    fleet.v[2].close()
    fleet.v[2].close()  # idempotent
    fleet.v[1].send(b"after")
    assert fleet.v[2].stats().fast.rx_arrived == 1
    with pytest.raises(RuntimeError, match="closed"):
        fleet.v[2].send(b"x")
    fleet.clock.t += 1.0
    assert [(r.channel, r.payload) for r in fleet.v[2].poll()] == [
        (FAST, b"in-flight"),
        (SLOW, b"in-flight"),
    ]
    assert fleet.v[1].stats().fast.sent == 2


class RecordingTransport:
    """A stand-in transport that lets the test call the handlers itself, from any thread."""

    def __init__(self) -> None:
        self.handlers: dict[str, Handler] = {}
        self.published: list[tuple[str, bytes]] = []

    def publish(self, key: str, payload: bytes) -> None:
        self.published.append((key, payload))

    def subscribe(self, key_expr: str, handler: Handler) -> RecordingTransport:
        self.handlers[key_expr] = handler
        return self

    def close(self) -> None:
        pass


def test_publishes_on_own_keys() -> None:
    t = RecordingTransport()
    ch = DualChannel(
        t,
        KEYS,
        4,
        [5],
        ChannelParams(0.0),
        ChannelParams(1.0),
        FakeClock(),
        np.random.default_rng(0),
    )
    ch.send(b"payload")
    assert t.published == [(KEYS.plan(4, FAST), b"payload"), (KEYS.plan(4, SLOW), b"payload")]


def test_unexpected_keys_are_ignored_and_counted() -> None:
    t = RecordingTransport()
    ch = DualChannel(
        t,
        KEYS,
        4,
        [5],
        ChannelParams(0.0),
        ChannelParams(1.0),
        FakeClock(),
        np.random.default_rng(0),
    )
    handler = t.handlers[KEYS.plan(5, FAST)]
    handler(KEYS.plan(6, FAST), b"not a neighbour")
    handler(KEYS.telemetry(5), b"not a plan key")
    handler(KeyBuilder("other").plan(5, FAST), b"other namespace")
    handler(KEYS.plan(5, FAST).replace("/5/", "/05/"), b"not a canonical id")
    handler(KEYS.plan(5, FAST) + "/more", b"one chunk too many")
    assert ch.poll() == []
    assert ch.stats() == ChannelStats(rx_ignored=5)


def test_handlers_from_many_threads_while_polling() -> None:
    t = RecordingTransport()
    clock = FakeClock(1.0)
    ch = DualChannel(
        t,
        KEYS,
        0,
        [1, 2, 3, 4],
        ChannelParams(0.0),
        ChannelParams(0.0),
        clock,
        np.random.default_rng(0),
    )
    per_thread = 500
    received: list[Received] = []
    done = threading.Event()

    def blast(sender: int) -> None:
        for i in range(per_thread):
            t.handlers[KEYS.plan(sender, FAST)](KEYS.plan(sender, FAST), i.to_bytes(2, "big"))
            t.handlers[KEYS.plan(sender, SLOW)](KEYS.plan(sender, SLOW), i.to_bytes(2, "big"))

    threads = [threading.Thread(target=blast, args=(s,)) for s in (1, 2, 3, 4)]
    for th in threads:
        th.start()

    def poller() -> None:
        while not done.is_set():
            received.extend(ch.poll())
        received.extend(ch.poll())

    p = threading.Thread(target=poller)
    p.start()
    for th in threads:
        th.join()
    done.set()
    p.join()
    assert len(received) == 4 * 2 * per_thread
    for sender in (1, 2, 3, 4):
        for channel in (FAST, SLOW):
            seq = [
                int.from_bytes(r.payload, "big")
                for r in received
                if (r.sender, r.channel) == (sender, channel)
            ]
            assert seq == list(range(per_thread))  # per-sender FIFO survives concurrency
    stats = ch.stats()
    assert stats.fast == LinkCounters(rx_arrived=2000, released=2000)
    assert stats.slow == LinkCounters(rx_arrived=2000, released=2000)
