"""The agreed separating planes' protocol (agents.planes) as pure functions: two vehicles
exchanging acks through random delays and losses always share a plane, and the rows of a
plane seen from both sides are exact mirrors."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.planes import (
    BOOTSTRAP,
    PlaneBook,
    PlaneStart,
    confirmed,
    kept_after_drop,
    may_add,
    plane_rows,
    positions_at,
)

H = 3


def _book(j: int) -> PlaneBook:
    return PlaneBook(PlaneStart((0.0, 0.0), {j: (5.0, 0.0)}), H, slots=4)


# per message: None (lost) or its delay in steps (>= 1: the receiver uses it from that step)
deliveries = st.lists(st.one_of(st.none(), st.integers(1, 8)), min_size=40, max_size=40)


@settings(max_examples=300, deadline=None)
@given(
    to_b=deliveries,
    to_a=deliveries,
    keeps_a=st.lists(st.booleans(), min_size=40, max_size=40),
    keeps_b=st.lists(st.booleans(), min_size=40, max_size=40),
)
def test_two_vehicles_always_share_a_plane(
    to_b: list[int | None], to_a: list[int | None], keeps_a: list[bool], keeps_b: list[bool]
) -> None:
    """Vehicle 0 and 1 run the protocol step by step: each uses the freshest message of the
    other delivered so far (its step and its acks), drops what that ack allows and adds the
    plane of that message's step when its (drawn) feasibility check passes."""
    books = {0: _book(1), 1: _book(0)}
    sent: dict[int, list[tuple[int, int, tuple[int, ...]]]] = {0: [], 1: []}  # (arrival, k, acks)
    delays = {0: to_b, 1: to_a}
    checks = {0: keeps_a, 1: keeps_b}
    dummy = np.zeros((H + 1, 4))
    for k in range(40):
        for me, other in ((0, 1), (1, 0)):
            arrived = [(m, acks) for at, m, acks in sent[other] if at <= k]
            latest = max(arrived, default=None)
            acked = latest[1] if latest is not None else None
            plan = (latest[0], dummy) if latest is not None else None
            ok = checks[me][k]
            books[me].update(other, acked, plan, lambda own, theirs, ok=ok: ok)
        for me, other in ((0, 1), (1, 0)):
            books[me].remember_own(k, dummy)
            delay = delays[me][k]
            if delay is not None:
                sent[me].append((k + delay, k, books[me].acks()[other]))
        common = set(books[0].sets[1]) & set(books[1].sets[0])
        assert common, (k, sorted(books[0].sets[1]), sorted(books[1].sets[0]))
        assert all(len(b.sets[o]) <= 4 for b, o in ((books[0], 1), (books[1], 0)))


def test_fresh_messages_keep_two_planes() -> None:
    """With every message delivered the next step, the sets settle on the last two planes."""
    books = {0: _book(1), 1: _book(0)}
    last: dict[int, tuple[int, tuple[int, ...]]] = {}
    dummy = np.zeros((H + 1, 4))
    for k in range(10):
        for me, other in ((0, 1), (1, 0)):
            got = last.get(other)
            plan = (got[0], dummy) if got is not None else None
            books[me].update(other, got[1] if got else None, plan, lambda own, theirs: True)
        for me, other in ((0, 1), (1, 0)):
            books[me].remember_own(k, dummy)
            last[me] = (k, books[me].acks()[other])
    assert sorted(books[0].sets[1]) == sorted(books[1].sets[0]) == [7, 8]


def test_the_rules() -> None:
    assert confirmed([BOOTSTRAP, 3, 5], None) is None
    assert confirmed([BOOTSTRAP, 3, 5], [BOOTSTRAP, 3, 4]) == 3
    assert confirmed([3, 5], [4]) is None
    assert kept_after_drop([BOOTSTRAP, 3, 5], 3) == [3, 5]
    assert kept_after_drop([BOOTSTRAP, 3, 5], None) == [BOOTSTRAP, 3, 5]
    assert may_add([BOOTSTRAP, 3], 5, slots=3)
    assert not may_add([BOOTSTRAP, 3, 4], 5, slots=3)  # full: refused, nothing dropped
    assert not may_add([BOOTSTRAP, 3], 3)
    assert not may_add([BOOTSTRAP, 5], 3)  # older than the newest held


def test_positions_are_held_beyond_the_plan() -> None:
    states = np.arange(4 * (H + 1), dtype=np.float64).reshape(H + 1, 4)
    # plan of step 10 seen at step 11: rows 2, 3 then held at row 3
    np.testing.assert_array_equal(positions_at(states, 10, 11, H), states[[2, 3, 3], :2])


@settings(max_examples=200, deadline=None)
@given(
    a=st.lists(st.floats(-50, 50), min_size=2 * H, max_size=2 * H),
    b=st.lists(st.floats(-50, 50), min_size=2 * H, max_size=2 * H),
)
def test_the_two_sides_rows_are_exact_mirrors(a: list[float], b: list[float]) -> None:
    """Both sides compute the rows from the same two arrays: normals exactly opposite, the
    same midpoint, so positions keeping both rows are d_min apart."""
    own, theirs = np.array(a).reshape(H, 2), np.array(b).reshape(H, 2)
    mine, mirror = plane_rows(own, theirs, 4.0, 1e-6), plane_rows(theirs, own, 4.0, 1e-6)
    if mine is None:
        assert mirror is None
        return
    assert mirror is not None
    np.testing.assert_array_equal(mine[0], -mirror[0])
    mid, mirrored = (own + theirs) / 2.0, (theirs + own) / 2.0
    np.testing.assert_array_equal(mid, mirrored)
    np.testing.assert_array_equal(
        np.einsum("hk,hk->h", mine[0], mid), -np.einsum("hk,hk->h", mirror[0], mirrored)
    )
    # the two bounds sum to d_min + 2 eps (up to the rounding of adding d_min/2 + eps)
    np.testing.assert_allclose(mine[1] + mirror[1], 4.0 + 2e-6, atol=1e-9)


def test_a_plane_repeating_a_held_one_is_not_added_and_a_new_one_is() -> None:
    """A steady pair makes the same plane every step: its rows repeat a held plane's (to
    REPEAT_TOL) and it is not added (refusing is always allowed); a plane that differs is."""
    from types import SimpleNamespace

    from agents.plane_terms import step_planes

    book = _book(2)
    config = SimpleNamespace(horizon=H, neighbours=(2,), d_min=4.0)

    def at_rest(x: float, y: float) -> np.ndarray:
        states = np.zeros((H + 1, 4))
        states[:, :2] = (x, y)
        return states

    ours = at_rest(0.0, 0.0)  # where the start plane has us, and where we stay
    for k, theirs in enumerate((at_rest(5.0, 0.0), at_rest(5.0, 0.0), at_rest(5.0, 3.0))):
        book.remember_own(k, ours)
        plan = SimpleNamespace(step=k, states=theirs, acks=None)
        situation = SimpleNamespace(k=k + 1, plans={2: plan})
        step_planes(book, config, situation, ours, 1e-6)  # type: ignore[arg-type]
        held = sorted(book.sets[2])
        assert held == ([BOOTSTRAP] if k < 2 else [BOOTSTRAP, 2]), (k, held)
