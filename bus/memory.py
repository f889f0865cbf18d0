"""An in-process, deterministic Transport: a hub (:class:`InMemoryBus`) shared by any number of
:class:`InMemoryTransport` endpoints.

``publish`` delivers synchronously on the caller's thread, in subscription order, to every open
subscription on the hub whose key expression matches the key (the publisher's own
subscriptions included). No threads, no copies beyond turning the payload into ``bytes``.

Keys and key expressions are validated like Zenoh does (ValueError for an invalid one), so code
tested here does not break on the real network transport.

If handlers raise, delivery still reaches every matching subscription; then the exception (or an
ExceptionGroup of all of them) propagates out of ``publish``, so bugs are not swallowed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from bus.keys import is_valid_key, key_expr_matcher
from bus.transport import Handler, Transport

__all__ = ["InMemoryBus", "InMemoryTransport"]


class _MemorySubscription:
    __slots__ = ("_bus", "_open", "_owner", "handler", "key_expr", "matches")

    def __init__(
        self,
        bus: InMemoryBus,
        owner: InMemoryTransport,
        key_expr: str,
        handler: Handler,
    ) -> None:
        self._bus = bus
        self._owner = owner
        self.key_expr = key_expr
        self.matches = key_expr_matcher(key_expr)  # raises ValueError for an invalid expression
        self.handler = handler
        self._open = True

    @property
    def is_open(self) -> bool:
        return self._open

    def close(self) -> None:
        """Stop delivery to this subscription (idempotent; effective immediately, also for a
        publish that is being delivered right now)."""
        if self._open:
            self._open = False
            self._bus._remove(self)
            self._owner._forget(self)

    def __repr__(self) -> str:
        state = "open" if self._open else "closed"
        return f"<MemorySubscription {self.key_expr!r} {state}>"


class InMemoryBus:
    """The hub: holds every open subscription of every transport attached to it."""

    def __init__(self) -> None:
        self._subs: list[_MemorySubscription] = []  # in subscription order

    def _add(
        self, owner: InMemoryTransport, key_expr: str, handler: Handler
    ) -> _MemorySubscription:
        sub = _MemorySubscription(self, owner, key_expr, handler)
        self._subs.append(sub)
        return sub

    def _remove(self, sub: _MemorySubscription) -> None:
        self._subs.remove(sub)

    def _deliver(self, key: str, payload: bytes) -> None:
        errors: list[Exception] = []
        for sub in list(self._subs):  # snapshot: subscriptions made while delivering miss this one
            if sub.is_open and sub.matches(key):
                try:
                    sub.handler(key, payload)
                except Exception as exc:
                    errors.append(exc)
        if len(errors) == 1:
            raise errors[0]
        if errors:
            raise ExceptionGroup(f"{len(errors)} handlers failed for {key!r}", errors)

    @property
    def subscription_count(self) -> int:
        """Number of open subscriptions on the hub."""
        return len(self._subs)

    def key_exprs(self) -> list[str]:
        """Key expressions of the open subscriptions, in subscription order."""
        return [sub.key_expr for sub in self._subs]

    def transport(self) -> InMemoryTransport:
        """A new endpoint on this hub."""
        return InMemoryTransport(self)


class InMemoryTransport:
    """One endpoint on an :class:`InMemoryBus`; implements :class:`bus.transport.Transport`."""

    def __init__(self, bus: InMemoryBus) -> None:
        self._bus = bus
        self._subs: list[_MemorySubscription] = []
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def publish(self, key: str, payload: bytes) -> None:
        """Deliver ``payload`` to every matching open subscription on the hub before returning.
        Raises RuntimeError after :meth:`close`, ValueError for an invalid key."""
        if self._closed:
            raise RuntimeError("transport is closed")
        if not is_valid_key(key):
            raise ValueError(f"invalid key {key!r}")
        self._bus._deliver(key, payload if type(payload) is bytes else bytes(payload))

    def subscribe(self, key_expr: str, handler: Handler) -> _MemorySubscription:
        """Call ``handler(key, payload)`` for every later publish matching ``key_expr``.
        Raises RuntimeError after :meth:`close`, ValueError for an invalid key expression."""
        if self._closed:
            raise RuntimeError("transport is closed")
        sub = self._bus._add(self, key_expr, handler)
        self._subs.append(sub)
        return sub

    def _forget(self, sub: _MemorySubscription) -> None:
        self._subs.remove(sub)

    def close(self) -> None:
        """Close every subscription of this transport; later publish/subscribe raise
        RuntimeError. Idempotent."""
        self._closed = True
        for sub in list(self._subs):
            sub.close()


if TYPE_CHECKING:  # static check that InMemoryTransport implements the protocol
    _: Transport = InMemoryTransport(InMemoryBus())
