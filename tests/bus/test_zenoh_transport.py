"""What the Zenoh transport promises beyond the Transport contract: handler errors are counted,
not fatal; publishers are cached; liveliness; close; and delivery between two processes."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from bus.zenoh_transport import ZenohTransport
from tests.helpers import wait_until

DEADLINE = 10.0  # s; generous, for a loaded machine
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def router() -> Iterator[ZenohTransport]:
    t = ZenohTransport.router()
    try:
        yield t
    finally:
        t.close()


@pytest.fixture
def client(router: ZenohTransport) -> Iterator[ZenohTransport]:
    t = ZenohTransport.client(router.listen_endpoints)
    try:
        yield t
    finally:
        t.close()


@pytest.fixture
def prefix() -> str:
    return f"ztest/{uuid.uuid4().hex}"


class Log:
    """A thread-safe list of whatever a handler was called with."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[tuple[str, object]] = []

    def __call__(self, key: str, value: object) -> None:
        with self._lock:
            self._items.append((key, value))

    @property
    def items(self) -> list[tuple[str, object]]:
        with self._lock:
            return list(self._items)


def test_handler_exceptions_are_counted_and_not_fatal(
    router: ZenohTransport, client: ZenohTransport, prefix: str, caplog: pytest.LogCaptureFixture
) -> None:
    good = Log()

    def flaky(key: str, payload: bytes) -> None:
        if payload.startswith(b"bad"):
            raise ValueError("handler bug")
        good(key, payload)

    router.subscribe(f"{prefix}/**", flaky)
    key = f"{prefix}/data"
    assert client.wait_for_subscribers(key, timeout=DEADLINE)
    with caplog.at_level(logging.ERROR, logger="bus.zenoh_transport"):
        for payload in (b"bad1", b"ok1", b"bad2", b"bad3", b"ok2"):
            client.publish(key, payload)
        wait_until(lambda: len(good.items) == 2, timeout=DEADLINE)
    assert good.items == [(key, b"ok1"), (key, b"ok2")]
    wait_until(lambda: router.stats().delivered == 5, timeout=DEADLINE)
    stats = router.stats()
    assert (stats.delivered, stats.handler_errors) == (5, 3)
    assert len([r for r in caplog.records if "handler" in r.getMessage()]) == 1  # logged once
    # The subscription (and Zenoh's callback thread) still works.
    client.publish(key, b"ok3")
    wait_until(lambda: len(good.items) == 3, timeout=DEADLINE)
    assert client.stats().published == 6


def test_publishers_are_declared_once_per_key(
    router: ZenohTransport, client: ZenohTransport, prefix: str
) -> None:
    got = Log()
    router.subscribe(f"{prefix}/*", got)
    assert client.wait_for_subscribers(f"{prefix}/a", timeout=DEADLINE)
    assert client.stats().publishers == 1
    for i in range(50):
        client.publish(f"{prefix}/a", bytes([i]))
    assert client.stats().publishers == 1
    client.publish(f"{prefix}/b", b"b")
    client.publish(f"{prefix}/a", b"a")
    stats = client.stats()
    assert (stats.publishers, stats.published) == (2, 52)
    wait_until(lambda: len(got.items) == 52, timeout=DEADLINE)
    assert got.items[-2:] == [(f"{prefix}/b", b"b"), (f"{prefix}/a", b"a")]


def test_congestion_policy_per_key(router: ZenohTransport) -> None:
    t = ZenohTransport.client(router.listen_endpoints, blocking_keys=["fleet/*/ctl/**"])
    try:
        assert t.congestion("fleet/run1/ctl/start") == "block"
        assert t.congestion("fleet/run1/ctl/fault/3") == "block"
        assert t.congestion("fleet/run1/v/3/fast") == "drop"
        t.publish("fleet/run1/ctl/stop", b"")
        t.publish("fleet/run1/v/3/fast", b"")
        assert t.stats().publishers == 2
    finally:
        t.close()
    with pytest.raises(ValueError):
        ZenohTransport.client(router.listen_endpoints, blocking_keys=["a//b"])


def test_liveliness_alive_then_dead_after_undeclare(
    router: ZenohTransport, client: ZenohTransport, prefix: str
) -> None:
    changes = Log()
    router.subscribe_liveliness(f"{prefix}/alive/*", changes)
    token = client.declare_liveliness(f"{prefix}/alive/7")
    assert token.is_alive
    wait_until(lambda: changes.items == [(f"{prefix}/alive/7", True)], timeout=DEADLINE)
    token.undeclare()
    assert not token.is_alive
    wait_until(lambda: len(changes.items) == 2, timeout=DEADLINE)
    assert changes.items[1] == (f"{prefix}/alive/7", False)
    token.undeclare()  # idempotent
    token.close()


def test_liveliness_dead_when_session_closes_and_history_reported(
    router: ZenohTransport, prefix: str
) -> None:
    vehicle = ZenohTransport.client(router.listen_endpoints)
    try:
        vehicle.declare_liveliness(f"{prefix}/alive/1")
        vehicle.declare_liveliness(f"{prefix}/alive/2")
        changes = Log()
        # Subscribing after the tokens exist reports them (history), possibly after a moment.
        router.subscribe_liveliness(f"{prefix}/alive/**", changes)
        wait_until(lambda: len(changes.items) == 2, timeout=DEADLINE)
        assert sorted(changes.items) == [(f"{prefix}/alive/1", True), (f"{prefix}/alive/2", True)]
    finally:
        vehicle.close()
    wait_until(lambda: len(changes.items) == 4, timeout=DEADLINE)
    assert sorted(changes.items[2:]) == [
        (f"{prefix}/alive/1", False),
        (f"{prefix}/alive/2", False),
    ]


def test_close_is_idempotent_and_final(router: ZenohTransport, prefix: str) -> None:
    t = ZenohTransport.client(router.listen_endpoints)
    sub = t.subscribe(f"{prefix}/x", lambda key, payload: None)
    token = t.declare_liveliness(f"{prefix}/alive")
    t.publish(f"{prefix}/x", b"x")
    t.close()
    t.close()
    assert t.closed
    assert not sub.is_open
    assert not token.is_alive
    sub.close()
    token.undeclare()
    with pytest.raises(RuntimeError):
        t.publish(f"{prefix}/x", b"x")
    with pytest.raises(RuntimeError):
        t.publish(f"{prefix}/new", b"x")
    with pytest.raises(RuntimeError):
        t.subscribe(f"{prefix}/x", lambda key, payload: None)
    with pytest.raises(RuntimeError):
        t.declare_liveliness(f"{prefix}/alive")
    with pytest.raises(RuntimeError):
        t.subscribe_liveliness(f"{prefix}/alive", lambda key, alive: None)


def test_invalid_keys_rejected(client: ZenohTransport) -> None:
    for bad in ("a/*", "a/**", "", "a//b", "a/$x", "/a"):
        with pytest.raises(ValueError):
            client.publish(bad, b"")
        with pytest.raises(ValueError):
            client.declare_liveliness(bad)
    for bad_expr in ("", "a//b", "a/$*", "a/"):
        with pytest.raises(ValueError):
            client.subscribe(bad_expr, lambda key, payload: None)
        with pytest.raises(ValueError):
            client.subscribe_liveliness(bad_expr, lambda key, alive: None)
    assert client.stats().publishers == 0


def test_non_canonical_key_expr_accepted(
    router: ZenohTransport, client: ZenohTransport, prefix: str
) -> None:
    got = Log()
    router.subscribe(f"{prefix}/**/**/x", got)  # Zenoh itself wants `**/x`
    assert client.wait_for_subscribers(f"{prefix}/a/x", timeout=DEADLINE)
    client.publish(f"{prefix}/a/x", b"1")
    wait_until(lambda: got.items == [(f"{prefix}/a/x", b"1")], timeout=DEADLINE)


def test_wait_for_subscribers_times_out_without_one(client: ZenohTransport, prefix: str) -> None:
    assert client.wait_for_subscribers(f"{prefix}/nobody", timeout=0.2) is False


CHILD = r"""
import sys
from bus.zenoh_transport import ZenohTransport

endpoint, key, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
with ZenohTransport.client([endpoint]) as t:
    if not t.wait_for_subscribers(key, timeout=10.0):
        sys.exit(3)
    for i in range(n):
        t.publish(key, i.to_bytes(4, "big"))
"""


def _is_our_child(pid: int) -> bool:
    """Whether ``pid`` exists (also as a zombie) and is a child of this process."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    ppid = next(line.split()[1] for line in status.splitlines() if line.startswith("PPid:"))
    return int(ppid) == os.getpid()


@pytest.mark.integration
def test_another_process_delivers_all_messages_in_order(
    router: ZenohTransport, prefix: str
) -> None:
    n = 500
    key = f"{prefix}/from-child"
    got = Log()
    router.subscribe(key, got)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])),
    }
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, router.listen_endpoints[0], key, str(n)],
        cwd=REPO,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        wait_until(lambda: len(got.items) >= n, timeout=DEADLINE, message=f"{len(got.items)}/{n}")
        _, stderr = child.communicate(timeout=DEADLINE)  # exits by itself, and is reaped
        assert child.returncode == 0, stderr.decode(errors="replace")
    finally:
        if child.poll() is None:  # pragma: no cover - only if the test failed
            child.kill()
            child.wait(timeout=DEADLINE)
    assert got.items == [(key, i.to_bytes(4, "big")) for i in range(n)]
    # No orphan and no zombie: the PID is gone (or reused by someone else's process).
    assert not _is_our_child(child.pid)
    with pytest.raises(ChildProcessError):
        os.waitpid(child.pid, os.WNOHANG)
