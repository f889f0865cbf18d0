"""Ctrl-C and SIGTERM during ``fleet campaign`` on the local pool (orchestrator/
campaign_signals.py, orchestrator/campaign.py): the command, run as a process, exits 128 + the
signal with one line on stderr and no traceback, its finished draws logged and its workers
gone; ``--resume`` then writes the report of an uninterrupted campaign byte for byte. The same
on a Dask cluster: tests/integration/test_campaign_cluster.py."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from bench.short_campaign import short_families_toml
from orchestrator.cli import main
from tests.helpers import wait_until
from tests.orchestrator.campaign_processes import (
    child_pids,
    end_and_check_gone,
    logged_indices,
    wait_gone,
)

RUNS = 3  # two workers start draws 0 and 1: the signal comes before draw 2 is done
SEED = 3
START_TIMEOUT = 120.0  # s for the workers to start and a draw to be logged on a loaded machine
END_TIMEOUT = 30.0  # s for the command, then its children, to end after the signal
REPORT_FILES = ("campaign.json", "campaign.csv")


@pytest.fixture(scope="module")
def short_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_families_toml(tmp_path_factory.mktemp("families") / "short.toml")


def _args(short_toml: Path, out: Path) -> list[str]:
    base = ["campaign", str(short_toml), "--runs", str(RUNS), "--seed", str(SEED)]
    return [*base, "--all-algorithms-first", "0", "--no-pictures", "--out", str(out)]


@pytest.fixture(scope="module")
def whole(short_toml: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder of the campaign flown without interruption (in this process)."""
    out = tmp_path_factory.mktemp("whole")
    assert main([*_args(short_toml, out), "--jobs", "1"]) == 0
    return out


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def test_a_signalled_campaign_ends_its_workers_and_resumes_to_the_same_report(
    signum: signal.Signals,
    short_toml: Path,
    whole: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    cmd = [sys.executable, "-m", "orchestrator", *_args(short_toml, tmp_path), "--jobs", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    children: list[int] = []
    try:
        wait_until(
            lambda: len(logged_indices(tmp_path)) >= 1 or proc.poll() is not None,
            timeout=START_TIMEOUT,
            interval=0.02,
            message="a draw logged",
        )
        children = child_pids(proc.pid)  # the two workers and the resource tracker
        assert proc.poll() is None and len(children) >= 2, "ended before the signal"
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=END_TIMEOUT)
        assert proc.returncode == 128 + signum, err
        wait_gone(children, END_TIMEOUT)
    finally:
        end_and_check_gone(proc, children)
    logged = logged_indices(tmp_path)
    assert 1 <= len(logged) < RUNS and len(set(logged)) == len(logged)
    assert err.splitlines() == [
        f"interrupted ({signum.name}) after {len(logged)} of {RUNS} draws, logged in"
        f" {tmp_path / 'draws.jsonl'}; resume with --resume"
    ]
    assert not (tmp_path / "campaign.json").exists()

    assert main([*_args(short_toml, tmp_path), "--jobs", "1", "--resume"]) == 0
    assert f"resumed: {len(logged)} of {RUNS} draws" in capsys.readouterr().out
    for name in REPORT_FILES:
        assert (tmp_path / name).read_bytes() == (whole / name).read_bytes(), name
    assert sorted(logged_indices(tmp_path)) == list(range(RUNS))  # none flown twice


def test_a_signal_while_a_draw_is_logged_waits_for_its_line(
    short_toml: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """In this process (``--jobs 1``): SIGINT raised inside the logging of draw 1 stops the
    campaign only once that draw's line is on disk, so the log and the count are whole."""
    from orchestrator.campaign_log import DrawLog

    append = DrawLog.append

    def interrupted_append(self: DrawLog, result: dict[str, object], wall_s: float) -> None:
        if result["index"] == 1:
            os.kill(os.getpid(), signal.SIGINT)  # its handler runs here, before the line
        append(self, result, wall_s)

    monkeypatch.setattr(DrawLog, "append", interrupted_append)
    assert main([*_args(short_toml, tmp_path), "--jobs", "1"]) == 130
    assert logged_indices(tmp_path) == [0, 1]
    assert (tmp_path / "draws.jsonl").read_text().endswith("\n")  # no line cut
    assert "interrupted (SIGINT) after 2 of 3 draws" in capsys.readouterr().err


def test_ctrl_c_before_the_campaign_starts_is_exit_130_without_traceback(
    short_toml: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A SIGINT while the command still imports or loads (its own handlers not installed yet):
    KeyboardInterrupt, turned into the same exit code."""
    import orchestrator.campaign_cli as campaign_cli

    def interrupted(args: object, console: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(campaign_cli, "campaign_command", interrupted)
    assert main(_args(short_toml, tmp_path)) == 130
    assert capsys.readouterr().err == "interrupted (SIGINT)\n"
