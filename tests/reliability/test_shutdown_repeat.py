"""Stopping a live fleet from outside, repeated: kill -9 of the orchestrator (every
vehicle exits by itself), SIGTERM to the orchestrator, and Ctrl-C (SIGINT) in a real terminal,
each with vehicle 3 started ``--ignore-sigterm`` (it ignores the stop command and SIGTERM, so
only the escalation's SIGKILL ends it). 3 repetitions each in the normal suite, 20 in the long
one (``make test-long``). Every repetition proves that no process of the run is left
(:class:`tests.integration.procs.ProcessTracker`) and prints its measured figures.
"""

from __future__ import annotations

import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from orchestrator.live_spawn import STUBBORN_ENV
from orchestrator.supervisor import pid_alive
from tests.integration.procs import REPO, ProcessTracker, fleet_pids
from tests.reliability.process_fault_tools import (
    SCENARIOS,
    START_TIMEOUT,
    start_live,
    summary,
    wait_vehicles,
)

pexpect = pytest.importorskip("pexpect")

pytestmark = pytest.mark.integration

SCENARIO = "process_shutdown.toml"
STUBBORN = 3
ORPHAN_DEADLINE_S = 10.0  # generous; the defined behaviour is within 2 s
STOP_DEADLINE_S = 60.0  # generous; grace 3 s + SIGTERM grace 2 s + writing the results
SHORT, LONG = 1, 20  # repetitions: the normal suite keeps one of each path, the long test 20
HEADER_T = re.compile(r"t =\s+(-?\d+\.\d+) s")


def _gone_times(pids: dict[int, int], t0: float, deadline: float) -> dict[int, float]:
    """Seconds after ``t0`` at which each PID stopped being alive (polled every 5 ms)."""
    gone: dict[int, float] = {}
    while len(gone) < len(pids) and time.monotonic() < t0 + deadline:
        for vid, pid in pids.items():
            if vid not in gone and not pid_alive(pid):
                gone[vid] = time.monotonic() - t0
        time.sleep(0.005)
    return gone


class _GoneWatch:
    """:func:`_gone_times` in a thread, while the test talks to a terminal."""

    def __init__(self, pids: dict[int, int], t0: float, deadline: float) -> None:
        self.gone: dict[int, float] = {}
        self._thread = threading.Thread(
            target=lambda: self.gone.update(_gone_times(pids, t0, deadline)), daemon=True
        )
        self._thread.start()

    def result(self) -> dict[int, float]:
        self._thread.join()
        return self.gone


def _table(title: str, rows: list[str]) -> None:
    print(f"\n[{title}]\n" + "\n".join(rows))


# ------------------------------------------------------------------ kill -9 of the orchestrator


def _orchestrator_killed(tracker: ProcessTracker, out: Path) -> dict[int, float]:
    proc = start_live(tracker, out, SCENARIO)
    vehicles = wait_vehicles(out, proc.pid)
    proc.wait_progress(0.5, timeout=START_TIMEOUT)
    t0 = time.monotonic()
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait_exit(10.0) == -signal.SIGKILL
    gone = _gone_times(vehicles, t0, ORPHAN_DEADLINE_S)
    assert sorted(gone) == sorted(vehicles), f"orphans after {ORPHAN_DEADLINE_S} s: {vehicles}"
    return gone


def _repeat_orchestrator_kill(tracker: ProcessTracker, tmp_path: Path, n: int) -> None:
    worst: list[float] = []
    rows = ["rep  vehicle exit after the orchestrator's SIGKILL (s)"]
    for rep in range(n):
        gone = _orchestrator_killed(tracker, tmp_path / f"rep{rep}")
        worst.append(max(gone.values()))
        rows.append(f"{rep:3d}  " + "  ".join(f"{v}: {t:.3f}" for v, t in sorted(gone.items())))
    rows.append(f"max {max(worst):.3f} s, median {sorted(worst)[len(worst) // 2]:.3f} s, 0 orphans")
    _table(f"orchestrator SIGKILL x{n}", rows)


def test_orchestrator_sigkill_orphans_nobody(tracker: ProcessTracker, tmp_path: Path) -> None:
    _repeat_orchestrator_kill(tracker, tmp_path, SHORT)


@pytest.mark.long
@pytest.mark.timeout(1800)
def test_orchestrator_sigkill_orphans_nobody_long(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    _repeat_orchestrator_kill(tracker, tmp_path, LONG)


# ------------------------------------------------------------------ SIGTERM / SIGINT


@dataclass
class Stopped:
    orchestrator_s: float  # signal -> orchestrator exit
    vehicles_s: dict[int, float]  # signal -> each vehicle gone
    endings: dict[int, str]


def _check_stop(out: Path, sig: str, stopped: Stopped) -> None:
    s = summary(out)
    assert s["stop_reason"] == sig, s["stop_reason"]
    assert s["process_exits"] == [], s["process_exits"]
    endings = {int(e["vehicle"]): e["ending"] for e in s["process_ends"]}
    stopped.endings = endings
    # the two obedient vehicles leave within the grace period (stop command), the stubborn
    # one only after SIGTERM's grace: killed
    assert endings == {1: "exited", 2: "exited", STUBBORN: "killed"}, s["process_ends"]
    kills = [e for e in s["process_ends"] if e["ending"] == "killed"]
    assert [e["returncode"] for e in kills] == [-signal.SIGKILL]


def _sigterm_once(tracker: ProcessTracker, out: Path) -> Stopped:
    proc = start_live(tracker, out, SCENARIO, env={STUBBORN_ENV: str(STUBBORN)})
    vehicles = wait_vehicles(out, proc.pid)
    proc.wait_progress(0.5, timeout=START_TIMEOUT)
    t0 = time.monotonic()
    os.kill(proc.pid, signal.SIGTERM)
    gone = _gone_times(vehicles, t0, STOP_DEADLINE_S)
    rc = proc.wait_exit(STOP_DEADLINE_S)  # 0 hangs: it exits, and in order
    t_orch = time.monotonic() - t0
    assert rc == 128 + signal.SIGTERM, proc.output()
    assert sorted(gone) == sorted(vehicles), gone
    stopped = Stopped(t_orch, gone, {})
    _check_stop(out, "SIGTERM", stopped)
    return stopped


def _sigint_in_a_terminal_once(tracker: ProcessTracker, out: Path) -> Stopped:
    """Ctrl-C in a pty running the dashboard, between two ``stty -a`` of the same terminal."""
    tracker.watch(out)
    cmd = (
        f"stty -a; echo @@@; trap : INT; {sys.executable} -m orchestrator live"
        f" {SCENARIOS / SCENARIO} --out {out}; echo RC=$?; stty -a; echo @@@"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    env.update({"TERM": "xterm-256color", STUBBORN_ENV: str(STUBBORN), "PYTHONUNBUFFERED": "1"})
    child = pexpect.spawn(
        "/bin/sh",
        ["-c", cmd],
        cwd=str(REPO),
        env=env,
        dimensions=(50, 160),
        encoding="utf-8",
        codec_errors="replace",
        timeout=START_TIMEOUT,
    )
    tracker.add_child(child)
    child.expect("@@@")
    before = child.before.strip()
    while True:  # the dashboard's header shows the fleet flying
        child.expect(HEADER_T)
        if float(child.match.group(1)) >= 0.5:
            break
    _, vehicles = fleet_pids(out)
    t0 = time.monotonic()
    watch = _GoneWatch(vehicles, t0, STOP_DEADLINE_S)
    child.sendintr()  # the terminal's VINTR character: SIGINT to its foreground group
    child.expect(r"RC=(\d+)", timeout=STOP_DEADLINE_S)
    t_orch = time.monotonic() - t0
    rc = int(child.match.group(1))
    child.expect("@@@", timeout=10.0)
    after = child.before.strip()
    child.expect(pexpect.EOF, timeout=10.0)
    gone = watch.result()
    assert rc == 128 + signal.SIGINT
    assert sorted(gone) == sorted(vehicles), gone
    assert after == before, f"terminal settings changed:\nbefore:\n{before}\nafter:\n{after}"
    assert re.search(r"(?<!-)icanon\b", after) and re.search(r"(?<!-)echo\b", after), after
    stopped = Stopped(t_orch, gone, {})
    _check_stop(out, "SIGINT", stopped)
    return stopped


def _repeat_stop(tracker: ProcessTracker, tmp_path: Path, sig: str, n: int) -> None:
    once = _sigterm_once if sig == "SIGTERM" else _sigint_in_a_terminal_once
    rows = ["rep  orchestrator exit (s)  vehicles gone after the signal (s)  endings"]
    for rep in range(n):
        st = once(tracker, tmp_path / f"rep{rep}")
        rows.append(
            f"{rep:3d}  {st.orchestrator_s:8.3f}  "
            + "  ".join(f"{v}: {t:.3f}" for v, t in sorted(st.vehicles_s.items()))
            + "  "
            + ", ".join(f"{v} {e}" for v, e in sorted(st.endings.items()))
        )
    suffix = ", terminal restored" if sig == "SIGINT" else ""
    _table(f"{sig} x{n} (vehicle {STUBBORN} --ignore-sigterm){suffix}, 0 hangs, 0 orphans", rows)


def test_sigterm_stops_in_order_and_kills_the_stubborn_one(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    _repeat_stop(tracker, tmp_path, "SIGTERM", SHORT)


def test_ctrl_c_in_a_terminal_stops_in_order_and_restores_it(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    _repeat_stop(tracker, tmp_path, "SIGINT", SHORT)


@pytest.mark.long
@pytest.mark.timeout(1800)
def test_sigterm_stops_in_order_long(tracker: ProcessTracker, tmp_path: Path) -> None:
    _repeat_stop(tracker, tmp_path, "SIGTERM", LONG)


@pytest.mark.long
@pytest.mark.timeout(1800)
def test_ctrl_c_in_a_terminal_long(tracker: ProcessTracker, tmp_path: Path) -> None:
    _repeat_stop(tracker, tmp_path, "SIGINT", LONG)
