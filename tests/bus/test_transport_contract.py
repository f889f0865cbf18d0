"""The Transport contract: one suite, run over every implementation in TRANSPORTS.

To add an implementation, append its name to ``TRANSPORTS`` and teach ``make_transport_pair``
to build two connected endpoints for it. The tests never assume synchronous delivery: they wait
with a deadline (``wait_until``), and to check that something was *not* delivered they publish a
marker afterwards from the same publisher and wait for it (per-publisher order is part of the
contract), so everything published before the marker has been dispatched by then.
"""

from __future__ import annotations

import contextlib
import threading
import uuid
from collections.abc import Iterator

import pytest

from bus.memory import InMemoryBus, InMemoryTransport
from bus.transport import Transport
from bus.zenoh_transport import ZenohTransport
from tests.helpers import wait_until

TRANSPORTS = ["memory", "zenoh"]

SYNC_TIMEOUT = 10.0
"""Deadline (s) for a subscription to become effective (generous: a loaded machine)."""


@contextlib.contextmanager
def make_transport_pair(name: str) -> Iterator[tuple[Transport, Transport]]:
    """Two endpoints of implementation ``name`` that can reach each other.

    ``zenoh``: a router session of this process listening on a free loopback port and two
    client sessions connected to it (the fleet's topology); all three closed afterwards.
    """
    with contextlib.ExitStack() as stack:
        if name == "memory":
            bus = InMemoryBus()
            a, b = InMemoryTransport(bus), InMemoryTransport(bus)
        elif name == "zenoh":
            router = ZenohTransport.router()
            stack.callback(router.close)
            za = ZenohTransport.client(router.listen_endpoints)
            stack.callback(za.close)
            zb = ZenohTransport.client(router.listen_endpoints)
            stack.callback(zb.close)
            a, b = za, zb
        else:  # pragma: no cover - a new entry in TRANSPORTS without a factory
            raise ValueError(f"no factory for transport {name!r}")
        stack.callback(b.close)
        stack.callback(a.close)
        yield a, b


@pytest.fixture(params=TRANSPORTS)
def transport_pair(request: pytest.FixtureRequest) -> Iterator[tuple[Transport, Transport]]:
    with make_transport_pair(request.param) as pair:
        yield pair


@pytest.fixture
def prefix() -> str:
    """A key prefix unique to the test, so concurrent runs on a real network do not mix."""
    return f"contract/{uuid.uuid4().hex}"


class Recorder:
    """A thread-safe handler that records (key, payload) in arrival order."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[tuple[str, bytes]] = []

    def __call__(self, key: str, payload: bytes) -> None:
        with self._lock:
            self._items.append((key, payload))

    @property
    def items(self) -> list[tuple[str, bytes]]:
        with self._lock:
            return list(self._items)

    @property
    def keys(self) -> list[str]:
        return [k for k, _ in self.items]

    def has(self, key: str, payload: bytes | None = None) -> bool:
        return any(k == key and (payload is None or p == payload) for k, p in self.items)


def sync(pub: Transport, sub: Transport, prefix: str) -> None:
    """Wait until subscriptions already declared on ``sub`` are effective for ``pub``.

    A network transport propagates subscriptions asynchronously; declaring one more and pinging
    it until a ping arrives bounds that delay (declarations propagate in order).
    """
    pings = Recorder()
    s = sub.subscribe(f"{prefix}/sync", pings)
    try:

        def pinged() -> bool:
            pub.publish(f"{prefix}/sync", b"ping")
            return bool(pings.items)

        wait_until(pinged, timeout=SYNC_TIMEOUT, message="subscription never became effective")
    finally:
        s.close()


def test_exact_payload_bytes_delivered(
    transport_pair: tuple[Transport, Transport], prefix: str
) -> None:
    a, b = transport_pair
    rec = Recorder()
    b.subscribe(f"{prefix}/data", rec)
    sync(a, b, prefix)
    payloads = [b"", b"\x00", bytes(range(256)), b"\xff" * 10_000, "ünïcödé".encode()]
    for p in payloads:
        a.publish(f"{prefix}/data", p)
    wait_until(lambda: len(rec.items) == len(payloads), message=f"got {len(rec.items)}")
    assert rec.items == [(f"{prefix}/data", p) for p in payloads]
    assert all(type(p) is bytes for _, p in rec.items)


def test_single_star_matches_exactly_one_chunk(
    transport_pair: tuple[Transport, Transport], prefix: str
) -> None:
    a, b = transport_pair
    rec = Recorder()
    b.subscribe(f"{prefix}/v/*/fast", rec)
    sync(a, b, prefix)
    for key in ("v/1/fast", "v/1/slow", "v/1/x/fast", "v/fast", "w/1/fast", "v/22/fast"):
        a.publish(f"{prefix}/{key}", key.encode())
    a.publish(f"{prefix}/v/marker/fast", b"marker")
    wait_until(lambda: rec.has(f"{prefix}/v/marker/fast"))
    assert rec.keys == [f"{prefix}/v/1/fast", f"{prefix}/v/22/fast", f"{prefix}/v/marker/fast"]


def test_double_star_matches_zero_or_more_chunks(
    transport_pair: tuple[Transport, Transport], prefix: str
) -> None:
    a, b = transport_pair
    rec = Recorder()
    b.subscribe(f"{prefix}/ctl/**", rec)
    sync(a, b, prefix)
    keys = ("ctl", "ctl/start", "ctlx", "ctl/fault/3", "other/ctl/x", "ctl/a/b/c/d")
    for key in keys:
        a.publish(f"{prefix}/{key}", key.encode())
    a.publish(f"{prefix}/ctl/marker", b"marker")
    wait_until(lambda: rec.has(f"{prefix}/ctl/marker"))
    assert rec.items == [
        (f"{prefix}/ctl", b"ctl"),
        (f"{prefix}/ctl/start", b"ctl/start"),
        (f"{prefix}/ctl/fault/3", b"ctl/fault/3"),
        (f"{prefix}/ctl/a/b/c/d", b"ctl/a/b/c/d"),
        (f"{prefix}/ctl/marker", b"marker"),
    ]


def test_non_matching_keys_not_delivered(
    transport_pair: tuple[Transport, Transport], prefix: str
) -> None:
    a, b = transport_pair
    rec = Recorder()
    everything = Recorder()
    b.subscribe(f"{prefix}/telemetry/1", rec)
    b.subscribe(f"{prefix}/**", everything)
    sync(a, b, prefix)
    for key in ("telemetry/2", "telemetry/1/x", "telemetry", "telemetry/10", "v/1/fast"):
        a.publish(f"{prefix}/{key}", b"no")
    a.publish(f"{prefix}/telemetry/1", b"yes")
    wait_until(lambda: rec.has(f"{prefix}/telemetry/1"))
    assert rec.items == [(f"{prefix}/telemetry/1", b"yes")]

    def data() -> list[str]:
        return [k for k in everything.keys if not k.endswith("/sync")]

    wait_until(lambda: len(data()) == 6, message="the non-matching samples were not even sent")
    assert data()[-1] == f"{prefix}/telemetry/1"


def test_order_per_publisher_preserved(
    transport_pair: tuple[Transport, Transport], prefix: str
) -> None:
    a, b = transport_pair
    rec = Recorder()
    b.subscribe(f"{prefix}/seq/*", rec)
    sync(a, b, prefix)
    n = 200
    for i in range(n):
        a.publish(f"{prefix}/seq/{i % 3}", i.to_bytes(4, "big"))
    wait_until(lambda: len(rec.items) >= n, message=f"got {len(rec.items)} of {n}")
    assert [int.from_bytes(p, "big") for _, p in rec.items] == list(range(n))
    assert [k for k, _ in rec.items] == [f"{prefix}/seq/{i % 3}" for i in range(n)]


def test_closed_subscription_gets_nothing_more(
    transport_pair: tuple[Transport, Transport], prefix: str
) -> None:
    a, b = transport_pair
    closed = Recorder()
    still_open = Recorder()
    sub = b.subscribe(f"{prefix}/data", closed)
    b.subscribe(f"{prefix}/data", still_open)
    sync(a, b, prefix)
    a.publish(f"{prefix}/data", b"before")
    wait_until(lambda: closed.has(f"{prefix}/data", b"before"))
    sub.close()
    for i in range(5):
        a.publish(f"{prefix}/data", f"after-{i}".encode())
    a.publish(f"{prefix}/data", b"marker")
    wait_until(lambda: still_open.has(f"{prefix}/data", b"marker"))
    assert closed.items == [(f"{prefix}/data", b"before")]
    assert len(still_open.items) == 7
    sub.close()  # closing twice is harmless


def test_two_subscribers_both_receive(
    transport_pair: tuple[Transport, Transport], prefix: str
) -> None:
    a, b = transport_pair
    first, second = Recorder(), Recorder()
    b.subscribe(f"{prefix}/v/1/fast", first)
    b.subscribe(f"{prefix}/v/*/fast", second)
    sync(a, b, prefix)
    a.publish(f"{prefix}/v/1/fast", b"one")
    a.publish(f"{prefix}/v/2/fast", b"two")
    wait_until(lambda: len(first.items) == 1 and len(second.items) == 2)
    assert first.items == [(f"{prefix}/v/1/fast", b"one")]
    assert second.items == [(f"{prefix}/v/1/fast", b"one"), (f"{prefix}/v/2/fast", b"two")]


def test_subscribers_on_both_ends_receive(
    transport_pair: tuple[Transport, Transport], prefix: str
) -> None:
    a, b = transport_pair
    on_a, on_b = Recorder(), Recorder()
    a.subscribe(f"{prefix}/from-b", on_a)
    b.subscribe(f"{prefix}/from-a", on_b)
    sync(a, b, prefix)
    sync(b, a, prefix)
    a.publish(f"{prefix}/from-a", b"hello b")
    b.publish(f"{prefix}/from-b", b"hello a")
    wait_until(lambda: bool(on_a.items and on_b.items))
    assert on_b.items == [(f"{prefix}/from-a", b"hello b")]
    assert on_a.items == [(f"{prefix}/from-b", b"hello a")]
