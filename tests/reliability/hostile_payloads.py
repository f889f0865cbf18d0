"""Hostile payloads whose reject reason is known before they are sent (computed with the very
:func:`bus.codec.decode` the vehicles run; a mutation that would still decode is re-drawn, so
every one is guaranteed invalid), and a pacer to send them at a rate (no tests here)."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bus.codec import DecodeError, decode

MAX_PAYLOAD = 64 * 1024  # bytes: the largest random payload drawn


def reason_of(payload: bytes) -> str | None:
    """The reason decode() rejects ``payload`` with, or None if it decodes."""
    try:
        decode(payload)
    except DecodeError as err:
        return err.reason.value
    return None


def garbage(rng: np.random.Generator, max_len: int = MAX_PAYLOAD) -> tuple[bytes, str]:
    """A random byte string of uniform length in [0, max_len] and its reject reason (a random
    string that decodes is re-drawn: astronomically unlikely, but then it is exact)."""
    while True:
        payload = rng.bytes(int(rng.integers(0, max_len + 1)))
        reason = reason_of(payload)
        if reason is not None:
            return payload, reason


MUTATIONS = ("bitflip", "truncate", "append", "splice")


def mutate(real: bytes, rng: np.random.Generator) -> tuple[bytes, str, str]:
    """A guaranteed-invalid mutation of the real payload ``real``: (payload, kind, reason).

    bit flips (1 to 8 random bits), truncation (a strict prefix, possibly empty), appended
    bytes (1 to 64 random ones), or a splice (a random run of bytes overwritten). A candidate
    that still decodes (e.g. a flip inside a float) is re-drawn."""
    while True:
        kind = MUTATIONS[int(rng.integers(0, len(MUTATIONS)))]
        buf = bytearray(real)
        if kind == "bitflip":
            for _ in range(int(rng.integers(1, 9))):
                pos = int(rng.integers(0, len(buf)))
                buf[pos] ^= 1 << int(rng.integers(0, 8))
        elif kind == "truncate":
            buf = buf[: int(rng.integers(0, len(buf)))]
        elif kind == "append":
            buf += rng.bytes(int(rng.integers(1, 65)))
        else:
            start = int(rng.integers(0, len(buf)))
            run = rng.bytes(int(rng.integers(1, 33)))
            buf[start : start + len(run)] = run
        payload = bytes(buf)
        reason = reason_of(payload)
        if reason is not None:
            return payload, kind, reason


@dataclass
class Barrage:
    """What an attack published and what the fleet must therefore have rejected."""

    published: int = 0
    delivered: int = 0  # payloads x subscribing vehicles
    expected: Counter[str] | None = None
    kinds: Counter[str] | None = None
    bytes_published: int = 0
    seconds: float = 0.0

    def __post_init__(self) -> None:
        self.expected = Counter()
        self.kinds = Counter()


def paced(items: Sequence[Any], rate: float) -> Iterator[Any]:
    """Yield ``items`` at about ``rate`` per second (sleeping between batches)."""
    t0 = time.monotonic()
    for i, item in enumerate(items):
        due = t0 + i / rate
        delay = due - time.monotonic()
        if delay > 0.002:
            time.sleep(delay)
        yield item
