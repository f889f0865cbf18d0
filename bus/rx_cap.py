"""Flood protection of a receiver: how much one sender's channel may hold in flight.

:class:`RxBudget` clips a payload over ``max_payload`` to ``max_payload + 1`` bytes (the codec
still rejects it as OVERSIZE) and admits per (sender, channel) at most ``max_count`` payloads
and ``max_bytes[channel]`` bytes (4 MiB fast, 8 MiB slow), counting the rest (``overflow``).
Why and the bound: ``docs/transport.md``, "Flood protection". Not thread-safe by itself:
:class:`bus.channel.DualChannel` calls it under its own lock.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from bus.codec import DEFAULT_LIMITS
from bus.messages import Channel

__all__ = ["DEFAULT_MAX_BYTES", "DEFAULT_MAX_COUNT", "RxBudget"]

DEFAULT_MAX_COUNT = 1024  # payloads in flight per (sender, channel)
DEFAULT_MAX_BYTES: Mapping[Channel, int] = MappingProxyType(
    {Channel.FAST: 4 * 1024 * 1024, Channel.SLOW: 8 * 1024 * 1024}
)
"""Bytes in flight per (sender, channel): the fast channel is drained every step, the slow one
holds its latency's worth (0.45 s in the paper scenario), hence twice the budget."""


class RxBudget:
    """In-flight accounting per (sender, channel); see the module docstring."""

    __slots__ = (
        "_bytes",
        "_count",
        "max_bytes",
        "max_count",
        "max_payload",
        "overflow",
        "truncated",
    )

    def __init__(
        self,
        max_count: int = DEFAULT_MAX_COUNT,
        max_bytes: Mapping[Channel, int] = DEFAULT_MAX_BYTES,
        max_payload: int = DEFAULT_LIMITS.max_bytes,
    ) -> None:
        checks = [("max_count", max_count), ("max_payload", max_payload)]
        checks += [(f"max_bytes[{ch.value}]", max_bytes[ch]) for ch in Channel]
        for name, value in checks:
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        self.max_count = max_count
        self.max_bytes = {ch: int(max_bytes[ch]) for ch in Channel}
        self.max_payload = max_payload
        self._count: dict[tuple[int, Channel], int] = {}
        self._bytes: dict[tuple[int, Channel], int] = {}
        self.overflow: dict[Channel, int] = {Channel.FAST: 0, Channel.SLOW: 0}
        self.truncated: dict[Channel, int] = {Channel.FAST: 0, Channel.SLOW: 0}

    def clip(self, channel: Channel, payload: bytes) -> bytes:
        """``payload``, or its first ``max_payload + 1`` bytes when it is longer (counted)."""
        if len(payload) > self.max_payload:
            self.truncated[channel] += 1
            return bytes(payload[: self.max_payload + 1])
        return payload

    def admit(self, sender: int, channel: Channel, size: int) -> bool:
        """Whether one more payload of ``size`` bytes from ``sender`` fits on ``channel``;
        False counts an overflow. Call :meth:`added` once it is queued."""
        key = (sender, channel)
        if (
            self._count.get(key, 0) >= self.max_count
            or self._bytes.get(key, 0) + size > self.max_bytes[channel]
        ):
            self.overflow[channel] += 1
            return False
        return True

    def added(self, sender: int, channel: Channel, size: int, copies: int = 1) -> None:
        """``copies`` payloads of ``size`` bytes from ``sender`` went into ``channel``'s line."""
        key = (sender, channel)
        self._count[key] = self._count.get(key, 0) + copies
        self._bytes[key] = self._bytes.get(key, 0) + copies * size

    def released(self, sender: int, channel: Channel, size: int) -> None:
        """One payload of ``size`` bytes left ``channel``'s line (released or dropped)."""
        key = (sender, channel)
        self._count[key] = max(0, self._count.get(key, 0) - 1)
        self._bytes[key] = max(0, self._bytes.get(key, 0) - size)

    def reset(self, channel: Channel) -> None:
        """``channel``'s line was emptied at once (the channel failed)."""
        for key in [k for k in self._count if k[1] is channel]:
            self._count[key] = 0
            self._bytes[key] = 0

    def in_flight(self, sender: int, channel: Channel) -> tuple[int, int]:
        """(payloads, bytes) of ``sender`` in flight on ``channel``."""
        key = (sender, channel)
        return self._count.get(key, 0), self._bytes.get(key, 0)
