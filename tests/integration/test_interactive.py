"""The dashboard in a real terminal (a pty driven by pexpect): it shows the fleet, the key ``2``
fails vehicle 2's fast channel (the table shows DOWN, the event log the detections), ``q`` quits
cleanly."""

from __future__ import annotations

import json
import os
import re
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from orchestrator.run_folder import load_run
from orchestrator.run_marks import fault_spans
from orchestrator.supervisor import pid_alive
from tests.integration.procs import REPO, SCENARIO, ProcessTracker, fleet_pids

pexpect = pytest.importorskip("pexpect")

pytestmark = pytest.mark.integration

ANSI_RE = re.compile(
    r"\x1b\[[0-?]*[ -/]*[@-~]"  # CSI (colours, cursor moves, erase)
    r"|\x1b\][^\x07\x1b]*(?:\x07|\x1b\\)"  # OSC
    r"|\x1b[@-Z\\-_]"  # other two-byte escapes
)
HEADER_T_RE = re.compile(r"paper_triangle .*?\bt =\s+(-?\d+\.\d+) s")

# the event texts of orchestrator/fleet_state.py (FleetState._diff) for vehicle 2's fast fault
DETECTIONS = (
    "vehicle 2: own fast channel failed",
    "vehicle 1 detects vehicle 2 faulty",
    "vehicle 3 detects vehicle 2 faulty",
)


class Terminal:
    """Drains a pexpect child in a thread (the dashboard must never block on a full pty) and
    keeps the output with the ANSI codes stripped."""

    def __init__(self, child: object) -> None:
        self.child = child
        self._chunks: list[str] = []
        self._lock = threading.Lock()
        self.eof = threading.Event()
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while True:
            try:
                data = self.child.read_nonblocking(65536, timeout=0.2)  # type: ignore[attr-defined]
            except pexpect.TIMEOUT:
                continue
            except (pexpect.EOF, OSError, ValueError):
                self.eof.set()
                return
            with self._lock:
                self._chunks.append(data)

    def text(self) -> str:
        with self._lock:
            raw = "".join(self._chunks)
        return ANSI_RE.sub("", raw).replace("\r", "")

    def wait(self, predicate: Callable[[str], object], timeout: float, what: str) -> object:
        deadline = time.monotonic() + timeout
        while True:
            found = predicate(self.text())
            if found:
                return found
            if self.eof.is_set():
                raise AssertionError(f"the dashboard ended before {what}:\n{self.tail()}")
            if time.monotonic() >= deadline:
                raise AssertionError(f"not within {timeout:g} s: {what}:\n{self.tail()}")
            time.sleep(0.1)

    def tail(self, n: int = 60) -> str:
        return "\n".join(self.text().splitlines()[-n:])

    def join(self, timeout: float) -> None:
        self._thread.join(timeout)


def _latest_t(text: str) -> float | None:
    found = HEADER_T_RE.findall(text)
    return float(found[-1]) if found else None


def _event_times(text: str, message: str) -> list[float]:
    """The times (s) of the event lines ``t=... s  message`` shown so far."""
    return [float(t) for t in re.findall(rf"t=(-?\d+\.\d+) s\s+{re.escape(message)}", text)]


def _detected_after(t0: float) -> Callable[[str], bool]:
    """Every one of :data:`DETECTIONS` has an event line at or after ``t0`` (s)."""

    def check(text: str) -> bool:
        return all(any(t >= t0 for t in _event_times(text, d)) for d in DETECTIONS)

    return check


def _vehicle_table_shown(text: str) -> bool:
    return any(_is_table_header(line) for line in text.splitlines()) and bool(
        re.search(r"^\s*2\s+\S", text, re.M)
    )


def _is_table_header(line: str) -> bool:
    words = line.split()
    return words[:1] == ["id"] and {"process", "mode", "fast", "slow", "V_F"} <= set(words)


def _fast_down(vid: int) -> Callable[[str], bool]:
    """A frame where vehicle ``vid``'s row says DOWN in the ``fast`` column of the table."""

    def check(text: str) -> bool:
        column: int | None = None
        for line in text.splitlines():
            if _is_table_header(line):
                column = line.index(" fast ") + 1
            elif column is not None and re.match(rf"\s*{vid}\s", line):
                if line[column : column + 4] == "DOWN":
                    return True
                column = None  # one check per frame
        return False

    return check


def test_dashboard_key_fails_fast_channel_and_q_quits(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    tracker.watch(out)
    child = pexpect.spawn(
        sys.executable,
        ["-m", "orchestrator", "live", SCENARIO, "--no-faults", "--no-pictures", "--out", str(out)],
        cwd=str(REPO),
        env={
            **{k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")},
            "TERM": "xterm-256color",
        },
        dimensions=(50, 160),
        encoding="utf-8",
        codec_errors="replace",
    )
    tracker.add_child(child)
    term = Terminal(child)

    term.wait(
        lambda s: "paper_triangle" in s and _vehicle_table_shown(s),
        60.0,
        "the dashboard with the scenario name and the vehicle table",
    )
    term.wait(lambda s: (_latest_t(s) or -1.0) >= 2.0, 60.0, "t >= 2 s in the header")
    assert not _fast_down(2)(term.text()), "vehicle 2 fast channel DOWN before any key"

    child.send("2")
    term.wait(_fast_down(2), 20.0, "vehicle 2's fast channel DOWN in the vehicle table")
    injection = "injected: vehicle 2 fast channel DOWN"
    term.wait(lambda s: _event_times(s, injection), 20.0, "the injection event")
    t_injected = _event_times(term.text(), injection)[0]
    # (after the injection: a host stall may raise a real-time detector's alarm before it)
    term.wait(
        _detected_after(t_injected), 20.0, f"the detection events {DETECTIONS} after {injection}"
    )
    t_key = _latest_t(term.text())

    child.send("q")
    if not term.eof.wait(20.0):
        raise AssertionError(f"no EOF within 20 s of 'q':\n{term.tail()}")
    term.join(5.0)
    # EOF is the pty closing; the exit may follow a moment later (close() would signal it)
    deadline = time.monotonic() + 20.0
    while child.isalive():
        assert time.monotonic() < deadline, "the orchestrator still runs 20 s after EOF"
        time.sleep(0.05)
    child.close()
    assert child.exitstatus == 0, (child.exitstatus, child.signalstatus, term.tail())

    orch, vehicles = fleet_pids(out)
    assert orch is not None and orch == child.pid and sorted(vehicles) == [1, 2, 3]
    assert [p for p in [orch, *vehicles.values()] if pid_alive(p)] == []
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "live"
    assert summary["stop_reason"] == "quit key"
    # the key-injected fault is measured like a scripted one
    found = {
        (d["vehicle"], d["suspect"]) for d in summary["detections"] if d["latency_s"] is not None
    }
    assert {(2, 2), (1, 2), (3, 2)} <= found
    # the pictures shade the key-injected fault: its span, read back from the folder
    spans = fault_spans(load_run(out).events, end=float("inf"))
    assert [(s.vehicle, s.what, s.source) for s in spans] == [(2, "fail fast", "key")]
    print(
        f"\n[interactive] key '2' at dashboard t~{t_key}, min_distance"
        f" {summary['min_distance']}, detections {summary['detections']},"
        f" stop_reason {summary['stop_reason']}"
    )
