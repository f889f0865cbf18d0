"""A bare timing loop on the fleet's epoch grid: the deadline-miss baseline of the host.

``python -m bench.timing_loop PERIOD DURATION OUT.json [PHASES]`` sleeps, in each period, to
each of the fleet's control phases (``PHASES``: comma-separated fractions of the period, the
vehicles' :func:`agents.runtime.control_phase`; phase 0 is always among them) and counts, per phase, a miss
whenever it wakes later than that phase's slack, ``(1 - f)`` periods: a vehicle that starts
computing at phase ``f`` misses its deadline when a stall holds it that long, even if it does
no work. So the loop meets the host's stalls (and the fleet's load, which it shares) as a fleet
of vehicles doing nothing would, each at its own moment of the step; ``worst_misses`` is the
worst of those do-nothing vehicles, the figure to set beside the fleet's worst vehicle.
``misses`` counts phase 0 alone (late by more than a whole period).
"""

from __future__ import annotations

import json
import sys
import time


def main() -> int:
    period, duration, out = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
    given = sys.argv[4].split(",") if len(sys.argv) > 4 else []
    phases = sorted({0.0, *(float(f) for f in given)})  # phase 0 always: ``misses``
    epoch = time.time()
    steps = int(duration / period)
    misses = dict.fromkeys(phases, 0)
    late_ms: list[float] = []  # of phase 0, one per step
    for k in range(steps):
        for f in phases:
            target = epoch + (k + f) * period
            wait = target - time.time()
            if wait > 0:
                time.sleep(wait)
            late = time.time() - target
            if f == 0.0:
                late_ms.append(late * 1e3)
            if late > (1.0 - f) * period:
                misses[f] += 1
    late_ms.sort()
    result = {
        "steps": steps,
        "phases": len(phases),
        "misses": misses[0.0],
        "worst_misses": max(misses.values()),
        "late_ms_p50": late_ms[len(late_ms) // 2],
        "late_ms_p99": late_ms[int(len(late_ms) * 0.99)],
        "late_ms_max": late_ms[-1],
    }
    with open(out, "w") as sink:
        json.dump(result, sink)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
