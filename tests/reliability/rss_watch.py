"""Resident memory of processes from ``/proc`` (VmRSS), sampled in a thread (no tests here)."""

from __future__ import annotations

import threading
from pathlib import Path


def vmrss_kib(pid: int) -> int | None:
    """VmRSS of ``pid`` in KiB from /proc/<pid>/status (None when gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class RssWatch:
    """Samples VmRSS of some PIDs every ``interval`` s in a thread: first, peak and last."""

    def __init__(self, pids: dict[int, int], interval: float = 0.1) -> None:
        self.pids = pids
        self.first = {v: vmrss_kib(p) or 0 for v, p in pids.items()}
        self.peak = dict(self.first)
        self.last = dict(self.first)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            for v, p in self.pids.items():
                r = vmrss_kib(p)
                if r:
                    self.peak[v] = max(self.peak[v], r)
                    self.last[v] = r

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def growth_mib(self) -> dict[int, float]:
        """Peak minus first VmRSS, MiB, per key."""
        return {v: (self.peak[v] - self.first[v]) / 1024.0 for v in self.pids}

    def mark_after(self) -> None:
        """Take the "after" reading (call it once the attack is over)."""
        self.after = {v: vmrss_kib(p) or self.last[v] for v, p in self.pids.items()}

    def after_growth_mib(self) -> dict[int, float]:
        """VmRSS at :meth:`mark_after` minus the first reading, MiB, per key."""
        after = getattr(self, "after", self.last)
        return {v: (after[v] - self.first[v]) / 1024.0 for v in self.pids}
