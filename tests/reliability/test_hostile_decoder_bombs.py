"""Decoder bombs: every bomb of ``bench/decoder_bombs.py`` is rejected with
DecodeError (and the reason the bench lists) and one decode peaks below 10 MB of traced memory.

Timing belongs to the benchmark (``python -m bench.decoder_bombs``), never to a test.
"""

from __future__ import annotations

import contextlib

import pytest

from bench.decoder_bombs import BOMBS, Bomb, peak_kib
from bus.codec import DecodeError, decode

PEAK_LIMIT_KIB = 10 * 1024  # 10 MB


@pytest.mark.parametrize("bomb", BOMBS, ids=[b.name for b in BOMBS])
def test_bomb_is_rejected_with_bounded_memory(bomb: Bomb) -> None:
    with pytest.raises(DecodeError) as info:
        decode(bomb.payload)
    assert info.value.reason == bomb.reason, str(info.value)

    def attempt() -> None:
        with contextlib.suppress(DecodeError):
            decode(bomb.payload)

    peak = peak_kib(attempt)
    print(f"\n[bomb] {bomb.name}: {info.value.reason.value}, tracemalloc peak {peak:.1f} KiB")
    assert peak < PEAK_LIMIT_KIB


def test_every_reason_of_the_bench_is_a_decode_reason() -> None:
    # The bench lists the codec's own reasons only (the node's reasons are never raised here).
    assert {b.reason.value for b in BOMBS} <= {"malformed", "shape", "magnitude", "oversize"}
    assert len({b.name for b in BOMBS}) == len(BOMBS)
