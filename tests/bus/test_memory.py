"""What the in-memory transport promises beyond the Transport contract: synchronous,
deterministic delivery (including to the publisher's own subscriptions) and strict validation."""

from __future__ import annotations

import pytest

from bus.memory import InMemoryBus, InMemoryTransport
from bus.transport import Subscription


def test_delivery_is_synchronous_in_subscription_order_including_own() -> None:
    bus = InMemoryBus()
    a, b = InMemoryTransport(bus), bus.transport()
    log: list[str] = []
    b.subscribe("k/**", lambda key, p: log.append(f"b1:{key}:{p.decode()}"))
    a.subscribe("k/x", lambda key, p: log.append(f"a:{key}:{p.decode()}"))
    b.subscribe("k/*", lambda key, p: log.append(f"b2:{key}:{p.decode()}"))
    a.publish("k/x", b"1")  # delivered before publish returns
    assert log == ["b1:k/x:1", "a:k/x:1", "b2:k/x:1"]
    a.publish("k/y/z", b"2")
    assert log[3:] == ["b1:k/y/z:2"]


def test_payload_is_passed_as_bytes() -> None:
    bus = InMemoryBus()
    t = InMemoryTransport(bus)
    got: list[object] = []
    t.subscribe("k", lambda key, p: got.append(p))
    t.publish("k", bytearray(b"ab"))  # type: ignore[arg-type]
    assert got == [b"ab"]
    assert type(got[0]) is bytes


def test_separate_buses_are_isolated() -> None:
    one, two = InMemoryTransport(InMemoryBus()), InMemoryTransport(InMemoryBus())
    got: list[str] = []
    two.subscribe("**", lambda key, p: got.append(key))
    one.publish("a/b", b"x")
    assert got == []


def test_close_subscription_and_transport() -> None:
    bus = InMemoryBus()
    a, b = InMemoryTransport(bus), InMemoryTransport(bus)
    got: list[str] = []
    sub = b.subscribe("k", lambda key, p: got.append("sub"))
    b.subscribe("k", lambda key, p: got.append("other"))
    a.subscribe("k", lambda key, p: got.append("a"))
    assert bus.key_exprs() == ["k", "k", "k"]
    sub.close()
    sub.close()
    a.publish("k", b"")
    assert got == ["other", "a"]
    b.close()
    assert b.closed
    assert bus.subscription_count == 1
    a.publish("k", b"")
    assert got == ["other", "a", "a"]
    with pytest.raises(RuntimeError, match="closed"):
        b.publish("k", b"")
    with pytest.raises(RuntimeError, match="closed"):
        b.subscribe("k", lambda key, p: None)
    b.close()  # idempotent
    a.close()
    assert bus.subscription_count == 0


def test_subscription_closed_during_delivery_gets_nothing_more() -> None:
    bus = InMemoryBus()
    t = InMemoryTransport(bus)
    got: list[str] = []
    subs: list[Subscription] = []

    def first(key: str, payload: bytes) -> None:
        got.append("first")
        subs[1].close()

    def second(key: str, payload: bytes) -> None:
        got.append("second")

    subs.append(t.subscribe("k", first))
    subs.append(t.subscribe("k", second))
    t.publish("k", b"")
    assert got == ["first"]
    t.publish("k", b"")
    assert got == ["first", "first"]


def test_subscription_made_during_delivery_starts_with_the_next_sample() -> None:
    t = InMemoryTransport(InMemoryBus())
    late: list[bytes] = []

    def record(key: str, payload: bytes) -> None:
        late.append(payload)

    def subscribe_more(key: str, payload: bytes) -> None:
        if payload == b"1":
            t.subscribe("k", record)

    t.subscribe("k", subscribe_more)
    t.publish("k", b"1")
    assert late == []
    t.publish("k", b"2")
    assert late == [b"2"]


def test_handler_errors_propagate_after_full_delivery() -> None:
    bus = InMemoryBus()
    t = InMemoryTransport(bus)
    got: list[str] = []

    def boom(key: str, payload: bytes) -> None:
        raise KeyError("boom")

    t.subscribe("k", boom)
    t.subscribe("k", lambda key, p: got.append("after"))
    with pytest.raises(KeyError, match="boom"):
        t.publish("k", b"")
    assert got == ["after"]
    t.subscribe("k", boom)
    with pytest.raises(ExceptionGroup) as info:
        t.publish("k", b"")
    assert len(info.value.exceptions) == 2
    assert got == ["after", "after"]


@pytest.mark.parametrize("key", ["", "a/*", "a/**", "/a", "a//b", "a$b", "a?"])
def test_publish_rejects_invalid_keys(key: str) -> None:
    t = InMemoryTransport(InMemoryBus())
    with pytest.raises(ValueError, match="key"):
        t.publish(key, b"")


@pytest.mark.parametrize("expr", ["", "a/***", "/a", "a//b", "a*b", "$*"])
def test_subscribe_rejects_invalid_expressions(expr: str) -> None:
    t = InMemoryTransport(InMemoryBus())
    with pytest.raises(ValueError, match="key expression"):
        t.subscribe(expr, lambda key, p: None)
