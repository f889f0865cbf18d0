"""Default run folders (orchestrator/run_dirs.py): a new folder per run, ``latest`` pointing at
the newest, so two runs of one scenario never mix their files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orchestrator.cli import main
from orchestrator.run_dirs import LATEST, latest_run_dir, new_run_dir

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"


def test_runs_in_the_same_second_get_their_own_folders(tmp_path: Path) -> None:
    made = [new_run_dir("sim", "x", root=tmp_path, now=1_700_000_000.0) for _ in range(3)]
    assert len(set(made)) == 3 and all(p.is_dir() for p in made)
    assert [p.name.split("-")[-1] for p in made[1:]] == ["2", "3"]
    assert latest_run_dir("sim", "x", root=tmp_path) == made[-1].resolve()
    assert (tmp_path / "sim" / "x" / LATEST).is_symlink()
    assert latest_run_dir("sim", "nothing", root=tmp_path) is None
    later = new_run_dir("sim", "x", root=tmp_path, now=1_700_000_100.0)
    assert latest_run_dir("sim", "x", root=tmp_path) == later.resolve()
    assert sorted(p.name for p in (tmp_path / "sim" / "x").iterdir() if not p.is_symlink()) == [
        p.name for p in sorted([*made, later])
    ]


def test_two_runs_of_one_scenario_leave_two_complete_folders(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    text = PAPER.read_text(encoding="utf-8").replace("duration = 12.0", "duration = 2.0", 1)
    scenario = tmp_path / "short.toml"
    scenario.write_text(text, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    assert main(["sim", str(scenario), "--algorithm", "naive", "--no-pictures"]) == 0
    assert main(["sim", str(scenario), "--no-pictures"]) == 0
    capsys.readouterr()
    parent = tmp_path / "runs" / "sim" / "paper_triangle"
    folders = sorted(p for p in parent.iterdir() if not p.is_symlink())
    assert len(folders) == 2
    algorithms = []
    for folder in folders:
        names = {p.name for p in folder.iterdir()}
        assert {"summary.json", "telemetry.jsonl", "timing.json", "scenario.toml"} <= names
        algorithms.append(json.loads((folder / "summary.json").read_text())["algorithm"])
    assert algorithms == ["naive", "reconfigurable"]
    assert (parent / LATEST).resolve() == folders[1].resolve()
