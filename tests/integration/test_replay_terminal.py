"""``fleet replay`` in an emulated 80x24 terminal (a pty driven by pexpect, its screen kept by
pyte): the recorded run plays in the dashboard under its banner; space pauses, ``.`` seeks one
second forward, ``0`` goes back to the start, ``q`` quits with exit code 0."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import pytest

from orchestrator.cli import main
from tests.integration.procs import REPO, ProcessTracker, short_scenario

pexpect = pytest.importorskip("pexpect")
pytest.importorskip("pyte")

from tests.integration.virtual_terminal import VirtualTerminal  # noqa: E402

pytestmark = pytest.mark.integration

BANNER_RE = re.compile(r"replay t = (\d+\.\d) of (\d+\.\d) s \(([^)]*)\)")
TIMEOUT = 60.0  # s, generous: a loaded machine


def _banner(rows: list[str]) -> tuple[float, float, str] | None:
    for row in rows:
        m = BANNER_RE.search(row)
        if m:
            return float(m[1]), float(m[2]), m[3]
    return None


def test_replay_plays_pauses_seeks_and_quits(
    tracker: ProcessTracker, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    assert (
        main(["sim", str(short_scenario(tmp_path, 6.0)), "--no-pictures", "--out", str(run)]) == 0
    )
    capsys.readouterr()
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    child = pexpect.spawn(
        sys.executable,
        ["-m", "orchestrator", "replay", str(run), "--speed", "0.5"],
        cwd=str(REPO),
        env={**env, "TERM": "xterm-256color"},
        dimensions=(24, 80),
    )
    tracker.add_child(child)
    screen = VirtualTerminal(child, 24, 80)
    _, duration, status = screen.wait(_banner, TIMEOUT, "the replay banner")
    assert duration == pytest.approx(5.9) and status in ("x0.5", "end")
    screen.wait(lambda rows: any(r.lstrip().startswith("id") for r in rows), TIMEOUT, "vehicles")
    child.send(" ")
    paused = screen.wait(
        lambda rows: (b := _banner(rows)) is not None and b[2] == "paused" and b, TIMEOUT, "pause"
    )
    child.send(".")
    target = min(paused[0] + 1.0, duration)
    screen.wait(
        lambda rows: (b := _banner(rows)) is not None and abs(b[0] - target) < 0.05,
        TIMEOUT,
        f"seek to t = {target:.1f}",
    )
    child.send("0")
    screen.wait(lambda rows: (b := _banner(rows)) is not None and b[0] == 0.0, TIMEOUT, "back at 0")
    child.send("q")
    child.expect(pexpect.EOF, timeout=TIMEOUT)
    child.close()
    assert child.exitstatus == 0, screen.dump()
