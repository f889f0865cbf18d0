"""Decoder bombs: hand-made msgpack payloads built to make a naive decoder allocate, recurse or
spin, timed through :func:`bus.codec.decode`.

``python -m bench.decoder_bombs [--repeat N]`` prints one row per bomb: the reject reason, the
payload size, the median and max decode time (µs, wall clock, ``repeat`` calls) and the
tracemalloc peak of one decode (KiB; measured in a separate call, tracemalloc slows timing).

Timings are wall clock on a shared machine: read them as orders of magnitude (everything should
be far below the 1 ms budget of a control step). The test ``tests/reliability/test_hostile_decoder_bombs.py``
asserts only what is deterministic: every bomb raises :class:`bus.codec.DecodeError` with the
reason listed here, and the tracemalloc peak stays below 10 MB.
"""

from __future__ import annotations

import argparse
import struct
import time
import tracemalloc
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import msgpack
import numpy as np

from bench.stats import median
from bus.codec import DEFAULT_LIMITS, DecodeError, RejectReason, decode, encode
from bus.messages import PlanMsg

__all__ = ["BOMBS", "Bomb", "BombResult", "measure", "run", "valid_plan_payload"]

H = 20  # the paper scenario's horizon


def valid_plan_payload(horizon: int = H) -> bytes:
    """A real encoded plan (the base of the field-level bombs)."""
    plan = PlanMsg(
        sender=1,
        boot=123,
        seq=7,
        step=5,
        sent_at=0.5,
        states=np.zeros((horizon + 1, 4)),
        inputs=np.zeros((horizon, 2)),
    )
    return encode(plan)


def _plan_with(field: str, raw_value: bytes) -> bytes:
    """A plan map whose ``field`` value is replaced by the raw msgpack bytes ``raw_value``.

    The map is re-assembled by hand (msgpack cannot pack an arbitrary raw value): header, then
    every (key, value) pair of the valid plan in order, with the one value swapped."""
    wire = msgpack.unpackb(valid_plan_payload(), raw=False)
    out = bytearray()
    n = len(wire)
    out += bytes([0x80 | n]) if n < 16 else b"\xde" + struct.pack(">H", n)
    for key, value in wire.items():
        out += msgpack.packb(key, use_bin_type=True)
        out += raw_value if key == field else msgpack.packb(value, use_bin_type=True)
    return bytes(out)


@dataclass(frozen=True, slots=True)
class Bomb:
    name: str
    what: str
    payload: bytes
    reason: RejectReason  # what decode must answer


def _bombs() -> list[Bomb]:
    u32max = b"\xff\xff\xff\xff"
    limit = DEFAULT_LIMITS.max_bytes
    bombs = [
        Bomb(
            "array32 header",
            "array claiming 2^32-1 items, no body",
            b"\xdd" + u32max,
            RejectReason.MALFORMED,
        ),
        Bomb(
            "map32 header",
            "map claiming 2^32-1 pairs, no body",
            b"\xdf" + u32max,
            RejectReason.MALFORMED,
        ),
        Bomb(
            "str32 header", "str claiming 4 GiB, no body", b"\xdb" + u32max, RejectReason.MALFORMED
        ),
        Bomb(
            "bin32 header", "bin claiming 4 GiB, no body", b"\xc6" + u32max, RejectReason.MALFORMED
        ),
        Bomb(
            "ext32 header", "ext claiming 4 GiB", b"\xc9" + u32max + b"\x01", RejectReason.MALFORMED
        ),
        Bomb(
            "array16 full",
            "array of 65,000 nils (within the byte cap)",
            b"\xdc" + struct.pack(">H", 65000) + b"\xc0" * 65000,
            RejectReason.MALFORMED,
        ),
        Bomb(
            "map16 full",
            "map of 16,000 distinct 2-byte keys",
            b"\xde"
            + struct.pack(">H", 16000)
            + b"".join(b"\xcd" + struct.pack(">H", i) + b"\xc0" for i in range(16000)),
            RejectReason.MALFORMED,
        ),
        Bomb(
            "str in field",
            "plan field 'm' as a 60,000-byte str",
            _plan_with("m", b"\xda" + struct.pack(">H", 60000) + b"a" * 60000),
            RejectReason.MALFORMED,
        ),
        Bomb(
            "bin in field",
            "plan states 'x' as a 60,000-byte bin (limit 6,432)",
            _plan_with("x", b"\xc5" + struct.pack(">H", 60000) + b"\x00" * 60000),
            RejectReason.MALFORMED,
        ),
        Bomb(
            "deep arrays",
            "65,000 nested one-element arrays",
            b"\x91" * 65000 + b"\xc0",
            RejectReason.MALFORMED,
        ),
        Bomb(
            "deep maps",
            "20,000 nested one-pair maps",
            b"\x81\xa1a" * 20000 + b"\xc0",
            RejectReason.MALFORMED,
        ),
        Bomb(
            "deep in field",
            "plan field 'xs' nested 30,000 deep",
            _plan_with("xs", b"\x91" * 30000 + b"\xc0"),
            RejectReason.MALFORMED,
        ),
        Bomb(
            "wide nesting",
            "250 arrays of 250 nils (62,500 objects)",
            b"\xdc"
            + struct.pack(">H", 250)
            + (b"\xdc" + struct.pack(">H", 250) + b"\xc0" * 250) * 250,
            RejectReason.MALFORMED,
        ),
        Bomb("fixext1", "extension type 1, 1 byte", b"\xd4\x01\x00", RejectReason.MALFORMED),
        Bomb(
            "timestamp ext",
            "msgpack timestamp (ext -1)",
            b"\xd6\xff\x00\x00\x00\x01",
            RejectReason.MALFORMED,
        ),
        Bomb(
            "ext in field",
            "plan field 't' as an ext 16 value",
            _plan_with("t", b"\xd8\x05" + b"\x00" * 16),
            RejectReason.MALFORMED,
        ),
        Bomb(
            "int key",
            "top-level map with an int key",
            msgpack.packb({1: 2}),
            RejectReason.MALFORMED,
        ),
        Bomb(
            "bin key",
            "top-level map with a bin key 'v'",
            msgpack.packb({b"v": 1}, use_bin_type=True),
            RejectReason.MALFORMED,
        ),
        Bomb(
            "float key",
            "map with a float64 key",
            b"\x81\xcb" + b"\x00" * 8 + b"\xc0",
            RejectReason.MALFORMED,
        ),
        Bomb("nil key", "map with a nil key", b"\x81\xc0\xc0", RejectReason.MALFORMED),
        Bomb("array key", "map with an array key", b"\x81\x90\xc0", RejectReason.MALFORMED),
        Bomb("map key", "map with a map key", b"\x81\x80\xc0", RejectReason.MALFORMED),
        Bomb(
            "trailing data",
            "a valid plan followed by 60,000 nils",
            valid_plan_payload() + b"\xc0" * 60000,
            RejectReason.MALFORMED,
        ),
        Bomb(
            "huge ints",
            "plan seq as uint64 max",
            _plan_with("q", b"\xcf" + b"\xff" * 8),
            RejectReason.MAGNITUDE,
        ),
        Bomb(
            "huge shape",
            "plan shapes claiming (2^31, 2^31)",
            _plan_with("xs", b"\x92" + (b"\xce" + struct.pack(">I", 2**31)) * 2),
            RejectReason.SHAPE,
        ),
        Bomb(
            "oversize",
            f"{limit + 1} bytes of nils (cap {limit})",
            b"\xc0" * (limit + 1),
            RejectReason.OVERSIZE,
        ),
        Bomb(
            "oversize 1 MiB",
            "1 MiB of random bytes",
            np.random.default_rng(4).bytes(1 << 20),
            RejectReason.OVERSIZE,
        ),
    ]
    return bombs


BOMBS: tuple[Bomb, ...] = tuple(_bombs())


@dataclass(frozen=True, slots=True)
class BombResult:
    bomb: Bomb
    reason: str  # what decode answered ("ACCEPTED" if it did not raise)
    median_us: float
    max_us: float
    peak_kib: float  # tracemalloc peak of one decode


def _decode_reason(payload: bytes) -> str:
    try:
        decode(payload)
    except DecodeError as err:
        return err.reason.value
    return "ACCEPTED"


def peak_kib(fn: Callable[[], object]) -> float:
    """tracemalloc peak (KiB) of one call of ``fn`` (tracemalloc started and stopped here)."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 1024.0


def measure(bomb: Bomb, repeat: int = 200) -> BombResult:
    reason = _decode_reason(bomb.payload)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        _decode_reason(bomb.payload)
        times.append((time.perf_counter() - t0) * 1e6)
    peak = peak_kib(lambda: _decode_reason(bomb.payload))
    return BombResult(bomb, reason, median(times), max(times), peak)


def run(repeat: int = 200, bombs: Sequence[Bomb] = BOMBS) -> list[BombResult]:
    return [measure(b, repeat) for b in bombs]


def table(results: Sequence[BombResult]) -> str:
    head = (
        "| bomb | payload B | reason | median µs | max µs | peak KiB |\n|---|---|---|---|---|---|"
    )
    rows = [
        f"| {r.bomb.name} | {len(r.bomb.payload):,} | {r.reason} | {r.median_us:.1f} |"
        f" {r.max_us:.1f} | {r.peak_kib:.1f} |"
        for r in results
    ]
    return "\n".join([head, *rows])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.decoder_bombs", description=__doc__)
    parser.add_argument("--repeat", type=int, default=200, help="decode calls per bomb")
    args = parser.parse_args(argv)
    results = run(args.repeat)
    print(table(results))
    wrong = [r.bomb.name for r in results if r.reason != r.bomb.reason.value]
    worst = max(results, key=lambda r: r.max_us)
    print(f"\n{len(results)} bombs, {len(wrong)} with an unexpected answer {wrong or ''}")
    print(
        f"slowest max: {worst.bomb.name} {worst.max_us:.1f} µs; largest peak: "
        f"{max(r.peak_kib for r in results):.1f} KiB"
    )
    return 1 if wrong else 0


if __name__ == "__main__":
    raise SystemExit(main())
