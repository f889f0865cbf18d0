"""Machinery of the integration tests: real ``fleet live`` runs as subprocesses.

:class:`ProcessTracker` starts every process of a test (``fleet live``, ``fleet router``, a
``pexpect`` child), reads their output in background threads (so no pipe ever blocks), records
the PIDs listed in every ``processes.json`` it was told about (with their start time, so a
recycled PID is never mistaken for ours), and on teardown SIGKILLs whatever of that is still
running and asserts, with a deadline, that nothing is left (``pid_alive`` is False).

The fixtures (``tracker``, ``module_tracker``) are in ``conftest.py``.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from orchestrator.supervisor import pid_alive

REPO = Path(__file__).resolve().parents[2]
SCENARIO = "scenarios/paper_triangle.toml"

RUN_TIMEOUT = 120.0  # s: a full paper_triangle run takes ~15 s of wall time
CLEANUP_TIMEOUT = 15.0  # s for everything to be gone after the final SIGKILLs

PROGRESS_RE = re.compile(r"^t=\s*(-?\d+(?:\.\d+)?) s")


def proc_start_time(pid: int) -> int | None:
    """The kernel start time of ``pid`` (field 22 of /proc/<pid>/stat), None when gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rpartition(")")[2].split()
    try:
        return int(fields[19])
    except (IndexError, ValueError):
        return None


def proc_cmdline(pid: int) -> list[str]:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return [part.decode(errors="replace") for part in raw.split(b"\0") if part]


def read_processes(out: Path) -> dict[str, Any] | None:
    """``out/processes.json``, or None while it is missing or half written."""
    try:
        data = json.loads((out / "processes.json").read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def fleet_pids(out: Path) -> tuple[int | None, dict[int, int]]:
    data = read_processes(out) or {}
    orch = data.get("orchestrator")
    vehicles = {int(k): int(v) for k, v in (data.get("vehicles") or {}).items()}
    return (int(orch) if orch is not None else None), vehicles


def short_scenario(folder: Path, duration: float, scenario: str = SCENARIO) -> Path:
    """``scenario`` (default paper_triangle, its fault still at 1 s) cut to ``duration`` s,
    written into ``folder``."""
    text = (REPO / scenario).read_text()
    found = re.findall(r"^duration = .*$", text, re.M)
    assert len(found) == 1, found
    path = folder / f"{Path(scenario).stem}_{duration:g}s.toml"
    path.write_text(text.replace(found[0], f"duration = {duration!r}"))
    return path


def wait_for(
    predicate: Callable[[], Any], timeout: float, message: str, interval: float = 0.05
) -> Any:
    """Poll ``predicate`` until it returns something truthy (returned); fail after ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"not within {timeout:g} s: {message}")
        time.sleep(interval)


class Proc:
    """A subprocess whose stdout and stderr are read line by line in daemon threads."""

    def __init__(self, argv: Sequence[str], **popen: Any) -> None:
        self.argv = list(argv)
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **popen.pop("env", {})}
        self.popen = subprocess.Popen(
            self.argv,
            cwd=REPO,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            encoding="utf-8",
            errors="replace",
            bufsize=1,
            start_new_session=True,  # a Ctrl-C at the pytest terminal does not reach it
            **popen,
        )
        self.pid = self.popen.pid
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._lock = threading.Lock()
        self._threads = [
            threading.Thread(target=self._pump, args=(self.popen.stdout, self.stdout), daemon=True),
            threading.Thread(target=self._pump, args=(self.popen.stderr, self.stderr), daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _pump(self, stream: Any, sink: list[str]) -> None:
        with contextlib.suppress(ValueError, OSError):
            for line in stream:
                with self._lock:
                    sink.append(line.rstrip("\n"))

    def lines(self) -> list[str]:
        with self._lock:
            return list(self.stdout)

    def output(self) -> str:
        with self._lock:
            return "\n".join(self.stdout) + "\n--- stderr ---\n" + "\n".join(self.stderr)

    def wait_line(self, predicate: Callable[[str], Any], timeout: float, what: str) -> Any:
        """The first truthy ``predicate(line)`` over stdout; fails on timeout or early exit."""
        seen = 0
        deadline = time.monotonic() + timeout
        while True:
            lines = self.lines()
            for line in lines[seen:]:
                found = predicate(line)
                if found:
                    return found
            seen = len(lines)
            if self.popen.poll() is not None:
                self.join_output()
                for line in self.lines()[seen:]:
                    found = predicate(line)
                    if found:
                        return found
                raise AssertionError(
                    f"exited ({self.popen.returncode}) before {what}:\n{self.output()}"
                )
            if time.monotonic() >= deadline:
                raise AssertionError(f"not within {timeout:g} s: {what}:\n{self.output()}")
            time.sleep(0.05)

    def wait_progress(self, t_min: float, timeout: float = 60.0) -> float:
        """Wait for a headless progress line ``t=... s`` with t >= ``t_min``; returns t."""

        def at(line: str) -> float | None:
            m = PROGRESS_RE.match(line.strip())
            return float(m.group(1)) if m and float(m.group(1)) >= t_min else None

        return float(self.wait_line(at, timeout, f"a progress line with t >= {t_min:g}"))

    def wait_exit(self, timeout: float) -> int:
        try:
            rc = self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"pid {self.pid} still running after {timeout:g} s:\n{self.output()}"
            ) from None
        self.join_output()
        return rc

    def join_output(self) -> None:
        for t in self._threads:
            t.join(timeout=5.0)


class ProcessTracker:
    """Everything one test (or module) spawned, and the cleanup that proves it is all gone."""

    def __init__(self) -> None:
        self.procs: list[Proc] = []
        self.children: list[Any] = []  # pexpect.spawn objects
        self.outs: list[Path] = []
        self.known: dict[int, int] = {}  # pid -> its start time, recorded while it was alive
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._watcher = threading.Thread(target=self._watch, daemon=True)
        self._watcher.start()

    # ---- spawning ------------------------------------------------------------------------

    def spawn(self, argv: Sequence[str], **popen: Any) -> Proc:
        proc = Proc(argv, **popen)
        self.procs.append(proc)
        self._remember(proc.pid)
        return proc

    def live(
        self,
        out: Path,
        *args: str,
        headless: bool = True,
        pictures: bool = False,
        scenario: str | Path = SCENARIO,
    ) -> Proc:
        """Start ``fleet live <scenario> ... --out out`` (``args`` appended; the scenario is
        paper_triangle unless given; ``--no-pictures`` unless ``pictures``: the pictures cost
        the orchestrator about 2 s of CPU and only their own tests look at them)."""
        self.watch(out)
        argv = [sys.executable, "-m", "orchestrator", "live", str(scenario), "--out", str(out)]
        if headless:
            argv.append("--headless")
        if not pictures:
            argv.append("--no-pictures")
        return self.spawn([*argv, *args])

    def router(self, *args: str, prefix: Sequence[str] = ()) -> Proc:
        """Start ``fleet router args...`` (after ``prefix``, e.g. ``ip netns exec NS``) and wait
        until it listens."""
        proc = self.spawn([*prefix, sys.executable, "-m", "orchestrator", "router", *args])
        proc.wait_line(lambda line: "router listening" in line, 30.0, "router listening")
        return proc

    def add_child(self, child: Any) -> None:
        """A ``pexpect.spawn`` child to close (forcibly, if need be) on cleanup."""
        self.children.append(child)
        self._remember(child.pid)

    def adopt(self, pid: int) -> None:
        """A process spawned by one of ours (it may outlive its parent): killed, by PID, on
        cleanup if it is still the very process seen now."""
        self._remember(pid)

    def watch(self, out: Path) -> None:
        """Track the PIDs that ``out/processes.json`` lists, now and later."""
        with self._lock:
            if out not in self.outs:
                self.outs.append(out)

    # ---- PID bookkeeping -----------------------------------------------------------------

    def _remember(self, pid: int) -> None:
        with self._lock:
            if pid not in self.known:
                start = proc_start_time(pid)
                if start is not None:  # already gone: nothing of ours to track
                    self.known[pid] = start

    def _scan(self) -> None:
        with self._lock:
            outs = list(self.outs)
        for out in outs:
            orch, vehicles = fleet_pids(out)
            for pid in ([orch] if orch else []) + list(vehicles.values()):
                if pid in self.known:
                    continue
                if self._looks_like_fleet(pid, out, orch):
                    self._remember(pid)

    def _looks_like_fleet(self, pid: int, out: Path, orch: int | None) -> bool:
        """A PID seen for the first time: ours only if its command line says so (it may be a
        recycled PID of an unrelated process)."""
        argv = proc_cmdline(pid)
        if pid == orch:
            return "orchestrator" in argv and str(out) in argv
        return "agents" in argv and "--parent-pid" in argv and str(orch) in argv

    def _watch(self) -> None:
        while not self._stop.wait(0.2):
            with contextlib.suppress(Exception):
                self._scan()

    def still_ours(self, pid: int) -> bool:
        """``pid`` is alive and is the very process we recorded (same start time): a PID we
        never saw alive, or one recycled since, is not ours."""
        recorded = self.known.get(pid)
        if recorded is None or not pid_alive(pid):
            return False
        return proc_start_time(pid) == recorded

    # ---- teardown ------------------------------------------------------------------------

    def cleanup(self) -> None:
        self._stop.set()
        self._watcher.join(timeout=5.0)
        self._scan()
        # what the test itself should have seen end: reported, but killed all the same
        leftovers = [pid for pid in self.known if self.still_ours(pid)]
        for child in self.children:
            with contextlib.suppress(Exception):
                if child.isalive():
                    child.kill(signal.SIGKILL)
            with contextlib.suppress(Exception):
                child.close(force=True)
        for proc in self.procs:
            if proc.popen.poll() is None:
                proc.popen.kill()
        for pid in [pid for pid in self.known if self.still_ours(pid)]:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        for proc in self.procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.popen.wait(timeout=CLEANUP_TIMEOUT)
        deadline = time.monotonic() + CLEANUP_TIMEOUT
        alive = [pid for pid in self.known if self.still_ours(pid)]
        while alive and time.monotonic() < deadline:
            time.sleep(0.05)
            alive = [pid for pid in self.known if self.still_ours(pid)]
        for out in self.outs:
            orch, vehicles = fleet_pids(out)
            for pid in ([orch] if orch else []) + list(vehicles.values()):
                assert not self.still_ours(pid), f"{out}/processes.json: pid {pid} still alive"
        assert alive == [], f"processes still alive after cleanup: {alive}"
        assert leftovers == [], f"had to SIGKILL processes the test left behind: {leftovers}"
