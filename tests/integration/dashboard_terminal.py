"""The live dashboard driven in a pseudo-terminal (pexpect, its screen kept by pyte): spawning
``fleet live`` in one, reading the dashboard's header, rows, events and legend off the screen,
and waiting for its exit. Used by the dashboard and external-vehicle terminal tests."""

from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path

import pexpect

from orchestrator.keyboard import KeyMapper
from tests.integration.procs import REPO, ProcessTracker
from tests.integration.virtual_terminal import Cell, VirtualTerminal

HEADER_T_RE = re.compile(r"\bt =\s+(-?\d+\.\d+) s")
EVENT_RE = re.compile(r"^t=(-?\d+\.\d+) s  \S")
PROCESS_WORDS = "starting|running|killed|exited|restarting"
ESSENTIAL_COLUMNS = {"id", "process", "mode", "fast", "slow", "V_F", "lost"}
COLUMN_WORDS = ESSENTIAL_COLUMNS | {"info", "age", "p50/p99", "ms", "misses", "QP", "fail", "step"}
START_TIMEOUT = 60.0  # s for the vehicles to start and the fleet to fly on a loaded machine


def spawn(tracker: ProcessTracker, scenario: Path, out: Path, rows: int, cols: int, *args: str):
    tracker.watch(out)
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    child = pexpect.spawn(
        sys.executable,
        ["-m", "orchestrator", "live", str(scenario), "--out", str(out), "--no-pictures", *args],
        cwd=str(REPO),
        env={**env, "TERM": "xterm-256color"},
        dimensions=(rows, cols),
    )
    tracker.add_child(child)
    return child, VirtualTerminal(child, rows, cols)


def events_shown(rows: list[str]) -> list[str]:
    """The event lines between the ``events`` rule and the key legend."""
    start = next((k for k, row in enumerate(rows) if row.startswith("events ─")), None)
    return [] if start is None else [row for row in rows[start + 1 : -1] if row.strip()]


def legend_for(vehicles: int, cols: int) -> str:
    """The key legend the dashboard shows in ``cols`` columns (no prefix pending)."""
    forms = KeyMapper(range(1, vehicles + 1)).legends()
    return next((f for f in forms if len(f) <= cols), forms[-1])


def dashboard(name: str, vehicles: int, rows: list[str]) -> float | None:
    """The header's time when ``rows`` are a whole dashboard laid out for this screen: the
    header (one line, whole) on top, every vehicle's row, the latest events in time order,
    nothing cut short with "…", and at the bottom the key legend of this width (a frame of another size, cut or shifted
    by the resize, does not pass)."""
    header = HEADER_T_RE.search(rows[0])
    if not rows[0].startswith(name) or header is None or not rows[0].endswith("d_min 4.00 m"):
        return None
    if not rows[-1].startswith("keys:") or any("…" in row for row in rows[:-1]):
        return None  # (the legend may show a pending prefix: "k…")
    table = next((row.split() for row in rows if row.startswith("id ")), [])
    if not set(table) >= ESSENTIAL_COLUMNS or not set(table) <= COLUMN_WORDS:
        return None  # the vehicle table's header missing, or cut in a column name
    for vid in range(1, vehicles + 1):
        if not any(re.match(rf"\s*{vid}\s+({PROCESS_WORDS})\b", row) for row in rows):
            return None
    shown = events_shown(rows)
    times = [float(m.group(1)) for m in map(EVENT_RE.match, shown) if m]
    if not times or not EVENT_RE.match(shown[-1]) or times != sorted(times):
        return None
    return float(header.group(1))


def flying_dashboard(name: str, vehicles: int, cols: int, t_min: float = 0.0):
    """A whole dashboard for ``cols`` columns (its full legend), at ``t >= t_min``."""

    def check(rows: list[str]) -> bool:
        t = dashboard(name, vehicles, rows)
        return t is not None and t >= t_min and rows[-1] == legend_for(vehicles, cols)

    return check


def row_of(rows: list[str], vid: int) -> str | None:
    return next((r for r in rows if re.match(rf"\s*{vid}\s+({PROCESS_WORDS})\b", r)), None)


def drawn_row(vt: VirtualTerminal, rows: list[str], vid: int) -> list[Cell] | None:
    """The characters (blanks left out) of vehicle ``vid``'s row as drawn now; None when the
    screen changed since ``rows`` were read."""
    y = next(
        (k for k, r in enumerate(rows) if re.match(rf"\s*{vid}\s+({PROCESS_WORDS})\b", r)), None
    )
    if y is None:
        return None
    cells = vt.styles(y)
    if "".join(c.data for c in cells).rstrip() != rows[y]:
        return None
    return [c for c in cells if c.data.strip()]


def greyed(cells: list[Cell], process: str) -> bool:
    """Every character faint, in the default colour but the ``process`` word's (a stale row)."""
    word = "".join(c.data for c in cells).find(process)
    colours = {c.fg for k, c in enumerate(cells) if not word <= k < word + len(process)}
    return word >= 0 and all(c.faint for c in cells) and colours == {"default"}


def wait_exit(child, vt: VirtualTerminal, timeout: float) -> int:
    if not vt.eof.wait(timeout):
        raise AssertionError(f"no EOF within {timeout:g} s:\n{vt.dump()}")
    vt.join(5.0)
    deadline = time.monotonic() + 20.0
    while child.isalive():
        assert time.monotonic() < deadline, "the orchestrator still runs 20 s after EOF"
        time.sleep(0.05)
    child.close()
    return int(child.exitstatus)
