"""The dashboard in emulated terminals of 80x24, 120x40 and 200x50 (a pty driven by pexpect, its
screen kept by pyte): at every size, during the run, the header, every vehicle, the latest
events and the key legend are on screen; it follows a resize mid-run; a key before the start
epoch is refused; ``k`` then an id kills a vehicle, whose row is blanked and drawn faint (the
dashboard's grey) while a running vehicle's is not; at the end the final
dashboard stays under a banner until ``q`` (or ends by itself with ``--exit-at-end``).

Two flights: the 6-vehicle hexagon (9 s) and the 3-vehicle triangle (5 s)."""

from __future__ import annotations

import json
import os
import re
import sys
import time
from pathlib import Path

import pytest

from orchestrator.keyboard import KeyMapper
from tests.integration.procs import REPO, ProcessTracker, short_scenario

pexpect = pytest.importorskip("pexpect")
pytest.importorskip("pyte")

from tests.integration.virtual_terminal import Cell, VirtualTerminal  # noqa: E402

pytestmark = pytest.mark.integration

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


def test_hexagon_dashboard_at_three_sizes_kill_and_the_end(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    scenario = short_scenario(tmp_path, 9.0, "scenarios/hexagon_recovery.toml")
    out = tmp_path / "run"
    child, vt = spawn(tracker, scenario, out, 40, 120)
    name = "hexagon_recovery"

    # a key before the start epoch is refused
    vt.wait(lambda rows: rows[-1].startswith("keys:"), START_TIMEOUT, "the key legend")
    child.send("1")
    refused = "key 1 refused: the fleet is not flying yet"
    vt.wait(lambda rows: any(refused in r for r in events_shown(rows)), 20.0, refused)

    # 120x40: everything, the full pair table
    at_120 = flying_dashboard(name, 6, 120, 1.0)
    rows = vt.wait(lambda rows: at_120(rows) and rows, START_TIMEOUT, "t >= 1 s at 120x40")
    pairs = [r for r in rows if re.match(r"\s*\d-\d\s", r)]
    assert len(pairs) == 15 and not any("more" in r for r in rows), vt.dump()
    assert any("map" in r for r in rows), vt.dump()

    # resized mid-run to 80x24: the essentials, then a kill with its pending prefix shown
    vt.resize(24, 80)
    at_80 = flying_dashboard(name, 6, 80)
    vt.wait(at_80, 10.0, "the dashboard laid out for 80x24")
    child.send("k")
    vt.wait(lambda rows: rows[-1].startswith("keys: k… "), 10.0, "the pending prefix k…")
    child.send("2")

    def killed_and_blank(rows: list[str]) -> bool:
        row = row_of(rows, 2)
        return row is not None and row.split()[1] == "killed" and set(row.split()[2:]) == {"–"}

    vt.wait(lambda rows: killed_and_blank(rows) and at_80(rows), 10.0, "vehicle 2 killed, blanked")

    def killed_greyed_running_not(rows: list[str]) -> bool:
        killed, running = drawn_row(vt, rows, 2), drawn_row(vt, rows, 1)
        if not (killed_and_blank(rows) and killed and running):
            return False
        return greyed(killed, "killed") and not any(c.faint for c in running)

    vt.wait(killed_greyed_running_not, 10.0, "vehicle 2's row faint, vehicle 1's not")

    # 200x50: a larger map, more events
    vt.resize(50, 200)

    def wide(rows: list[str]) -> bool:
        map_rows = [r for r in rows if r.count("│") >= 2]
        at_200 = flying_dashboard(name, 6, 200)(rows)
        return at_200 and len(map_rows) > 15 and len(events_shown(rows)) > 8

    vt.wait(wide, 10.0, "the dashboard laid out for 200x50")
    assert killed_and_blank(vt.rows()), vt.dump()

    # the end: the final dashboard stays, keys but q do nothing, q leaves
    vt.wait(lambda rows: rows[1].startswith("run finished (end of scenario)"), 60.0, "the banner")
    child.send("1")
    late = "key 1 refused: the run has ended"
    vt.wait(lambda rows: any(late in r for r in events_shown(rows)), 10.0, late)
    assert child.isalive() and rows_end_with_q(vt.rows()), vt.dump()
    child.send("q")
    assert wait_exit(child, vt, 30.0) == 0, vt.dump()

    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["stop_reason"] == "end of scenario"
    keyed = [e for e in summary["events"] if e.get("source") == "key"]
    assert [(e["kind"], e["vehicle"]) for e in keyed] == [("kill", 2)], keyed


def rows_end_with_q(rows: list[str]) -> bool:
    return rows[-1].startswith("keys: q quit")


def test_triangle_dashboard_follows_resizes_and_exits_at_the_end(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    scenario = short_scenario(tmp_path, 5.0)
    out = tmp_path / "run"
    child, vt = spawn(tracker, scenario, out, 24, 80, "--exit-at-end")
    name = "paper_triangle"
    for rows, cols in ((24, 80), (40, 120), (50, 200)):
        if (rows, cols) != vt.size:
            vt.resize(rows, cols)
        laid_out = flying_dashboard(name, 3, cols, 0.5)
        vt.wait(laid_out, START_TIMEOUT, f"the dashboard at {cols}x{rows}")
        assert any("map" in r for r in vt.rows()), vt.dump()
    assert wait_exit(child, vt, 60.0) == 0, vt.dump()  # --exit-at-end: no q needed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["stop_reason"] == "end of scenario"
