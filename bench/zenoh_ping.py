"""Raw Zenoh publisher-to-subscriber latency between two processes, as a baseline.

``python -m bench.zenoh_ping pub ENDPOINT KEY RATE DURATION`` publishes the wall-clock send time
at RATE Hz; ``python -m bench.zenoh_ping sub ENDPOINT KEY DURATION OUT.json`` records
``receive - send`` of each sample. Both connect as clients to the fleet's own router, so the
baseline shares the run's load.
"""

from __future__ import annotations

import json
import struct
import sys
import threading
import time

from bus.zenoh_transport import ZenohTransport


def pub(endpoint: str, key: str, rate: float, duration: float) -> None:
    with ZenohTransport.client([endpoint]) as t:
        t.wait_for_subscribers(key, timeout=10.0)
        end = time.time() + duration
        period = 1.0 / rate
        k = 0
        start = time.time()
        while time.time() < end:
            target = start + k * period
            wait = target - time.time()
            if wait > 0:
                time.sleep(wait)
            t.publish(key, struct.pack("<d", time.time()) + bytes(400))  # plan-sized payload
            k += 1


def sub(endpoint: str, key: str, duration: float, out: str) -> None:
    samples: list[float] = []
    lock = threading.Lock()

    def on(_k: str, payload: bytes) -> None:
        now = time.time()
        (sent,) = struct.unpack_from("<d", payload)
        with lock:
            samples.append((now - sent) * 1e3)

    with ZenohTransport.client([endpoint]) as t:
        t.subscribe(key, on)
        time.sleep(duration)
    samples.sort()
    n = len(samples)
    result = {
        "samples": n,
        "p50_ms": samples[n // 2] if n else None,
        "p99_ms": samples[int(n * 0.99)] if n else None,
        "max_ms": samples[-1] if n else None,
    }
    with open(out, "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    if sys.argv[1] == "pub":
        pub(sys.argv[2], sys.argv[3], float(sys.argv[4]), float(sys.argv[5]))
    else:
        sub(sys.argv[2], sys.argv[3], float(sys.argv[4]), sys.argv[5])
