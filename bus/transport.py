"""The transport protocol: what the dual-channel layer needs from a publish/subscribe bus.

Two implementations: :mod:`bus.memory` (in-process, deterministic) and :mod:`bus.zenoh_transport`.
One contract suite (``tests/bus/test_transport_contract.py``) runs over both.

Handlers may be called from a transport thread: they must not block and must not call back
into the transport.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

Handler = Callable[[str, bytes], None]
"""Called with (key, payload) for each sample matching a subscription."""


class Subscription(Protocol):
    def close(self) -> None: ...


class Transport(Protocol):
    def publish(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, key_expr: str, handler: Handler) -> Subscription: ...

    def close(self) -> None: ...
