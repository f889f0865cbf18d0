"""A :class:`bus.transport.Transport` over Eclipse Zenoh (one ``zenoh.Session`` per transport).

Configs come from :mod:`bus.zenoh_config`, the handles it gives out from
:mod:`bus.zenoh_handles` (the only other modules importing zenoh): the orchestrator opens
:meth:`ZenohTransport.router`, every vehicle :meth:`ZenohTransport.client`. Publishers are
express, congestion control DROP unless ``blocking_keys``; handlers run on Zenoh's callback
threads, their errors counted. The semantics and why: ``docs/transport.md``, "The Zenoh
transport". One class of ~290 lines: a session's publishers, subscriptions and tokens share one
lock and one closing rule.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal

import zenoh

from bus.credentials import Credentials
from bus.keys import is_valid_key, is_valid_key_expr, key_expr_matches
from bus.transport import Handler, Transport
from bus.zenoh_config import (
    DEFAULT_CONNECT_TIMEOUT,
    TlsFiles,
    client_config,
    free_port,
    loopback_endpoint,
    router_config,
)
from bus.zenoh_handles import ZenohLivelinessToken, ZenohStats, ZenohSubscription, undeclare

__all__ = [
    "LivelinessHandler",
    "ZenohError",
    "ZenohLivelinessToken",
    "ZenohStats",
    "ZenohSubscription",
    "ZenohTransport",
]

_log = logging.getLogger(__name__)

ZenohError = zenoh.ZError
"""What Zenoh raises, e.g. from :meth:`ZenohTransport.client` when no router accepts the
session (for callers that do not import zenoh themselves)."""
_PUT = zenoh.SampleKind.PUT

LivelinessHandler = Callable[[str, bool], None]
"""Called with (key, alive) when a matching liveliness token appears (True) or goes (False)."""


def _is_matching(publisher: Any) -> bool:
    # zenoh-python 1.x returns a MatchingStatus here (its stub says bool); accept both.
    status = publisher.matching_status
    return bool(getattr(status, "matching", status))


def _canonical_expr(key_expr: str) -> str:
    return str(zenoh.KeyExpr.autocanonize(key_expr))


class ZenohTransport:
    """A Transport over one Zenoh session; see the module docstring for the semantics.

    ``config`` comes from :mod:`bus.zenoh_config`. ``blocking_keys``: key expressions whose
    publishers use congestion control BLOCK instead of DROP. Thread-safe.
    """

    def __init__(self, config: zenoh.Config, *, blocking_keys: Sequence[str] = ()) -> None:
        if isinstance(blocking_keys, str):
            raise ValueError("blocking_keys must be a sequence of key expressions")
        for expr in blocking_keys:
            if not is_valid_key_expr(expr):
                raise ValueError(f"invalid key expression {expr!r} in blocking_keys")
        self._blocking_keys = tuple(blocking_keys)
        self._listen = tuple(json.loads(config.get_json("listen/endpoints")) or ())
        self._lock = threading.Lock()
        self._publishers: dict[str, Any] = {}  # key -> zenoh.Publisher
        self._subs: set[ZenohSubscription] = set()
        self._tokens: set[ZenohLivelinessToken] = set()
        self._published = 0
        self._delivered = 0
        self._errors = 0
        self._closed = False
        self._session = zenoh.open(config)

    # -- opening -------------------------------------------------------------------------------

    @classmethod
    def open(cls, config: zenoh.Config, *, blocking_keys: Sequence[str] = ()) -> ZenohTransport:
        """Same as the constructor."""
        return cls(config, blocking_keys=blocking_keys)

    @classmethod
    def router(
        cls,
        listen: Sequence[str] | None = None,
        *,
        connect: Sequence[str] = (),
        allow_remote: bool = False,
        blocking_keys: Sequence[str] = (),
        attempts: int = 5,
        security: Mapping[str, Any] | None = None,
        tls: TlsFiles | None = None,
    ) -> ZenohTransport:
        """A router session listening on ``listen``; if None, on ``tcp/127.0.0.1:<port>`` with a
        free port from :func:`bus.zenoh_config.free_port` (retried up to ``attempts`` times if
        the port is taken in the meantime). Its endpoints are :attr:`listen_endpoints`.
        ``security``: keyword arguments ``auth``, ``dictionary_file``, ``access_control`` of
        :func:`bus.zenoh_config.router_config` (authentication and ACL; none by default);
        ``tls``: the certificate and key of ``tls/`` listen endpoints."""
        extra = dict(security or {})
        if tls is not None:
            extra["tls"] = tls
        if listen is not None:
            config = router_config(listen, connect=connect, allow_remote=allow_remote, **extra)
            return cls(config, blocking_keys=blocking_keys)
        for attempt in range(attempts):
            config = router_config(
                [loopback_endpoint(free_port())],
                connect=connect,
                allow_remote=allow_remote,
                **extra,
            )
            try:
                return cls(config, blocking_keys=blocking_keys)
            except zenoh.ZError:
                if attempt == attempts - 1:
                    raise
                _log.debug("router could not listen, trying another port", exc_info=True)
        raise AssertionError("unreachable")  # pragma: no cover

    @classmethod
    def client(
        cls,
        connect: Sequence[str],
        *,
        allow_remote: bool = False,
        blocking_keys: Sequence[str] = (),
        connect_timeout: float = DEFAULT_CONNECT_TIMEOUT,
        auth: Credentials | None = None,
        tls: TlsFiles | None = None,
    ) -> ZenohTransport:
        """A client session connected to the router at ``connect`` (waits up to
        ``connect_timeout`` s for it; raises ``zenoh.ZError`` if it cannot connect, also when
        the router requires credentials and ``auth`` is missing or wrong, or when a ``tls/``
        router's certificate does not verify against ``tls.ca``)."""
        config = client_config(
            connect,
            allow_remote=allow_remote,
            connect_timeout=connect_timeout,
            auth=auth,
            tls=tls,
        )
        return cls(config, blocking_keys=blocking_keys)

    @property
    def listen_endpoints(self) -> tuple[str, ...]:
        """The endpoints this session listens on (empty for a client)."""
        return self._listen

    @property
    def closed(self) -> bool:
        return self._closed

    # -- Transport -----------------------------------------------------------------------------

    def publish(self, key: str, payload: bytes) -> None:
        """Send ``payload`` to every subscription matching ``key`` (asynchronously). Raises
        RuntimeError after :meth:`close`, ValueError for an invalid key."""
        if self._closed:
            raise RuntimeError("transport is closed")
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self._publisher(key)
        try:
            publisher.put(payload if type(payload) is bytes else bytes(payload))
        except zenoh.ZError as exc:
            if self._closed:
                raise RuntimeError("transport is closed") from exc
            raise
        with self._lock:
            self._published += 1

    def _publisher(self, key: str) -> Any:
        if not is_valid_key(key):
            raise ValueError(f"invalid key {key!r}")
        with self._lock:
            if self._closed:
                raise RuntimeError("transport is closed")
            publisher = self._publishers.get(key)
            if publisher is None:
                publisher = self._session.declare_publisher(
                    key,
                    congestion_control=(
                        zenoh.CongestionControl.BLOCK
                        if self.congestion(key) == "block"
                        else zenoh.CongestionControl.DROP
                    ),
                    express=True,
                )
                self._publishers[key] = publisher
            return publisher

    def congestion(self, key: str) -> Literal["drop", "block"]:
        """The congestion control of ``key``'s publisher: ``"block"`` if ``key`` matches one of
        ``blocking_keys``, else ``"drop"``. Raises ValueError for an invalid key."""
        if not is_valid_key(key):
            raise ValueError(f"invalid key {key!r}")
        return "block" if any(key_expr_matches(e, key) for e in self._blocking_keys) else "drop"

    def subscribe(self, key_expr: str, handler: Handler) -> ZenohSubscription:
        """Call ``handler(key, payload)`` for every sample matching ``key_expr`` published after
        the subscription has propagated. Raises RuntimeError after :meth:`close`, ValueError
        for an invalid key expression."""

        def deliver(sample: zenoh.Sample) -> None:
            if sample.kind == _PUT:
                handler(str(sample.key_expr), sample.payload.to_bytes())

        return self._subscribe(key_expr, deliver, liveliness=False)

    def _subscribe(
        self,
        key_expr: str,
        deliver: Callable[[zenoh.Sample], None],
        *,
        liveliness: bool,
    ) -> ZenohSubscription:
        if not is_valid_key_expr(key_expr):
            raise ValueError(f"invalid key expression {key_expr!r}")
        canonical = _canonical_expr(key_expr)
        sub = ZenohSubscription(self, key_expr, deliver)
        if self._closed:
            raise RuntimeError("transport is closed")
        # Declared without holding the lock: the callback (which counts under the lock) may
        # run before the declaration returns, e.g. for liveliness history.
        try:
            if liveliness:
                sub._subscriber = self._session.liveliness().declare_subscriber(
                    canonical, sub._on_sample, history=True
                )
            else:
                sub._subscriber = self._session.declare_subscriber(canonical, sub._on_sample)
        except zenoh.ZError as exc:
            if self._closed:
                raise RuntimeError("transport is closed") from exc
            raise
        with self._lock:
            if not self._closed:
                self._subs.add(sub)
                return sub
        sub.close()  # the transport closed while declaring
        raise RuntimeError("transport is closed")

    def close(self) -> None:
        """Undeclare every subscription, token and publisher and close the session; later
        publish/subscribe raise RuntimeError. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            subs, self._subs = list(self._subs), set()
            tokens, self._tokens = list(self._tokens), set()
            publishers = list(self._publishers.values())
        for sub in subs:
            sub.close()
        for token in tokens:
            token.undeclare()
        for publisher in publishers:
            undeclare(publisher)
        self._session.close()  # type: ignore[no-untyped-call]

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- liveliness ----------------------------------------------------------------------------

    def declare_liveliness(self, key: str) -> ZenohLivelinessToken:
        """Announce ``key`` as alive until the returned token is undeclared or the transport
        closes. Raises RuntimeError after :meth:`close`, ValueError for an invalid key."""
        if not is_valid_key(key):
            raise ValueError(f"invalid key {key!r}")
        with self._lock:
            if self._closed:
                raise RuntimeError("transport is closed")
            token = ZenohLivelinessToken(self, key, self._session.liveliness().declare_token(key))
            self._tokens.add(token)
        return token

    def subscribe_liveliness(
        self, key_expr: str, on_change: LivelinessHandler
    ) -> ZenohSubscription:
        """Call ``on_change(key, alive)`` whenever a liveliness token matching ``key_expr``
        appears (``alive=True``, also for tokens that exist already) or disappears
        (``alive=False``). Same threading and error rules as :meth:`subscribe`."""

        def deliver(sample: zenoh.Sample) -> None:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        return self._subscribe(key_expr, deliver, liveliness=True)

    # -- introspection -------------------------------------------------------------------------

    def wait_for_subscribers(self, key: str, timeout: float = 10.0) -> bool:
        """Wait up to ``timeout`` s until some subscription (of any session, this one included)
        matches ``key``; True if one does. Declares (and caches) the publisher of ``key``."""
        publisher = self._publisher(key)
        matched = threading.Event()

        def on_status(status: zenoh.MatchingStatus) -> None:
            if status.matching:
                matched.set()

        listener = publisher.declare_matching_listener(on_status)
        try:
            return _is_matching(publisher) or matched.wait(timeout)
        finally:
            undeclare(listener)

    def stats(self) -> ZenohStats:
        """A snapshot of the counters."""
        with self._lock:
            return ZenohStats(
                published=self._published,
                delivered=self._delivered,
                handler_errors=self._errors,
                publishers=len(self._publishers),
            )

    def _count(self, *, delivered: int = 0, errors: int = 0) -> None:
        with self._lock:
            self._delivered += delivered
            self._errors += errors

    def _forget(self, entity: ZenohSubscription | ZenohLivelinessToken) -> None:
        with self._lock:
            if isinstance(entity, ZenohSubscription):
                self._subs.discard(entity)
            else:
                self._tokens.discard(entity)

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<ZenohTransport {state} listen={list(self._listen)}>"


if TYPE_CHECKING:  # static check that ZenohTransport implements the protocol

    def _check(t: ZenohTransport) -> Transport:
        return t
