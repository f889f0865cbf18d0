"""The dashboard in emulated terminals of 80x24, 120x40 and 200x50 (a pty driven by pexpect, its
screen kept by pyte): at every size, during the run, the header, every vehicle, the latest
events and the key legend are on screen; it follows a resize mid-run; a key before the start
epoch is refused; ``k`` then an id kills a vehicle, whose row is blanked and drawn faint (the
dashboard's grey) while a running vehicle's is not; at the end the final
dashboard stays under a banner until ``q`` (or ends by itself with ``--exit-at-end``).

Two flights: the 6-vehicle hexagon (9 s) and the 3-vehicle triangle (5 s)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tests.integration.procs import ProcessTracker, short_scenario

pexpect = pytest.importorskip("pexpect")
pytest.importorskip("pyte")

from tests.integration.dashboard_terminal import (  # noqa: E402
    START_TIMEOUT,
    drawn_row,
    events_shown,
    flying_dashboard,
    greyed,
    row_of,
    spawn,
    wait_exit,
)

pytestmark = pytest.mark.integration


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
