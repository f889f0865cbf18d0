"""The paper's three cases (orchestrator/compare.py): the verdicts of Figure 4."""

from __future__ import annotations

import dataclasses
import importlib.util
import io
import json
import sys
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console
from rich.text import Text

from agents.scenario import Algorithm, load_scenario
from orchestrator.compare import (
    CASES,
    case_scenarios,
    compare,
    compare_records,
    detection_latency_max,
    render_compare_table,
    run_cases,
    slug,
)
from orchestrator.metrics import distance_stats
from orchestrator.plot import pair_order, plot_run
from orchestrator.results import formation_error_series
from orchestrator.sim import RunRecord, run_sim

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml"
HAVE_MATPLOTLIB = importlib.util.find_spec("matplotlib") is not None


@pytest.fixture(scope="module")
def records() -> dict[str, RunRecord]:
    return run_cases(load_scenario(PAPER))


@pytest.fixture(scope="module")
def ablated() -> RunRecord:
    """Algorithm 2 on the same faults with its tube ablated (no margins; the rate limit,
    hardened rows and plans ending at rest kept)."""
    scenario = load_scenario(PAPER)
    no_tube = dataclasses.replace(
        scenario, reconfiguration=dataclasses.replace(scenario.reconfiguration, tube=False)
    )
    return run_sim(case_scenarios(no_tube)["algorithm 2"])


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("compare")


@pytest.fixture(scope="module")
def result(records: dict[str, RunRecord], out: Path) -> dict[str, Any]:
    return compare_records(records, out)


def test_case_scenarios_differ_only_in_algorithm_and_faults() -> None:
    scenario = load_scenario(PAPER)
    cases = case_scenarios(scenario)
    assert tuple(cases) == CASES
    assert cases["fault-free"].faults == ()
    assert cases["fault-free"].algorithm is Algorithm.RECONFIGURABLE
    assert cases["algorithm 1"].algorithm is Algorithm.NAIVE
    assert cases["algorithm 2"].algorithm is Algorithm.RECONFIGURABLE
    for label in ("algorithm 1", "algorithm 2"):
        assert cases[label].faults == scenario.faults != ()
    for case in cases.values():
        same = dataclasses.replace(case, algorithm=scenario.algorithm, faults=scenario.faults)
        assert same == scenario


def test_fault_free_is_safe_and_converges(result: dict[str, Any]) -> None:
    case = result["cases"]["fault-free"]
    assert case["min_distance"] >= 4.0
    assert case["steps_below_d_min"] == 0
    assert case["formation_error_final"] < 0.1
    assert case["detections"] == []
    assert result["verdicts"]["fault-free"] is True


def test_algorithm_1_violates_d_min(result: dict[str, Any]) -> None:
    case = result["cases"]["algorithm 1"]
    assert case["min_distance"] < 4.0
    assert case["steps_below_d_min"] > 0
    assert result["verdicts"]["algorithm 1"] is False


def test_algorithm_2_is_safe_loose_and_bounded(
    result: dict[str, Any], records: dict[str, RunRecord], ablated: RunRecord
) -> None:
    case = result["cases"]["algorithm 2"]
    free = result["cases"]["fault-free"]
    assert case["min_distance"] >= 4.0
    assert case["steps_below_d_min"] == 0
    assert result["verdicts"]["algorithm 2"] is True
    # Loose: a larger formation error than fault-free, and by the tube: the faulty neighbour's
    # 19f tube does not fit the 5 m triangle, so the formation stays open (more than 1 m off
    # at the end) and the fleet keeps a berth more than 1 m wider than without the tube
    # (which closes the triangle: 4.84 m, final error 0.002 m)
    assert case["formation_error_rms"] > free["formation_error_rms"]
    assert case["formation_error_final"] > 1.0
    without_tube = distance_stats(ablated.ids, ablated.positions, 4.0).min_distance
    assert without_tube >= 4.0
    assert case["min_distance"] > without_tube + 1.0
    # ... but bounded: over the second half, tighter than the commanded change itself (the
    # fault-free error just after the command); the whole 19f tube of a faulty neighbour whose
    # plans stream in is committed, so under a persistent fault it stays loose, not converging
    errors = formation_error_series(records["algorithm 2"]).max(axis=1)
    commanded = float(formation_error_series(records["fault-free"]).max())
    assert case["formation_error_final"] == pytest.approx(float(errors[-1]), abs=1e-6)
    assert float(errors[len(errors) // 2 :].max()) < commanded
    assert case["formation_error_final"] < commanded
    # Every involved vehicle noticed the fault.
    assert {d["vehicle"] for d in case["detections"]} == {1, 2, 3}
    assert all(d["latency_s"] is not None for d in case["detections"])


def test_files_written(result: dict[str, Any], out: Path) -> None:
    on_disk = json.loads((out / "compare.json").read_text())
    assert on_disk == result
    assert on_disk["case_order"] == list(CASES)
    for label in CASES:
        folder = out / slug(label)
        for name in ("summary.json", "timing.json", "telemetry.jsonl"):
            assert (folder / name).is_file(), folder / name
        summary = json.loads((folder / "summary.json").read_text())
        for key, value in result["cases"][label].items():
            if key in summary:
                assert summary[key] == value
    assert set(result["verdicts"]) == set(CASES)


@pytest.mark.skipif(not HAVE_MATPLOTLIB, reason="matplotlib not installed")
def test_plot_written(result: dict[str, Any], out: Path) -> None:
    png = out / "distances.png"
    assert result["plot"] == "distances.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


def test_render_compare_table(result: dict[str, Any]) -> None:
    table = render_compare_table(result)
    assert table.row_count == 3
    assert list(table.columns[0].cells) == list(CASES)
    styles = {}
    for label, cell in zip(CASES, table.columns[1].cells, strict=True):
        assert isinstance(cell, Text)
        styles[label] = cell.style
    assert styles == {"fault-free": "green", "algorithm 1": "red", "algorithm 2": "green"}
    console = Console(width=80, record=True, file=io.StringIO())
    console.print(table)
    text = console.export_text()
    assert "algorithm 1" in text
    assert f"{result['cases']['algorithm 1']['min_distance']:.3f}" in text
    assert max(len(line) for line in text.splitlines()) <= 80


def test_compare_end_to_end(tmp_path: Path) -> None:
    s = load_scenario(PAPER)
    short = dataclasses.replace(s, timing=dataclasses.replace(s.timing, duration=2.0))
    result = compare(short, tmp_path, pictures=False)
    assert result["case_order"] == list(CASES)
    assert (tmp_path / "compare.json").is_file()
    assert all((tmp_path / slug(label) / "summary.json").is_file() for label in CASES)


def test_pair_order_puts_links_first() -> None:
    scenario = load_scenario(PAPER)
    four = dataclasses.replace(
        scenario,
        vehicles=(*scenario.vehicles, dataclasses.replace(scenario.vehicles[0], id=4)),
        links=scenario.links[:2],
    )
    # paper links 1-2 and 2-3 first (sorted), then the others.
    assert pair_order(four) == [(1, 2), (2, 3), (1, 3), (1, 4), (2, 4), (3, 4)]


def test_plot_without_matplotlib(
    records: dict[str, RunRecord],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert plot_run(records["algorithm 2"], tmp_path / "x.png") is False
    assert not (tmp_path / "x.png").exists()
    assert "matplotlib" in capsys.readouterr().err


@pytest.mark.skipif(not HAVE_MATPLOTLIB, reason="matplotlib not installed")
def test_plot_run(records: dict[str, RunRecord], tmp_path: Path) -> None:
    assert plot_run(records["algorithm 1"], tmp_path / "run.png") is True
    assert (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"


README = PAPER.parents[1] / "README.md"
README_CASES = {
    "fault-free": "fault-free",
    "fault, Algorithm 1 (naive DRHC)": "algorithm 1",
    "fault, Algorithm 2 (reconfigurable, tubes)": "algorithm 2",
}


def _readme_comparison() -> dict[str, list[str]]:
    """The README's table under "Reproducing the paper's Figure 4": case -> its cells (bold
    marks dropped), keyed by the case labels of :data:`CASES`."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## Reproducing the paper's Figure 4", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ")]
    assert rows[0].split("|")[1].strip() == "case"
    table = {}
    for line in rows[1:]:
        cells = [c.strip().replace("**", "") for c in line.strip("|").split("|")]
        table[README_CASES[cells[0]]] = cells[1:]
    return table


def test_readme_comparison_table_is_what_compare_computes(result: dict[str, Any]) -> None:
    """Every figure of the README's comparison table, as ``fleet compare`` computes it:
    min distance, steps below d_min, formation error RMS and final (m, 3 decimals), the largest
    detection latency (s, 2 decimals, "–" without a detection)."""
    table = _readme_comparison()
    assert list(table) == list(CASES)
    for label, cells in table.items():
        case = result["cases"][label]
        latency, missed = detection_latency_max(case["detections"])
        assert missed == 0
        want = [
            f"{case['min_distance']:.3f} m",
            str(case["steps_below_d_min"]),
            f"{case['formation_error_rms']:.3f} m",
            f"{case['formation_error_final']:.3f} m",
            "–" if latency is None else f"{latency:.2f} s",
        ]
        assert cells == want, label
