from __future__ import annotations

import math
from itertools import pairwise
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bus.delay_line import DelayLine

times = st.floats(min_value=0.0, max_value=10.0, allow_nan=False)
delays = st.floats(min_value=0.0, max_value=3.0, allow_nan=False)


# -- validation --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"latency": -0.1}, "latency"),
        ({"latency": math.nan}, "latency"),
        ({"latency": math.inf}, "latency"),
        ({"latency": True}, "latency"),
        ({"latency": 0.1, "jitter": -1.0}, "jitter"),
        ({"latency": 0.1, "jitter": math.inf}, "jitter"),
        ({"latency": 0.1, "loss": -0.01}, "loss"),
        ({"latency": 0.1, "loss": 1.01}, "loss"),
        ({"latency": 0.1, "loss": math.nan}, "loss"),
    ],
)
def test_bad_parameters_raise_naming_them(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        DelayLine(**kwargs)


def test_bad_rng_raises() -> None:
    with pytest.raises(ValueError, match="rng"):
        DelayLine(0.1, rng=np.random.RandomState(0))  # type: ignore[arg-type]


def test_set_params_validates_and_is_atomic() -> None:
    line: DelayLine[int] = DelayLine(0.5, jitter=0.1, loss=0.2)
    with pytest.raises(ValueError, match="loss"):
        line.set_params(latency=1.0, loss=2.0)
    assert (line.latency, line.jitter, line.loss) == (0.5, 0.1, 0.2)
    with pytest.raises(ValueError, match="jitter"):
        line.set_params(jitter=-1.0)
    line.set_params(loss=0.0)
    assert (line.latency, line.jitter, line.loss) == (0.5, 0.1, 0.0)


@pytest.mark.parametrize("now", [math.nan, math.inf, -math.inf])
def test_push_rejects_non_finite_time(now: float) -> None:
    line: DelayLine[int] = DelayLine(0.1)
    with pytest.raises(ValueError, match="now"):
        line.push(1, now)
    assert len(line) == 0


@pytest.mark.parametrize("now", [True, "1.0", None, 1j])
def test_push_rejects_a_time_that_is_not_a_real_number(now: object) -> None:
    line: DelayLine[int] = DelayLine(0.1)
    with pytest.raises(ValueError, match="now"):
        line.push(1, now)  # type: ignore[arg-type]
    assert len(line) == 0


@pytest.mark.parametrize("now", [1, np.float64(1.0), np.int64(1)])
def test_push_accepts_any_real_time(now: float) -> None:
    line: DelayLine[int] = DelayLine(0.1)
    assert line.push(1, now)
    assert line.pop_due(1.1) == [1]


# -- behaviour ---------------------------------------------------------------------------------


def test_release_exactly_at_latency() -> None:
    line: DelayLine[str] = DelayLine(0.75)
    assert line.push("a", 10.0)
    assert len(line) == 1
    assert line.next_release() == 10.75
    assert line.pop_due(10.749999) == []
    assert line.pop_due_timed(10.75) == [(10.75, "a")]
    assert len(line) == 0
    assert line.next_release() is None


def test_zero_latency_is_immediate() -> None:
    line: DelayLine[int] = DelayLine(0.0)
    line.push(1, 3.0)
    line.push(2, 3.0)
    assert line.pop_due(3.0) == [1, 2]


def test_fifo_when_latency_drops() -> None:
    line: DelayLine[str] = DelayLine(2.0)
    line.push("slow", 0.0)  # release 2.0
    line.set_params(latency=0.1)
    line.push("fast", 0.5)  # would be 0.6, queues behind "slow"
    assert line.pop_due(1.0) == []
    assert line.pop_due_timed(2.0) == [(2.0, "slow"), (2.0, "fast")]


def test_set_params_only_affects_later_pushes() -> None:
    line: DelayLine[int] = DelayLine(1.0)
    line.push(1, 0.0)
    line.set_params(latency=3.0)
    line.push(2, 0.0)
    assert line.pop_due_timed(5.0) == [(1.0, 1), (3.0, 2)]


def test_clear_returns_items() -> None:
    line: DelayLine[int] = DelayLine(1.0)
    for i in range(3):
        line.push(i, float(i))
    assert line.clear() == [0, 1, 2]
    assert len(line) == 0
    assert line.pop_due(100.0) == []


def test_drop_in_flight_keeps_what_is_due() -> None:
    line: DelayLine[int] = DelayLine(0.0, reorder=0.5, rng=np.random.default_rng(2))
    for i in range(20):
        line.push(i, 0.1 * i)
    due = [i for r, i in sorted((r, i) for r, i in _peek(line)) if r <= 1.0]
    dropped = line.drop_in_flight(1.0)
    assert sorted(dropped) == dropped and not set(dropped) & set(due)
    assert line.pop_due(math.inf) == due
    assert len(due) + len(dropped) == 20


def _peek(line: DelayLine[int]) -> list[tuple[float, int]]:
    """(release, item) of everything queued, without changing the line."""
    copy: DelayLine[int] = DelayLine(0.0)
    copy._fifo = line._fifo.copy()
    copy._late = list(line._late)
    return copy.pop_due_timed(math.inf)


def test_loss_one_drops_everything_and_loss_zero_nothing() -> None:
    lossy: DelayLine[int] = DelayLine(0.0, loss=1.0, rng=np.random.default_rng(1))
    assert not any(lossy.push(i, 0.0) for i in range(100))
    assert len(lossy) == 0
    perfect: DelayLine[int] = DelayLine(0.0, loss=0.0, rng=np.random.default_rng(1))
    assert all(perfect.push(i, 0.0) for i in range(100))
    assert perfect.pop_due(0.0) == list(range(100))


def test_jitter_stays_in_bounds_and_varies() -> None:
    line: DelayLine[int] = DelayLine(1.0, jitter=0.5, rng=np.random.default_rng(3))
    releases = []
    for i in range(200):
        line.push(i, 10.0 * i)  # far apart: the FIFO clamp never applies
        (release, item) = line.pop_due_timed(math.inf)[0]
        assert item == i
        releases.append(release - 10.0 * i)
    assert min(releases) >= 1.0
    assert max(releases) <= 1.5
    assert max(releases) - min(releases) > 0.3  # really random


@given(
    latency=delays,
    jitter=delays,
    pushes=st.lists(st.tuples(times, st.booleans()), max_size=60),
    seed=st.integers(0, 2**32 - 1),
)
def test_never_early_in_order_and_lossless(
    latency: float, jitter: float, pushes: list[tuple[float, bool]], seed: int
) -> None:
    """Pushes at non-decreasing times, polls interleaved (the bool): no item is released before
    push time + latency, nor later than the latest release bound so far; FIFO; nothing lost."""
    line: DelayLine[int] = DelayLine(latency, jitter, 0.0, np.random.default_rng(seed))
    push_times = sorted(t for t, _ in pushes)
    released: list[tuple[float, int]] = []
    bound = -math.inf
    for i, (now, (_, poll)) in enumerate(zip(push_times, pushes, strict=True)):
        assert line.push(i, now)
        bound = max(bound, now + latency + jitter)
        if poll:
            for release, item in line.pop_due_timed(now):
                assert release <= now  # due
                released.append((release, item))
        head = line.next_release()
        assert head is None or head <= bound
    released.extend(line.pop_due_timed(math.inf))
    assert [item for _, item in released] == list(range(len(push_times)))
    for release, item in released:
        assert release >= push_times[item] + latency
        assert release <= max(push_times[j] + latency + jitter for j in range(item + 1)) + 1e-9
    release_times = [r for r, _ in released]
    assert release_times == sorted(release_times)
    assert len(line) == 0


@given(
    latency=delays,
    pushes=st.lists(times, max_size=40),
    poll_at=times,
)
def test_pop_due_returns_exactly_the_due_prefix(
    latency: float, pushes: list[float], poll_at: float
) -> None:
    line: DelayLine[int] = DelayLine(latency)
    for i, t in enumerate(sorted(pushes)):
        line.push(i, t)
    due = line.pop_due(poll_at)
    expected = [i for i, t in enumerate(sorted(pushes)) if t + latency <= poll_at]
    assert due == expected
    assert len(line) == len(pushes) - len(expected)


@given(
    loss=st.floats(min_value=0.05, max_value=0.95),
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(50, 300),
)
def test_seeded_loss_is_reproducible(loss: float, seed: int, n: int) -> None:
    def run(s: int) -> list[bool]:
        line: DelayLine[int] = DelayLine(0.2, jitter=0.1, loss=loss, rng=np.random.default_rng(s))
        kept = [line.push(i, i * 0.01) for i in range(n)]
        assert line.pop_due(math.inf) == [i for i in range(n) if kept[i]]
        return kept

    first = run(seed)
    assert run(seed) == first


def test_loss_rate_matches_probability() -> None:
    line: DelayLine[int] = DelayLine(0.0, loss=0.3, rng=np.random.default_rng(42))
    kept = sum(line.push(i, 0.0) for i in range(10_000))
    assert 6700 <= kept <= 7300  # 7000 expected, sd about 46


def test_different_seeds_give_different_loss_patterns() -> None:
    def pattern(seed: int) -> list[bool]:
        line: DelayLine[int] = DelayLine(0.0, loss=0.5, rng=np.random.default_rng(seed))
        return [line.push(i, 0.0) for i in range(200)]

    assert pattern(42) == pattern(42)
    assert pattern(42) != pattern(43)


# -- duplication and reordering ----------------------------------------------------------------

probabilities = st.sampled_from([0.0, 0.1, 0.5, 1.0])


@given(
    latency=delays,
    jitter=st.sampled_from([0.0, 0.05, 0.5]),
    duplicate=probabilities,
    reorder=probabilities,
    reorder_delay=st.sampled_from([0.0, 0.15, 1.0]),
    pushes=st.lists(st.tuples(times, st.booleans()), max_size=60),
    seed=st.integers(0, 2**32 - 1),
)
def test_keeps_order_except_for_copies_selected_for_reordering(
    latency: float,
    jitter: float,
    duplicate: float,
    reorder: float,
    reorder_delay: float,
    pushes: list[tuple[float, bool]],
    seed: int,
) -> None:
    """The invariant with duplication and reordering: each item i has one FIFO slot s_i
    (non-decreasing in push order, never before push time + latency, never after the latest
    push + latency + jitter so far); each of its copies (2 if duplicated) is released at s_i,
    or at exactly s_i + reorder_delay if it was selected for reordering; nothing else changes
    (copies not selected come out in push order); pop order is release order; the counters
    count exactly the injected copies and the selected ones; nothing is lost."""
    line: DelayLine[int] = DelayLine(
        latency,
        jitter,
        0.0,
        np.random.default_rng(seed),
        duplicate=duplicate,
        reorder=reorder,
        reorder_delay=reorder_delay,
    )
    push_times = sorted(t for t, _ in pushes)
    copies: list[int] = []
    selected: list[int] = []
    released: list[tuple[float, int]] = []
    for i, (now, (_, poll)) in enumerate(zip(push_times, pushes, strict=True)):
        dup0, ro0 = line.duplicated, line.reordered
        assert line.push(i, now)
        copies.append(1 + line.duplicated - dup0)
        selected.append(line.reordered - ro0)
        assert copies[-1] in (1, 2) and 0 <= selected[-1] <= copies[-1]
        if poll:
            batch = line.pop_due_timed(now)
            assert all(release <= now for release, _ in batch)
            released.extend(batch)
    released.extend(line.pop_due_timed(math.inf))
    assert len(line) == 0
    assert [r for r, _ in released] == sorted(r for r, _ in released)
    assert line.duplicated == sum(c - 1 for c in copies)
    assert line.reordered == sum(selected)
    if duplicate == 0.0:
        assert line.duplicated == 0
    if reorder == 0.0:
        assert line.reordered == 0
    by_item: dict[int, list[float]] = {}
    for release, item in released:
        by_item.setdefault(item, []).append(release)
    assert sorted(by_item) == list(range(len(push_times)))
    slots: list[float] = []
    for i, t in enumerate(push_times):
        rs = sorted(by_item[i])
        assert len(rs) == copies[i]
        in_order = copies[i] - selected[i]
        slot = rs[0] if in_order else rs[0] - reorder_delay
        for n, r in enumerate(rs):
            expected = slot if n < in_order else slot + reorder_delay
            assert r == pytest.approx(expected, abs=1e-9)
        assert slot >= t + latency - 1e-9
        assert slot <= max(push_times[j] + latency + jitter for j in range(i + 1)) + 1e-9
        slots.append(slot)
    assert all(b >= a - 1e-9 for a, b in pairwise(slots))
    fifo_items = [
        item
        for release, item in released
        if selected[item] < copies[item] and release == pytest.approx(slots[item], abs=1e-9)
    ]
    assert fifo_items == sorted(fifo_items)


def test_reordered_message_is_overtaken_and_others_keep_their_slots() -> None:
    line: DelayLine[str] = DelayLine(0.0, reorder=1.0, reorder_delay=0.15)
    line.push("late", 0.0)
    line.set_params(reorder=0.0)
    line.push("next", 0.1)
    line.push("after", 0.2)
    assert line.next_release() == 0.1
    assert line.pop_due_timed(0.1) == [(0.1, "next")]
    assert line.pop_due_timed(0.2) == [(0.15, "late"), (0.2, "after")]
    assert line.reordered == 1 and line.duplicated == 0


def test_duplicate_one_delivers_every_message_twice() -> None:
    line: DelayLine[int] = DelayLine(0.5, duplicate=1.0, rng=np.random.default_rng(0))
    for i in range(3):
        assert line.push(i, float(i))
    assert len(line) == 6
    assert line.duplicated == 3
    assert line.pop_due(10.0) == [0, 0, 1, 1, 2, 2]


def test_clear_returns_every_copy_in_push_order() -> None:
    line: DelayLine[int] = DelayLine(0.0, duplicate=1.0, reorder=0.5, rng=np.random.default_rng(5))
    for i in range(20):
        line.push(i, 0.0)
    assert line.clear() == [i for i in range(20) for _ in range(2)]
    assert len(line) == 0 and line.next_release() is None


def test_duplication_and_reordering_rates_match_probabilities() -> None:
    line: DelayLine[int] = DelayLine(0.0, duplicate=0.1, reorder=0.1, rng=np.random.default_rng(7))
    for i in range(10_000):
        line.push(i, i * 0.1)
    assert 880 <= line.duplicated <= 1120  # 1000 expected, sd 30
    copies = 10_000 + line.duplicated
    assert abs(line.reordered - 0.1 * copies) <= 4 * math.sqrt(0.09 * copies)


def test_zero_duplicate_and_reorder_draw_nothing_extra() -> None:
    """Lines without duplication/reordering draw exactly the samples they always did, so seeded
    runs of existing scenarios are unchanged."""
    plain: DelayLine[int] = DelayLine(0.1, jitter=0.2, loss=0.3, rng=np.random.default_rng(11))
    explicit: DelayLine[int] = DelayLine(
        0.1, jitter=0.2, loss=0.3, rng=np.random.default_rng(11), duplicate=0.0, reorder=0.0
    )
    for i in range(200):
        assert plain.push(i, i * 0.05) == explicit.push(i, i * 0.05)
    assert plain.pop_due_timed(math.inf) == explicit.pop_due_timed(math.inf)


@pytest.mark.parametrize("name", ["duplicate", "reorder", "reorder_delay"])
@pytest.mark.parametrize("value", [-0.1, math.nan, True, 1.5])
def test_bad_duplication_and_reordering_parameters_raise(name: str, value: float) -> None:
    if name == "reorder_delay" and value == 1.5:
        return  # a valid delay
    with pytest.raises(ValueError, match=name):
        DelayLine(0.1, **{name: value})  # type: ignore[arg-type]
    line: DelayLine[int] = DelayLine(0.1)
    with pytest.raises(ValueError, match=name):
        line.set_params(**{name: value})  # type: ignore[arg-type]
    assert (line.duplicate, line.reorder, line.reorder_delay) == (0.0, 0.0, 0.15)
