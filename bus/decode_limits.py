"""What :func:`bus.codec.decode` accepts: its limits and the reasons it rejects a payload.

:class:`DecodeLimits` bounds every payload (bytes, plan horizon in steps, ``max_abs`` on floats
in m, m/s, m/s^2, s or ms, the start epoch in s, strings, containers); :class:`RejectReason` is
the one list of reject reasons, shared with the receiving node. The ranges and the order of the
checks: ``docs/protocol.md``, "What decode accepts".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import NoReturn

__all__ = ["DEFAULT_LIMITS", "MAX_INT", "DecodeError", "DecodeLimits", "RejectReason", "reject"]

MAX_INT = 2**53
"""Largest magnitude of any integer field on the wire."""


class RejectReason(StrEnum):
    """Why an incoming message was rejected: the single list shared by the codec and the
    receiving node (which adds the last seven after a message decoded cleanly)."""

    OVERSIZE = "oversize"  # payload longer than limits.max_bytes
    MALFORMED = "malformed"  # not msgpack, trailing bytes, a value of the wrong type
    VERSION = "version"  # unknown schema version
    SCHEMA = "schema"  # missing/unknown field, unknown kind, bad enum value
    SHAPE = "shape"  # array size/shape mismatch, horizon out of range
    NON_FINITE = "non_finite"  # NaN or Inf anywhere
    MAGNITUDE = "magnitude"  # a value out of its range (|x| > max_abs, negative step, ...)
    # Reserved for the receiving node (never raised by decode):
    SENDER_MISMATCH = "sender_mismatch"  # sender field differs from the id in the key
    STALE = "stale"  # older than the receiver accepts
    FUTURE = "future"  # from the receiver's future
    DUPLICATE = "duplicate"  # same (boot, seq) already seen
    OLD_BOOT = "old_boot"  # from a previous incarnation of the sender
    BOOT_CONFLICT = "boot_conflict"  # another boot of a sender whose adopted boot still talks
    EQUIVOCATION = "equivocation"  # another plan already heard under its (boot, seq) or step


class DecodeError(Exception):
    """A payload was rejected; ``reason`` is machine-readable, ``detail`` for humans."""

    def __init__(self, reason: RejectReason, detail: str) -> None:
        super().__init__(reason, detail)
        self.reason = reason
        self.detail = detail

    def __str__(self) -> str:
        return f"{self.reason.value}: {self.detail}"


@dataclass(frozen=True, slots=True)
class DecodeLimits:
    """Bounds applied by :func:`bus.codec.decode`: ``max_bytes`` per payload, ``max_horizon``
    steps per plan, ``max_abs`` on every float (m, m/s, m/s^2, s, ms), ``max_epoch`` on a start
    epoch (s since the Unix epoch), ``max_str_len`` UTF-8 bytes per string, ``max_items`` per
    list or map. The unpacker's own limits derive from them (see ``docs/protocol.md``)."""

    max_bytes: int = 64 * 1024
    max_horizon: int = 200
    max_abs: float = 1e6
    max_epoch: float = 1e10
    max_str_len: int = 1024
    max_items: int = 256

    def __post_init__(self) -> None:
        for name in ("max_bytes", "max_horizon", "max_str_len", "max_items"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        for name in ("max_abs", "max_epoch"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")


DEFAULT_LIMITS = DecodeLimits()


def reject(reason: RejectReason, detail: str) -> NoReturn:
    """Reject the payload being decoded: raise :class:`DecodeError`."""
    raise DecodeError(reason, detail)
