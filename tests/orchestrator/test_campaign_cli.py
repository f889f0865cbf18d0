"""``fleet campaign`` on a family campaign (orchestrator/campaign_cli.py): the report files, the
table, worker processes against in-process, and ``--index I`` replay."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import sys
from pathlib import Path

import pytest

from agents.scenario import load_scenario, parse_scenario
from bench.short_campaign import FAMILIES_TOML, short_families_toml
from orchestrator.campaign import run_campaign
from orchestrator.campaign_csv import CSV_FILE
from orchestrator.cli import main
from orchestrator.families import draw_family, family_scenario
from tests.orchestrator.campaign_processes import child_pids, end_and_check_gone, wait_gone

HAVE_MATPLOTLIB = importlib.util.find_spec("matplotlib") is not None


@pytest.fixture(scope="module")
def short_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_families_toml(tmp_path_factory.mktemp("families") / "short.toml")


def test_family_campaign_writes_json_csv_and_the_table(
    short_toml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["campaign", str(short_toml), "--runs", "3", "--seed", "2", "--jobs", "2"]
    environ = dict(os.environ)
    assert main([*args, "--all-algorithms-first", "1", "--out", str(tmp_path)]) == 0
    assert dict(os.environ) == environ  # the workers' one BLAS thread is theirs alone
    out = capsys.readouterr().out
    report = json.loads((tmp_path / "campaign.json").read_text())
    assert report["run_count"] == 3 and report["all_algorithms_first"] == 1
    runs = report["runs"]
    assert [r["algorithms"] for r in runs] == [
        ["fault-free", "algorithm 1", "paper", "algorithm 2"],
        ["fault-free", "algorithm 2"],
        ["fault-free", "algorithm 2"],
    ]
    sc = load_scenario(short_toml)
    assert [r["draw"] for r in runs] == [draw_family(sc, 2, i).to_dict() for i in range(3)]
    assert sum(g["draws"] for g in report["summary"]["by_family"]) == 3

    # the workers give what one process gives
    again = run_campaign(sc, 3, 2, jobs=1, first=1)
    assert json.loads(json.dumps(again.runs)) == runs

    with (tmp_path / CSV_FILE).open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 + 2 + 2
    assert [(r["index"], r["algorithm"]) for r in rows[:5]] == [
        ("0", "fault-free"),
        ("0", "algorithm 1"),
        ("0", "paper"),
        ("0", "algorithm 2"),
        ("1", "fault-free"),
    ]
    assert rows[0]["family"] == runs[0]["family"]
    assert rows[0]["vehicles"] == str(runs[0]["draw"]["vehicles"])
    assert float(rows[3]["min_distance_linked"]) == runs[0]["algorithm 2"]["min_distance_linked"]
    assert not (tmp_path / "draws.csv").exists()  # campaign.csv is the one per-draw file
    if HAVE_MATPLOTLIB:
        assert (tmp_path / "campaign.png").read_bytes()[:4] == b"\x89PNG"
    assert f"perdraw:{tmp_path / CSV_FILE}" in "".join(out.split())  # however it wraps

    for word in ("fault-free", "algorithm 1", "paper", "algorithm 2", "3 draws", runs[0]["family"]):
        assert word in out
    assert (tmp_path / "campaign_timing.json").exists()

    # --index replays a draw with the labels the campaign flew for it, to the same figures
    replay = ["campaign", str(short_toml), "--seed", "2", "--index", "1", "--no-pictures"]
    replay += ["--out", str(tmp_path)]
    assert main([*replay, "--all-algorithms-first", "1"]) == 0
    capsys.readouterr()
    compare = json.loads((tmp_path / "run-1" / "compare.json").read_text())
    assert compare["case_order"] == ["fault-free", "algorithm 2"]
    for label in compare["case_order"]:
        for key in ("formation_error_rms", "formation_error_final", "qp_failures"):
            assert compare["cases"][label][key] == runs[1][label][key]


def test_without_matplotlib_the_campaign_writes_all_but_the_picture(
    short_toml: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "orchestrator.plot_campaign", None)
    args = ["campaign", str(short_toml), "--runs", "1", "--jobs", "1", "--out", str(tmp_path)]
    assert main([*args, "--all-algorithms-first", "0"]) == 0
    captured = capsys.readouterr()
    assert "matplotlib is not installed" in captured.err
    assert "picture:" not in captured.out
    assert (tmp_path / "campaign.json").is_file() and (tmp_path / CSV_FILE).is_file()
    assert not (tmp_path / "campaign.png").exists()


def test_replay_of_one_family_draw(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The shipped file, as a user would: draw 3 of seed 1 (the file's seed; a fast-channel fault
    in a 3-vehicle ring, the smallest fleet among the first draws), all four cases."""
    args = ["campaign", str(FAMILIES_TOML), "--runs", "4", "--index", "3", "--out", str(tmp_path)]
    assert main([*args, "--no-pictures"]) == 0
    capsys.readouterr()
    run_dir = tmp_path / "run-3"
    sc = load_scenario(FAMILIES_TOML)
    draw = draw_family(sc, 1, 3)
    assert draw.vehicles == 3 and draw.family == "fast"
    assert json.loads((run_dir / "draw.json").read_text()) == draw.to_dict()
    flown = parse_scenario(json.loads((run_dir / "scenario.json").read_text()))
    assert flown == family_scenario(sc, draw)
    compare = json.loads((run_dir / "compare.json").read_text())
    assert compare["case_order"] == ["fault-free", "algorithm 1", "paper", "algorithm 2"]
    assert compare["cases"]["fault-free"]["faults"] is False
    assert compare["cases"]["paper"]["algorithm"] == "paper"
    assert not (tmp_path / "campaign.json").exists()  # a replay flies one draw only
    assert not list(run_dir.rglob("*.png"))  # --no-pictures


def test_workers_of_a_killed_campaign_end_with_it(short_toml: Path, tmp_path: Path) -> None:
    """SIGKILL of the campaign process runs none of its cleanup: its spawn-started workers
    notice the orphaning themselves and end (no orphan keeps a core busy)."""
    import subprocess

    from tests.helpers import wait_until

    cmd = [sys.executable, "-m", "orchestrator", "campaign", str(short_toml)]
    cmd += ["--runs", "400", "--jobs", "2", "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        # the two pool workers (the resource tracker is a child too: three or more)
        wait_until(lambda: len(child_pids(proc.pid)) >= 3, timeout=60.0, interval=0.05)
        workers = child_pids(proc.pid)
        proc.kill()
        proc.wait(timeout=30.0)
        wait_gone(workers, 30.0)
    finally:
        end_and_check_gone(proc, workers)


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _environ(pid: int) -> dict[str, str]:
    raw = Path(f"/proc/{pid}/environ").read_bytes()
    return dict(item.split("=", 1) for item in raw.decode().split("\0") if "=" in item)


def test_pool_workers_start_with_one_blas_thread(short_toml: Path, tmp_path: Path) -> None:
    """Each spawned worker's environment, as it started (numpy reads it on import): one BLAS
    and OpenMP thread, except where the campaign's own environment says otherwise."""
    import signal
    import subprocess

    from orchestrator.campaign import WORKER_ENV
    from tests.helpers import wait_until

    env = {k: v for k, v in os.environ.items() if k not in WORKER_ENV}
    env["OMP_NUM_THREADS"] = "3"  # the user's choice, kept
    cmd = [sys.executable, "-m", "orchestrator", "campaign", str(short_toml)]
    cmd += ["--runs", "4", "--jobs", "2", "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def workers() -> list[int]:
        return [c for c in child_pids(proc.pid) if b"spawn_main" in _cmdline(c)]

    try:
        wait_until(lambda: len(workers()) == 2, timeout=60.0, interval=0.05, message="2 workers")
        for pid in workers():
            found = _environ(pid)
            assert {name: found.get(name) for name in WORKER_ENV} == {
                "OPENBLAS_NUM_THREADS": "1",
                "OMP_NUM_THREADS": "3",
                "MKL_NUM_THREADS": "1",
            }, pid
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30.0) == 128 + signal.SIGTERM
