"""Optional CPU profile of one live vehicle process (off by default; a developer's tool).

With ``FLEET_PROFILE_DIR=DIR`` every Python thread runs under its own :class:`cProfile.Profile`
timed by :func:`time.thread_time` (CPU s); at exit ``DIR/vehicle-V-<n>-<thread>.prof`` per
thread and ``DIR/vehicle-V-threads.json`` (every thread's CPU s). See
``docs/vehicle_process.md``, "Profiling".
"""

from __future__ import annotations

import cProfile
import json
import marshal
import os
import re
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any

__all__ = ["ENV_VAR", "ThreadProfiles", "from_env"]

ENV_VAR = "FLEET_PROFILE_DIR"
_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


class ThreadProfiles:
    """One CPU-time profiler per Python thread, from :meth:`start` (current thread and every
    thread started after it) until :meth:`dump`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._profiles: list[tuple[str, int, cProfile.Profile]] = []  # (name, native id, prof)
        self._started = False

    def start(self) -> None:
        """Profile the calling thread and every thread started from now on."""
        self._started = True
        threading.setprofile(self._bootstrap)
        self._enable_here()

    def _bootstrap(self, _frame: FrameType, _event: str, _arg: Any) -> None:
        # the first profile event of a new thread: replace this hook by the thread's profiler
        sys.setprofile(None)
        self._enable_here()

    def _enable_here(self) -> None:
        prof = cProfile.Profile(time.thread_time)
        with self._lock:
            self._profiles.append(
                (threading.current_thread().name, threading.get_native_id(), prof)
            )
        prof.enable()

    def dump(self, directory: Path, vehicle: int) -> list[Path]:
        """Stop profiling new threads, write the files (see the module doc); their paths."""
        if not self._started:
            return []
        threading.setprofile(None)
        me = threading.get_native_id()
        directory.mkdir(parents=True, exist_ok=True)
        written: list[Path] = []
        with self._lock:
            profiles = list(self._profiles)
        names: dict[int, str] = {}
        for i, (name, tid, prof) in enumerate(profiles):
            if tid == me:
                prof.disable()
            # snapshot_stats reads the other threads' profilers without disabling them
            prof.snapshot_stats()
            path = directory / f"vehicle-{vehicle}-{i}-{_UNSAFE.sub('_', name)}.prof"
            with path.open("wb") as f:
                marshal.dump(prof.stats, f)  # what Profile.dump_stats writes
            written.append(path)
            names[tid] = name
        threads = directory / f"vehicle-{vehicle}-threads.json"
        threads.write_text(json.dumps(_thread_cpu(names), indent=1, sort_keys=True) + "\n")
        written.append(threads)
        return written


def _thread_cpu(names: dict[int, str]) -> list[dict[str, object]]:
    """CPU seconds (user + system) of every thread of this process, from ``/proc``."""
    out: list[dict[str, object]] = []
    try:
        tasks = sorted(Path("/proc/self/task").iterdir())
    except OSError:
        return out
    for task in tasks:
        try:
            comm = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        tid = int(task.name)
        cpu_s = (int(fields[11]) + int(fields[12])) / _CLK_TCK
        out.append({"tid": tid, "comm": comm, "name": names.get(tid, comm), "cpu_s": cpu_s})
    return out


def from_env() -> tuple[ThreadProfiles, Path] | None:
    """Started profilers and their output directory when ``FLEET_PROFILE_DIR`` is set."""
    directory = os.environ.get(ENV_VAR)
    if not directory:
        return None
    profiles = ThreadProfiles()
    profiles.start()
    return profiles, Path(directory)
