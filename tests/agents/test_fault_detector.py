"""Tests of the fast-channel fault detector (paper III.A, docs/detector.md).

Unit tests pin each rule; property tests run a small event-driven fleet over random graphs (the
helper :func:`simulate` below) and check that every vehicle isolates a single fast-channel fault
correctly, in bounded time, raises no false alarm, and recovers without flapping.
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.fault_detector import (
    DetectorEvent,
    DetectorParams,
    DetectorState,
    FaultDetector,
    HeardResult,
)
from bus.messages import Channel, VehicleMode

FAST = Channel.FAST
SLOW = Channel.SLOW
DT = 0.1  # s, control step
SLOW_LATENCY = 0.45  # s, backup channel
EPS = 1e-9

PARAMS = DetectorParams(t_c=0.3, recovery_hold=1.0, lost_after=2.0)
PROPERTY = settings(max_examples=100, deadline=None)


def make(neighbours: Iterable[int] = (1, 2, 3), params: DetectorParams = PARAMS) -> FaultDetector:
    return FaultDetector(0, list(neighbours), params, start=0.0)


def feed(
    det: FaultDetector,
    neighbours: Iterable[int],
    t0: float,
    t1: float,
    channel: Channel = FAST,
    period: float = DT,
    seq0: int = 1,
) -> int:
    """``neighbours`` send on ``channel`` every ``period`` over [t0, t1); returns the next seq."""
    seq = seq0
    k = 0
    while t0 + k * period < t1 - EPS:
        t = t0 + k * period
        for n in neighbours:
            det.heard(n, channel, boot=7, seq=seq, now=t)
        seq += 1
        k += 1
    return seq


def kinds(events: Iterable[DetectorEvent]) -> list[tuple[str, int | None]]:
    return [(e.kind, e.neighbour) for e in events]


# --------------------------------------------------------------------------------------------
# Unit tests, one rule each


def test_params_are_validated() -> None:
    with pytest.raises(ValueError):
        DetectorParams(t_c=0.0, recovery_hold=1.0, lost_after=2.0)
    with pytest.raises(ValueError):
        DetectorParams(t_c=0.3, recovery_hold=-1.0, lost_after=2.0)
    with pytest.raises(ValueError):
        DetectorParams(t_c=0.3, recovery_hold=1.0, lost_after=0.3)
    with pytest.raises(ValueError):
        FaultDetector(0, [1, 1, 2], PARAMS, 0.0)
    with pytest.raises(ValueError):
        FaultDetector(0, [0, 1, 2], PARAMS, 0.0)


def test_unknown_neighbour_is_rejected() -> None:
    det = make()
    with pytest.raises(ValueError, match="not a neighbour"):
        det.heard(9, FAST, boot=1, seq=1, now=0.1)
    with pytest.raises(ValueError, match="not a neighbour"):
        det.last_heard(9, FAST)


def test_initial_state_is_normal() -> None:
    det = make()
    s = det.state
    assert s.mode is VehicleMode.NORMAL
    assert not s.own_fast_failed and not s.faulty and not s.lost and not s.events
    assert dict(s.link_channel) == {1: FAST, 2: FAST, 3: FAST}
    assert all(v == 0 for v in s.lost_packets.values()) and len(s.lost_packets) == 6
    assert s.duplicates == 0


def test_no_alarm_during_grace_period() -> None:
    det = make()
    # Nobody has sent anything yet: up to t_c after start everything counts as heard.
    for k in range(4):
        s = det.update(k * DT)  # 0.0 .. 0.3 == t_c, not > t_c
        assert s.mode is VehicleMode.NORMAL and not s.events
    s = det.update(0.31)
    assert s.own_fast_failed  # silent on all, past the grace period


def test_single_silent_neighbour_is_faulty() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 1.0)  # last fast at 0.9 from everybody
    feed(det, [1, 3], 1.0, 2.0, seq0=11)  # 2 goes silent after 0.9
    assert det.update(1.2).mode is VehicleMode.NORMAL  # 1.2 - 0.9 == t_c, not yet
    s = det.update(1.3)
    assert s.faulty == {2}
    assert not s.own_fast_failed and not s.lost
    assert s.mode is VehicleMode.NEIGHBOUR_FAULTY
    assert s.link_channel[2] is SLOW and s.channel_for(1) is FAST and s.link_channel[3] is FAST
    assert s.events == (DetectorEvent("neighbour_fault", 2, 1.3, 0.9),)
    assert det.update(1.4).events == ()  # a transition is reported once


def test_all_silent_means_own_fault() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 1.0)
    det.heard(3, FAST, boot=7, seq=11, now=1.05)  # 3 is the last one heard
    s = det.update(1.3)
    assert s.faulty == {1, 2} and not s.own_fast_failed
    s = det.update(1.36)
    assert s.own_fast_failed and s.faulty == {1, 2, 3}
    assert s.mode is VehicleMode.FAULTY
    assert set(s.link_channel.values()) == {SLOW}
    assert kinds(s.events) == [("own_fault", None), ("neighbour_fault", 3)]
    assert s.events[0].silent_since == pytest.approx(1.05)


def test_own_fault_beats_lost_in_mode() -> None:
    det = make()
    s = det.update(2.5)  # nothing at all since start: own fault and everyone lost
    assert s.own_fast_failed and s.lost == {1, 2, 3} and s.faulty == {1, 2, 3}
    assert s.mode is VehicleMode.FAULTY


def test_hysteresis_of_a_neighbour() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 1.0)
    seq = feed(det, [1, 3], 1.0, 2.0, seq0=11)
    assert det.update(2.0).faulty == {2}
    # 2 comes back at 2.0 and sends every step; the hold is 1.0 s of messages.
    for k in range(10):  # messages at 2.0 .. 2.9: span 0.9 < hold
        t = 2.0 + k * DT
        det.heard(2, FAST, boot=7, seq=seq + k, now=t)
        feed(det, [1, 3], t, t + DT / 2, seq0=seq + k)
        assert det.update(t + 0.01).faulty == {2}, t
    det.heard(2, FAST, boot=7, seq=seq + 10, now=3.0)  # span 1.0 == hold
    feed(det, [1, 3], 3.0, 3.05, seq0=seq + 10)
    s = det.update(3.01)
    assert s.faulty == frozenset() and s.mode is VehicleMode.NORMAL
    assert s.events == (DetectorEvent("neighbour_recovered", 2, 3.01, None),)
    assert s.link_channel[2] is FAST


def test_time_alone_does_not_recover() -> None:
    # A single fast message after a fault: however long we wait, it never spans the hold.
    det = make(params=DetectorParams(t_c=0.3, recovery_hold=0.2, lost_after=2.0))
    feed(det, [1, 2, 3], 0.0, 1.0)
    seq = feed(det, [1, 3], 1.0, 1.5, seq0=11)
    assert det.update(1.5).faulty == {2}
    det.heard(2, FAST, boot=7, seq=seq, now=1.5)
    for t in (1.6, 1.7, 1.8, 1.9):
        feed(det, [1, 3], t - 0.05, t, seq0=seq)
        seq += 1
        assert det.update(t).faulty == {2}


def test_gap_within_the_run_restarts_the_hold() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 1.0)
    feed(det, [1, 3], 1.0, 6.0, seq0=11)
    assert det.update(1.5).faulty == {2}
    feed(det, [2], 2.0, 2.6, seq0=100)  # run from 2.0, last at 2.5
    feed(det, [2], 2.9, 3.9, seq0=110)  # gap 0.4 > t_c: a new run from 2.9
    assert det.update(3.85).faulty == {2}  # 3.8 - 2.0 would qualify, 3.8 - 2.9 does not
    feed(det, [2], 3.9, 4.0, seq0=120)
    assert det.update(3.95).faulty == frozenset()  # 3.9 - 2.9 == hold


def test_own_fault_clears_when_one_neighbour_qualifies() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 1.0)
    assert det.update(1.5).own_fast_failed
    feed(det, [1, 2], 2.0, 3.05, seq0=100)  # 1 and 2 come back, 3 stays silent
    feed(det, [3], 2.5, 3.05, seq0=100)  # 3 comes back later: its run is too short
    s = det.update(3.05)
    assert not s.own_fast_failed
    assert s.faulty == {3} and s.mode is VehicleMode.NEIGHBOUR_FAULTY
    assert kinds(s.events) == [
        ("own_recovered", None),
        ("neighbour_recovered", 1),
        ("neighbour_recovered", 2),
    ]
    assert s.link_channel[3] is SLOW and s.link_channel[1] is FAST


def test_own_fault_needs_a_qualifying_run() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 1.0)
    assert det.update(1.5).own_fast_failed
    feed(det, [1, 2, 3], 2.0, 2.5, seq0=100)  # everybody back, but only for 0.4 s
    s = det.update(2.45)
    assert s.own_fast_failed and s.faulty == {1, 2, 3}


def test_lost_after_silence_on_both_channels_and_found_on_any() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 1.0)
    feed(det, [1, 3], 1.0, 6.0, seq0=11)
    feed(det, [1, 2, 3], 0.0, 1.5, channel=SLOW)  # last slow from 2 at 1.4
    assert det.update(3.4).lost == frozenset()  # 3.4 - 1.4 == lost_after
    s = det.update(3.5)
    assert s.lost == {2} and s.faulty == {2} and s.mode is VehicleMode.LOST_NEIGHBOUR
    assert kinds(s.events) == [("lost", 2)]
    assert s.events[0].silent_since == pytest.approx(1.4)
    # Found again on a slow message: no longer lost, still faulty (fast link unproven).
    det.heard(2, SLOW, boot=7, seq=50, now=3.55)
    s = det.update(3.6)
    assert s.lost == frozenset() and s.faulty == {2}
    assert s.mode is VehicleMode.NEIGHBOUR_FAULTY
    assert s.events == (DetectorEvent("found", 2, 3.6, None),)
    # Lost again, then found on a fast message.
    s = det.update(5.6)
    assert s.lost == {2}
    det.heard(2, FAST, boot=7, seq=60, now=5.65)
    s = det.update(5.7)
    assert s.lost == frozenset() and s.faulty == {2}


def test_a_departed_neighbour_is_lost_at_the_next_update_whatever_is_in_flight() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 2.0)
    feed(det, [1, 2, 3], 0.0, 2.0, channel=SLOW)
    det.departed(2, now=2.02)  # its process died: token withdrawn
    s = det.update(2.05)  # long before t_c of silence
    assert s.lost == {2} and s.faulty == {2} and s.mode is VehicleMode.LOST_NEIGHBOUR
    assert kinds(s.events) == [("neighbour_fault", 2), ("lost", 2)]
    assert s.events[1].silent_since == pytest.approx(1.9)  # its last message, before the death
    # its plans still in flight on the slow channel do not find it again
    feed(det, [2], 2.0, 2.5, channel=SLOW, seq0=21)
    feed(det, [1, 3], 2.0, 4.0, seq0=21)
    assert det.update(2.5).lost == {2}
    # it restarts: a new boot finds it; V_F only after the hysteresis on its fast link
    det.heard(2, FAST, boot=8, seq=1, now=2.6)
    s = det.update(2.6)
    assert s.lost == frozenset() and s.faulty == {2} and kinds(s.events) == [("found", 2)]


def test_an_arrived_token_finds_a_departed_neighbour_with_a_fresh_grace_period() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 1.0)
    feed(det, [1, 2], 1.0, 2.0, seq0=11)
    det.departed(3, now=1.0)
    det.departed(3, now=1.2)  # a second report keeps the first time
    assert det.update(1.3).lost == {3}
    det.arrived(3, now=1.4)
    s = det.update(1.4)
    assert s.lost == frozenset() and s.faulty == {3}  # fast link still unproven
    det.arrived(1, now=1.5)  # a present neighbour: nothing changes
    assert det.update(1.5).events == ()


def test_sequence_gap_duplicate_and_new_boot() -> None:
    det = make()
    assert det.heard(1, FAST, boot=5, seq=10, now=0.1) == HeardResult(True, False, 0)
    assert det.heard(1, FAST, boot=5, seq=11, now=0.2) == HeardResult(True, False, 0)
    assert det.heard(1, FAST, boot=5, seq=15, now=0.3) == HeardResult(True, False, 3)
    # a duplicate (seen) and a late, reordered one (never seen, older than the newest): both
    # counted, separately; neither accepted; the timer is not refreshed
    assert det.heard(1, FAST, boot=5, seq=15, now=0.4) == HeardResult(False, True, 0)
    assert det.heard(1, FAST, boot=5, seq=12, now=0.45) == HeardResult(False, False, 0, late=True)
    assert det.heard(1, FAST, boot=5, seq=12, now=0.46) == HeardResult(False, True, 0)  # now seen
    assert det.heard(1, FAST, boot=5, seq=10, now=0.47) == HeardResult(False, True, 0)
    assert det.last_heard(1, FAST) == pytest.approx(0.3)
    # the slow channel is tracked separately
    assert det.heard(1, SLOW, boot=5, seq=12, now=0.5) == HeardResult(True, False, 0)
    assert det.heard(1, SLOW, boot=5, seq=14, now=0.6).gap == 1
    # a new boot resets tracking: low seq accepted, no gap counted
    r = det.heard(1, FAST, boot=6, seq=1, now=0.7)
    assert r == HeardResult(True, False, 0, new_boot=True)
    assert det.heard(1, FAST, boot=6, seq=3, now=0.8).gap == 1
    s = det.update(0.8)
    assert s.lost_packets[(1, FAST)] == 3  # 13, 14 of boot 5 (12 came late) and 2 of boot 6
    assert s.lost_packets[(1, SLOW)] == 1
    assert s.lost_packets[(2, FAST)] == 0
    assert (s.duplicates, s.late) == (3, 1)


def test_duplicates_do_not_keep_a_silent_link_alive() -> None:
    det = make()
    feed(det, [1, 2, 3], 0.0, 1.0)  # seq 1..10, last at 0.9
    feed(det, [1, 3], 1.0, 2.0, seq0=11)
    for k in range(10):  # 2 replays an old sample every step
        det.heard(2, FAST, boot=7, seq=10, now=1.0 + k * DT)
    s = det.update(1.3)
    assert s.faulty == {2} and s.duplicates == 10


def test_state_is_immutable() -> None:
    det = make()
    s = det.update(0.1)
    with pytest.raises(TypeError):
        s.link_channel[1] = SLOW  # type: ignore[index]
    with pytest.raises(TypeError):
        s.lost_packets[(1, FAST)] = 3  # type: ignore[index]
    with pytest.raises(AttributeError):
        s.mode = VehicleMode.FAULTY  # type: ignore[misc]


def test_no_neighbours_never_alarms() -> None:
    det = FaultDetector(0, [], PARAMS, 0.0)
    assert det.update(10.0).mode is VehicleMode.NORMAL


# --------------------------------------------------------------------------------------------
# Event-driven fleet simulation

Edge = tuple[int, int]


@dataclass(frozen=True)
class Graph:
    n: int
    edges: frozenset[Edge]

    def neighbours(self, v: int) -> list[int]:
        return sorted({b for a, b in self.edges if a == v} | {a for a, b in self.edges if b == v})


@st.composite
def graphs(draw: st.DrawFn, min_n: int = 3, max_n: int = 10) -> Graph:
    """A random connected graph with minimum degree 2: random edges, then repaired."""
    n = draw(st.integers(min_n, max_n))
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    edges = set(draw(st.lists(st.sampled_from(pairs), max_size=2 * n, unique=True)))
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in edges:
        parent[find(a)] = find(b)
    roots = sorted({find(v) for v in range(n)})
    for a, b in itertools.pairwise(roots):
        edges.add((min(a, b), max(a, b)))
    for v in range(n):
        while sum(v in e for e in edges) < 2:
            free = [u for u in range(n) if u != v and (min(u, v), max(u, v)) not in edges]
            u = draw(st.sampled_from(free))
            edges.add((min(u, v), max(u, v)))
    return Graph(n, frozenset(edges))


@dataclass(frozen=True)
class Fault:
    """Vehicle ``vehicle``'s fast channel is down for messages sent in [fail_at, restore_at)."""

    vehicle: int
    fail_at: float
    restore_at: float = math.inf

    def down(self, sender: int, receiver: int, t: float) -> bool:
        return self.vehicle in (sender, receiver) and self.fail_at <= t < self.restore_at


@dataclass
class Trace:
    times: list[float]
    states: dict[int, list[DetectorState]]
    # (receiver, sender) -> delivery time of the last fast message sent before the fault
    last_fast_before_fault: dict[Edge, float] = field(default_factory=dict)
    dropped_fast: dict[Edge, int] = field(default_factory=dict)  # (sender, receiver) -> count


Latency = Callable[[int, int, int], float]  # (sender, receiver, step) -> s


def fast_latency(seed: int, jitter: bool) -> Latency:
    """Fast-channel latency in (0, DT): per message with jitter, else constant per link."""
    rng = random.Random(seed)
    if jitter:
        return lambda i, j, k: rng.uniform(0.005, 0.095)
    per_link: dict[Edge, float] = {}

    def constant(i: int, j: int, k: int) -> float:
        if (i, j) not in per_link:
            per_link[(i, j)] = rng.uniform(0.005, 0.095)
        return per_link[(i, j)]

    return constant


def simulate(
    graph: Graph, params: DetectorParams, steps: int, fault: Fault | None, latency: Latency
) -> Trace:
    """Every vehicle sends a plan at each ``t_k = k DT`` on both channels to each neighbour; a
    fast message is dropped when sent while the fault is active (to and from the faulty
    vehicle). At each step, messages due by ``t_k`` are delivered, then every detector updates."""
    nbrs = {v: graph.neighbours(v) for v in range(graph.n)}
    dets = {v: FaultDetector(v, nbrs[v], params, start=0.0) for v in range(graph.n)}
    links = [(i, j) for i in range(graph.n) for j in nbrs[i]]
    trace = Trace(times=[], states={v: [] for v in range(graph.n)})
    heap: list[tuple[float, int, int, int, Channel, int]] = []
    order = itertools.count()
    for k in range(steps + 1):
        t = k * DT
        while heap and heap[0][0] <= t:
            at, _, receiver, sender, channel, seq = heapq.heappop(heap)
            dets[receiver].heard(sender, channel, 1000 + sender, seq, at)
        trace.times.append(t)
        for v, det in dets.items():
            trace.states[v].append(det.update(t))
        seq = k + 1  # one plan per step, same seq on both channels
        for i, j in links:
            if fault is not None and fault.down(i, j, t):
                trace.dropped_fast[(i, j)] = trace.dropped_fast.get((i, j), 0) + 1
            else:
                at = t + latency(i, j, k)
                heapq.heappush(heap, (at, next(order), j, i, FAST, seq))
                if fault is None or t < fault.fail_at:
                    trace.last_fast_before_fault[(j, i)] = at
            heapq.heappush(heap, (t + SLOW_LATENCY, next(order), j, i, SLOW, seq))
    return trace


def expected(graph: Graph, f: int, v: int) -> tuple[bool, frozenset[int]]:
    """(own_fast_failed, V_F) vehicle ``v`` should conclude when ``f``'s fast channel failed."""
    if v == f:
        return True, frozenset(graph.neighbours(f))
    if f in graph.neighbours(v):
        return False, frozenset({f})
    return False, frozenset()


def holds(s: DetectorState, want: tuple[bool, frozenset[int]]) -> bool:
    return (s.own_fast_failed, s.faulty) == want and not s.lost


def detection_times(graph: Graph, f: int, trace: Trace) -> dict[int, float]:
    """Per involved vehicle: the first update after which its conclusion holds to the end."""
    out: dict[int, float] = {}
    for v in [f, *graph.neighbours(f)]:
        want = expected(graph, f, v)
        states = trace.states[v]
        first = next(i for i, s in enumerate(states) if holds(s, want))
        assert all(holds(s, want) for s in states[first:]), (v, first)
        out[v] = trace.times[first]
    return out


def fleet_params(min_t_c: float) -> st.SearchStrategy[DetectorParams]:
    return st.builds(
        lambda t_c, hold, extra: DetectorParams(t_c, recovery_hold=hold, lost_after=t_c + extra),
        st.one_of(st.sampled_from([2 * DT, 3 * DT, 4 * DT]), st.floats(min_t_c, 4 * DT)),
        st.floats(0.3, 1.5),
        st.floats(0.5, 1.5),
    )


def test_graph_strategy_is_connected_with_min_degree_2() -> None:
    @PROPERTY
    @given(graphs())
    def check(g: Graph) -> None:
        assert all(len(g.neighbours(v)) >= 2 for v in range(g.n))
        seen, todo = {0}, [0]
        while todo:
            for u in g.neighbours(todo.pop()):
                if u not in seen:
                    seen.add(u)
                    todo.append(u)
        assert len(seen) == g.n

    check()


@PROPERTY
@given(
    graph=graphs(),
    params=fleet_params(1.5 * DT),
    data=st.data(),
    seed=st.integers(0, 2**32 - 1),
    jitter=st.booleans(),
)
def test_single_fault_is_detected_and_isolated(
    graph: Graph, params: DetectorParams, data: st.DataObject, seed: int, jitter: bool
) -> None:
    f = data.draw(st.integers(0, graph.n - 1), label="f")
    t_f = data.draw(st.floats(0.5, 2.0), label="t_f")
    t_end = t_f + params.t_c + 2 * DT + 0.8
    trace = simulate(graph, params, round(t_end / DT), Fault(f, t_f), fast_latency(seed, jitter))
    for v in range(graph.n):
        for t, s in zip(trace.times, trace.states[v], strict=True):
            if t < t_f or (v != f and f not in graph.neighbours(v)):
                assert s.mode is VehicleMode.NORMAL and not s.events, (v, t)
            assert s.duplicates == 0 and not any(s.lost_packets.values())
    det = detection_times(graph, f, trace)
    for v, t_det in det.items():
        s = trace.states[v][-1]
        if v == f:
            heard_last = max(trace.last_fast_before_fault[(f, j)] for j in graph.neighbours(f))
            assert s.mode is VehicleMode.FAULTY
            assert set(s.link_channel.values()) == {SLOW}
        else:
            heard_last = trace.last_fast_before_fault[(v, f)]
            assert s.mode is VehicleMode.NEIGHBOUR_FAULTY
            assert {n for n, c in s.link_channel.items() if c is SLOW} == {f}
        # silent for t_c after the last message heard, noticed at the next update
        assert heard_last + params.t_c < t_det + EPS
        assert t_det <= heard_last + params.t_c + DT + EPS
        # so within t_c + DT of the fault, plus the last message's latency (< DT) ...
        assert t_f + params.t_c - DT < t_det <= t_f + params.t_c + DT + 0.095 + EPS
        # ... which the step grid absorbs when t_c is a whole number of steps
        if math.isclose(params.t_c / DT, round(params.t_c / DT)):
            assert t_det <= t_f + params.t_c + DT + EPS


@PROPERTY
@given(
    graph=graphs(),
    t_c=st.floats(1.05 * DT, 4 * DT),
    seed=st.integers(0, 2**32 - 1),
    jitter=st.booleans(),
)
def test_fault_free_runs_raise_no_alarm(graph: Graph, t_c: float, seed: int, jitter: bool) -> None:
    params = DetectorParams(t_c=t_c, recovery_hold=0.5, lost_after=t_c + 0.5)
    trace = simulate(graph, params, 40, None, fast_latency(seed, jitter))
    for states in trace.states.values():
        for s in states:
            assert s.mode is VehicleMode.NORMAL and not s.events
            assert not any(s.lost_packets.values()) and s.duplicates == 0


heard_events = st.lists(
    st.tuples(
        st.integers(1, 4),  # neighbour
        st.sampled_from([FAST, SLOW]),
        st.floats(0.0, 0.5),  # time since the previous event
    ),
    max_size=40,
)


def replay(det: FaultDetector, events: list[tuple[int, Channel, float]], step: float) -> float:
    """Feed ``events`` (neighbour, channel, delay) with an update every ``step``; returns now."""
    now, next_update, seq = 0.0, step, 1
    for n, ch, delay in events:
        now += delay
        while next_update <= now:
            det.update(next_update)
            next_update += step
        det.heard(n, ch, boot=1, seq=seq, now=now)
        seq += 1
    return now


@PROPERTY
@given(events=heard_events, waits=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_without_messages_the_faulty_set_never_shrinks(
    events: list[tuple[int, Channel, float]], waits: list[float]
) -> None:
    det = FaultDetector(0, [1, 2, 3, 4], DetectorParams(0.3, 0.6, 1.0), start=0.0)
    now = replay(det, events, DT)
    prev = det.update(now)  # takes in the last messages heard
    for w in waits:
        now += w
        s = det.update(now)
        assert s.faulty >= prev.faulty and s.lost >= prev.lost
        assert s.own_fast_failed >= prev.own_fast_failed
        assert all(e.kind in ("own_fault", "neighbour_fault", "lost") for e in s.events)
        prev = s


@PROPERTY
@given(
    events=heard_events,
    t_c=st.floats(0.15, 0.6),
    extra=st.floats(0.0, 0.5),
)
def test_larger_t_c_never_alarms_earlier(
    events: list[tuple[int, Channel, float]], t_c: float, extra: float
) -> None:
    def alarm_time(tc: float) -> float:
        """The first update (every DT, up to 3 s after the last message) showing an alarm."""
        det = FaultDetector(0, [1, 2, 3, 4], DetectorParams(tc, 0.5, tc + 1.0), start=0.0)
        now, next_update, seq = 0.0, DT, 1
        for n, ch, delay in [*events, (1, SLOW, 3.0)]:
            now += delay
            while next_update <= now:
                if det.update(next_update).mode is not VehicleMode.NORMAL:
                    return next_update
                next_update += DT
            det.heard(n, ch, boot=1, seq=seq, now=now)
            seq += 1
        return math.inf

    assert alarm_time(t_c + extra) >= alarm_time(t_c)


@PROPERTY
@given(
    graph=graphs(),
    t_c=st.floats(1.5 * DT, 3 * DT),
    extra=st.floats(0.0, 2 * DT),
    data=st.data(),
    seed=st.integers(0, 2**32 - 1),
    jitter=st.booleans(),
)
def test_larger_t_c_never_detects_earlier_in_the_fleet(
    graph: Graph, t_c: float, extra: float, data: st.DataObject, seed: int, jitter: bool
) -> None:
    f = data.draw(st.integers(0, graph.n - 1), label="f")
    t_f = data.draw(st.floats(0.5, 1.5), label="t_f")
    steps = round((t_f + t_c + extra + 0.6) / DT)

    def detect(tc: float) -> dict[int, float]:
        params = DetectorParams(tc, 0.5, tc + 1.0)
        trace = simulate(graph, params, steps, Fault(f, t_f), fast_latency(seed, jitter))
        return detection_times(graph, f, trace)

    early, late = detect(t_c), detect(t_c + extra)
    assert all(late[v] >= early[v] for v in early)


def mode_changes(states: list[DetectorState]) -> list[VehicleMode]:
    return [m for m, _ in itertools.groupby(s.mode for s in states)]


@PROPERTY
@given(
    graph=graphs(),
    # t_c above the largest gap between fast arrivals (DT + jitter), or jitter breaks the run
    params=fleet_params(2 * DT),
    data=st.data(),
    seed=st.integers(0, 2**32 - 1),
    jitter=st.booleans(),
)
def test_restoring_the_channel_recovers_without_flapping(
    graph: Graph, params: DetectorParams, data: st.DataObject, seed: int, jitter: bool
) -> None:
    f = data.draw(st.integers(0, graph.n - 1), label="f")
    t_f = data.draw(st.floats(0.5, 1.5), label="t_f")
    t_r = t_f + params.t_c + 2 * DT + data.draw(st.floats(0.0, 1.5), label="duration")
    late = t_r + params.recovery_hold + params.t_c + 2 * DT
    steps = round((late + 0.5) / DT)
    trace = simulate(graph, params, steps, Fault(f, t_f, t_r), fast_latency(seed, jitter))
    involved = [f, *graph.neighbours(f)]
    for v in range(graph.n):
        states = trace.states[v]
        after = [s for t, s in zip(trace.times, states, strict=True) if t >= t_r]
        if v not in involved:
            assert all(s.mode is VehicleMode.NORMAL for s in states)
            continue
        fault_mode = VehicleMode.FAULTY if v == f else VehicleMode.NEIGHBOUR_FAULTY
        assert holds(after[0], expected(graph, f, v))  # still detected at t_r
        t_normal = next(s.at for s in after if s.mode is VehicleMode.NORMAL)
        assert t_r + params.recovery_hold <= t_normal + EPS
        assert t_normal <= late + EPS
        # no flapping: V_F only shrinks after t_r, and once normal stays normal
        for a, b in itertools.pairwise(after):
            assert b.faulty <= a.faulty and b.own_fast_failed <= a.own_fast_failed
            assert not b.lost
        assert all(s.mode is VehicleMode.NORMAL for s in after if s.at >= t_normal)
        changes = mode_changes(after)
        if jitter and v == f:
            # f's neighbours' runs start up to DT apart: f may pass through NEIGHBOUR_FAULTY
            assert changes[0] is fault_mode and changes[-1] is VehicleMode.NORMAL
            assert set(changes) <= {fault_mode, VehicleMode.NEIGHBOUR_FAULTY, VehicleMode.NORMAL}
        else:
            assert changes == [fault_mode, VehicleMode.NORMAL]
        # the fast packets dropped during the fault show as sequence gaps once it ends
        last = states[-1]
        for j in graph.neighbours(v):
            if f in (v, j):
                assert last.lost_packets[(j, FAST)] == trace.dropped_fast[(j, v)]
            assert last.lost_packets[(j, SLOW)] == 0
