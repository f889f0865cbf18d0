"""The stated Python API (orchestrator/api.py): the same runs as the CLI, as arrays."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import orchestrator
from agents.scenario import Algorithm, Scenario
from orchestrator import api
from orchestrator.compare import CASES, COMPARE_FILE, compare_records
from orchestrator.results import summarize
from orchestrator.sim import run_sim

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"


@pytest.fixture(scope="module")
def short() -> Scenario:
    """The paper triangle cut to 5 s: Algorithm 1's violation (at 4.2 s) included."""
    sc = api.load(PAPER)
    return dataclasses.replace(sc, timing=dataclasses.replace(sc.timing, duration=5.0))


@pytest.fixture(scope="module")
def cases(short: Scenario) -> api.Comparison:
    return api.compare_cases(short)


def test_variant_and_build(short: Scenario) -> None:
    v = api.variant(short, algorithm="naive", faults=False, seed=7)
    assert v.algorithm is Algorithm.NAIVE and v.faults == () and v.seed == 7
    assert api.variant(short) == short
    assert api.variant(PAPER, algorithm=Algorithm.PAPER).algorithm is Algorithm.PAPER
    assert api.build(short.to_dict()) == short


def test_simulate_is_the_sim_runner(short: Scenario) -> None:
    run = api.simulate(short, algorithm="naive", seed=3)
    record = run_sim(api.variant(short, algorithm="naive", seed=3))
    assert run.summary == summarize(record)
    np.testing.assert_array_equal(run.positions, record.positions)
    assert run.scenario.seed == 3 and run.mode == "sim"
    assert api.simulate(short, faults=False).events == ()


def test_compare_verdicts_and_compare_json(
    cases: api.Comparison, short: Scenario, tmp_path: Path
) -> None:
    assert tuple(cases) == CASES and len(cases) == 3
    assert cases.verdicts == {"fault-free": True, "algorithm 1": False, "algorithm 2": True}
    assert cases["algorithm 1"].scenario.algorithm is Algorithm.NAIVE
    assert cases["fault-free"].scenario.faults == ()
    records = {label: run.record for label, run in cases.items() if run.record is not None}
    written = compare_records(records, tmp_path, pictures=False)
    on_disk = json.loads((tmp_path / COMPARE_FILE).read_text())
    assert on_disk == written
    del on_disk["plot"]
    assert cases.as_dict() == on_disk


def test_table_is_the_cli_table(cases: api.Comparison) -> None:
    text = cases.table()
    assert "three cases (d_min = 4 m)" in text
    assert all(label in text for label in CASES)
    assert f"{cases['algorithm 1'].summary['min_distance']:.3f}" in text


def test_package_names_are_the_api() -> None:
    assert orchestrator.simulate is api.simulate
    assert orchestrator.compare_cases is api.compare_cases
    assert orchestrator.RunResult is api.RunResult
    with pytest.raises(AttributeError):
        _ = orchestrator.no_such_name  # type: ignore[attr-defined]


def test_to_pandas_frames(cases: api.Comparison) -> None:
    pd = pytest.importorskip("pandas")
    run = cases["algorithm 1"]
    frames = run.to_pandas()
    n_t, n_v = run.positions.shape[:2]
    assert isinstance(frames.vehicles, pd.DataFrame)
    assert len(frames.vehicles) == n_t * n_v
    row = frames.vehicles[(frames.vehicles.step == 20) & (frames.vehicles.vehicle == 2)].iloc[0]
    assert row["mode"] == run.modes[20, run.index(2)] == "faulty"
    assert row["x"] == run.positions[20, run.index(2), 0]
    assert len(frames.pairs) == n_t * len(run.pairs)
    low = frames.pairs.loc[frames.pairs.distance.idxmin()]
    assert (low["i"], low["j"]) == (1, 2)
    assert low["distance"] == pytest.approx(run.summary["min_distance"], abs=1e-6)
    edges = 2 * len(run.scenario.edges)  # each link seen from both ends
    assert len(frames.neighbours) == n_t * edges
    seen = frames.neighbours[(frames.neighbours.step == 20) & (frames.neighbours.neighbour == 2)]
    assert seen.faulty.all() and (seen.info_age > 1).all()
    assert frames.events.to_dict("records") == [{"t": 1.0, "kind": "fail_fast", "vehicle": 2}]
