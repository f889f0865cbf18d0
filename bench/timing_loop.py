"""A bare timing loop on the fleet's epoch grid: the deadline-miss baseline of the host.

``python -m bench.timing_loop PERIOD DURATION OUT.json`` sleeps to each grid point and counts a
miss whenever it wakes more than one period late (the same rule the vehicles apply), so host
stalls show up here exactly as they would in a vehicle that does no work.
"""

from __future__ import annotations

import json
import sys
import time


def main() -> int:
    period, duration, out = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
    epoch = time.time()
    steps = int(duration / period)
    misses = 0
    late_ms: list[float] = []
    for k in range(steps):
        target = epoch + k * period
        wait = target - time.time()
        if wait > 0:
            time.sleep(wait)
        late = time.time() - target
        late_ms.append(late * 1e3)
        if late > period:
            misses += 1
    late_ms.sort()
    result = {
        "steps": steps,
        "misses": misses,
        "late_ms_p50": late_ms[len(late_ms) // 2],
        "late_ms_p99": late_ms[int(len(late_ms) * 0.99)],
        "late_ms_max": late_ms[-1],
    }
    with open(out, "w") as f:
        json.dump(result, f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
