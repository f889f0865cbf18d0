"""Pictures in run folders: ``fleet sim`` / ``compare`` write them, ``fleet plot`` and
``fleet animate`` read a folder back (orchestrator/cli.py, orchestrator/pictures.py)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from agents.scenario import load_scenario
from orchestrator.cli import main

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("matplotlib") is None, reason="matplotlib not installed"
)

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"
PNG = b"\x89PNG"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper triangle cut to 2 s (the fault at 1 s included)."""
    path = tmp_path_factory.mktemp("scenario") / "tiny.toml"
    path.write_text(PAPER.read_text().replace("duration = 12.0", "duration = 2.0"))
    return path


@pytest.fixture(scope="module")
def sim_dir(tiny: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "run"
    assert main(["sim", str(tiny), "--algorithm", "naive", "--out", str(out)]) == 0
    return out


def test_sim_writes_pictures_and_what_redraws_them(sim_dir: Path) -> None:
    for name in ("paths.png", "distances.png"):
        assert (sim_dir / name).read_bytes()[:4] == PNG, name
    flown = load_scenario(sim_dir / "scenario.toml")
    assert flown.algorithm.value == "naive"  # the variant flown, not the file's
    assert flown.timing.duration == 2.0
    events = [json.loads(line) for line in (sim_dir / "events.jsonl").read_text().splitlines()]
    assert events == [{"t": 1.0, "kind": "fail_fast", "vehicle": 2}]


def test_fleet_plot_redraws_a_folder(sim_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("paths.png", "distances.png"):
        (sim_dir / name).unlink()
    assert main(["plot", str(sim_dir)]) == 0
    for name in ("paths.png", "distances.png"):
        assert (sim_dir / name).read_bytes()[:4] == PNG, name
    assert "paths.png" in capsys.readouterr().out


def test_fleet_animate(sim_dir: Path, tmp_path: Path) -> None:
    gif = tmp_path / "out" / "f.gif"
    assert main(["animate", str(sim_dir), "--out", str(gif), "--fps", "20"]) == 0
    assert gif.read_bytes()[:3] == b"GIF"
    assert main(["animate", str(sim_dir), "--fps", "0"]) == 2


def test_fleet_plot_refuses_a_folder_without_a_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plot", str(tmp_path)]) == 2
    assert "no run folder" in capsys.readouterr().err
    (tmp_path / "scenario.toml").write_text(PAPER.read_text())
    assert main(["plot", str(tmp_path)]) == 2  # no telemetry.jsonl
    assert "telemetry.jsonl" in capsys.readouterr().err
    assert main(["animate", str(tmp_path)]) == 2


def test_compare_cases_get_pictures_and_plot_redraws_each(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    assert main(["compare", str(tiny), "--out", str(out)]) == 0
    cases = ("fault-free", "algorithm-1", "algorithm-2")
    for case in cases:
        assert (out / case / "paths.png").read_bytes()[:4] == PNG
        (out / case / "paths.png").unlink()
    assert main(["plot", str(out)]) == 0
    assert all((out / case / "paths.png").is_file() for case in cases)
    assert (out / "distances.png").is_file()  # the three cases in one figure


@pytest.mark.parametrize("command", ["sim", "compare"])
def test_no_pictures_writes_every_result_file_but_the_pictures(
    command: str, tiny: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    assert main([command, str(tiny), "--no-pictures", "--out", str(out)]) == 0
    assert not list(out.rglob("*.png"))
    runs = [out] if command == "sim" else [out / c for c in ("fault-free", "algorithm-2")]
    for run in runs:
        assert {"summary.json", "telemetry.jsonl", "scenario.toml"} <= {
            p.name for p in run.iterdir()
        }
    if command == "compare":
        assert json.loads((out / "compare.json").read_text())["plot"] is None
    assert main(["plot", str(runs[0])]) == 0  # fleet plot draws them later from the folder
    assert (runs[0] / "paths.png").read_bytes()[:4] == PNG
