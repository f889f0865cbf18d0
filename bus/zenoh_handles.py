"""The handles a :class:`bus.zenoh_transport.ZenohTransport` gives out, and its counters.

:class:`ZenohSubscription` (data or liveliness) delivers samples on Zenoh's callback thread,
counting and logging once a handler's errors; :class:`ZenohLivelinessToken` announces a key
while it lives; :class:`ZenohStats` is a snapshot of the transport's counters. Semantics:
``docs/transport.md``, "The Zenoh transport".
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import zenoh

__all__ = ["ZenohLivelinessToken", "ZenohStats", "ZenohSubscription", "undeclare"]

_log = logging.getLogger("bus.zenoh_transport")  # the transport's logger: one name for both


class HandleOwner(Protocol):
    """What a handle needs of the transport that gave it out (a ``ZenohTransport``)."""

    def _count(self, *, delivered: int = 0, errors: int = 0) -> None: ...

    def _forget(self, entity: ZenohSubscription | ZenohLivelinessToken) -> None: ...


@dataclass(frozen=True, slots=True)
class ZenohStats:
    """Counters of one :class:`bus.zenoh_transport.ZenohTransport` (cumulative since opened).

    ``published``: samples handed to Zenoh by :meth:`ZenohTransport.publish`; ``delivered``:
    handler calls (data and liveliness subscriptions; including calls that raised);
    ``handler_errors``: handler calls that raised; ``publishers``: publishers declared (one per
    distinct key published to).
    """

    published: int = 0
    delivered: int = 0
    handler_errors: int = 0
    publishers: int = 0


class ZenohSubscription:
    """A data or liveliness subscription of a :class:`bus.zenoh_transport.ZenohTransport`."""

    __slots__ = (
        "_convert",
        "_deliver",
        "_error_logged",
        "_lock",
        "_open",
        "_subscriber",
        "_transport",
        "key_expr",
    )

    def __init__(
        self,
        transport: HandleOwner,
        key_expr: str,
        deliver: Callable[[zenoh.Sample], None],
    ) -> None:
        self._transport = transport
        self.key_expr = key_expr
        self._deliver = deliver
        self._lock = threading.RLock()
        self._open = True
        self._error_logged = False
        self._subscriber: Any = None  # zenoh.Subscriber, set once declared

    @property
    def is_open(self) -> bool:
        return self._open

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on zenoh-python's callback thread: never raises, never calls into Zenoh.
        try:
            with self._lock:
                if not self._open:
                    return
                try:
                    self._deliver(sample)
                except Exception:
                    self._transport._count(delivered=1, errors=1)
                    if not self._error_logged:
                        self._error_logged = True
                        _log.exception(
                            "handler of subscription %r raised (further errors only counted)",
                            self.key_expr,
                        )
                else:
                    self._transport._count(delivered=1)
        except BaseException:  # pragma: no cover - last resort, keep Zenoh's thread alive
            _log.exception("unexpected error in Zenoh callback of %r", self.key_expr)

    def close(self) -> None:
        """Stop delivery (idempotent). When it returns, the handler is not running and is not
        called again (unless close is called from inside the handler)."""
        with self._lock:
            if not self._open:
                return
            self._open = False
        self._transport._forget(self)
        undeclare(self._subscriber)

    def __repr__(self) -> str:
        state = "open" if self._open else "closed"
        return f"<ZenohSubscription {self.key_expr!r} {state}>"


class ZenohLivelinessToken:
    """A liveliness token: the key is announced as alive until :meth:`undeclare` (alias
    :meth:`close`) or until the transport closes."""

    __slots__ = ("_lock", "_token", "_transport", "key")

    def __init__(self, transport: HandleOwner, key: str, token: Any) -> None:
        self._transport = transport
        self.key = key
        self._token: Any = token
        self._lock = threading.Lock()

    @property
    def is_alive(self) -> bool:
        return self._token is not None

    def undeclare(self) -> None:
        """Withdraw the token (idempotent)."""
        with self._lock:
            token, self._token = self._token, None
        if token is not None:
            self._transport._forget(self)
            undeclare(token)

    close = undeclare

    def __repr__(self) -> str:
        state = "alive" if self.is_alive else "undeclared"
        return f"<ZenohLivelinessToken {self.key!r} {state}>"


def undeclare(entity: Any) -> None:
    if entity is None:
        return
    try:
        entity.undeclare()
    except zenoh.ZError:  # already gone with its session
        _log.debug("undeclare of %r failed", entity, exc_info=True)
