"""The dashboard of a run with a vehicle started by hand (``fleet live --external-vehicles 3``)
in an emulated 80x24 terminal (pexpect and pyte, as ``test_dashboard_terminal.py``): while the
fleet waits, the screen shows the vehicle's whole command, the one written to
``external_vehicles.txt``; started from that file, the vehicle joins and the 3-vehicle triangle
flies (5 s) to its end. A run quit while it waits prints the command again after the dashboard
(the first print is under the dashboard by then)."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from orchestrator.live_external import EXTERNAL_FILE
from tests.integration.procs import ProcessTracker, short_scenario

pytest.importorskip("pexpect")
pytest.importorskip("pyte")

from tests.integration.dashboard_terminal import (
    START_TIMEOUT,
    flying_dashboard,
    spawn,
    wait_exit,
)

pytestmark = pytest.mark.integration

LABEL = "vehicle 3: not joined yet; start it with"
TITLE = "waiting for the vehicles started by hand"


def command_shown(rows: list[str]) -> list[str] | None:
    """The command folded under vehicle 3's label, as a shell reads it; None until the whole
    block is on screen."""
    if LABEL not in rows:
        return None
    block: list[str] = []
    for row in rows[rows.index(LABEL) + 1 :]:
        block.append(row)
        if not row.endswith("\\"):
            return shlex.split("\n".join(block).replace("\\\n", ""))
    return None


def start(tracker: ProcessTracker, tmp_path: Path, *args: str):
    scenario = short_scenario(tmp_path, 5.0)
    out = tmp_path / "run"
    creds = ["--credentials", str(tmp_path / "creds")]  # made here: hosted, vehicles 1-3
    child, vt = spawn(tracker, scenario, out, 24, 80, "--external-vehicles", "3", *creds, *args)
    return child, vt, out


def test_the_command_of_a_vehicle_started_by_hand_stays_on_screen_until_it_joins(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    child, vt, out = start(tracker, tmp_path, "--exit-at-end")
    shown = vt.wait(command_shown, START_TIMEOUT, "vehicle 3's command on the waiting panel")
    assert any(row.startswith(TITLE) for row in vt.rows()), vt.dump()
    lines = (out / EXTERNAL_FILE).read_text().splitlines()
    assert len(lines) == 1 and shlex.split(lines[0]) == shown, (lines, shown)
    assert shown[shown.index("--vehicle") + 1] == "3" and "--parent-pid" not in shown

    tracker.spawn(shown)  # started by hand, from what the screen shows
    flying = flying_dashboard("paper_triangle", 3, 80, 0.5)
    rows = vt.wait(lambda rows: flying(rows) and rows, START_TIMEOUT, "the fleet flying")
    assert not any(TITLE in row for row in rows), vt.dump()
    assert wait_exit(child, vt, 60.0) == 0, vt.dump()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["external_vehicles"] == [3]
    assert not any("never joined" in row for row in vt.rows()), vt.dump()


def test_a_run_quit_while_it_waits_prints_the_command_again(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    child, vt, out = start(tracker, tmp_path)
    shown = vt.wait(command_shown, START_TIMEOUT, "vehicle 3's command on the waiting panel")
    child.send("q")
    wait_exit(child, vt, 60.0)
    rows = vt.rows()
    after = next((k for k, row in enumerate(rows) if "never joined" in row), None)
    assert after is not None, vt.dump()
    printed = "".join(rows[after:])  # the terminal wraps the long line: compare without blanks
    line = f"external vehicle 3: {shlex.join(shown)}"
    assert "".join(line.split()) in "".join(printed.split()), vt.dump()
    assert (out / EXTERNAL_FILE).read_text() == shlex.join(shown) + "\n"
