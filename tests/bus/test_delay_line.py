from __future__ import annotations

import math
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
