"""The run's arrays (orchestrator/run_result.py) and a run folder read back (run_folder.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from agents.scenario import load_scenario
from orchestrator.metrics import pair_distances
from orchestrator.results import summarize, write_run
from orchestrator.run_folder import RunFolderError, load_run, write_run_inputs
from orchestrator.run_result import RunResult, result_of_record
from orchestrator.sim import RunRecord, run_sim

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"


@pytest.fixture(scope="module")
def record() -> RunRecord:
    """Algorithm 1 on the paper triangle, cut to 5 s (fault at 1 s, closest approach ~4 s)."""
    sc = load_scenario(PAPER).with_algorithm("naive")
    return run_sim(dataclasses.replace(sc, timing=dataclasses.replace(sc.timing, duration=5.0)))


@pytest.fixture(scope="module")
def result(record: RunRecord) -> RunResult:
    return result_of_record(record)


def test_shapes_follow_the_record(record: RunRecord, result: RunResult) -> None:
    n_t, n_v = record.positions.shape[:2]
    assert result.times.shape == (n_t,) and n_t == record.scenario.steps + 1
    for name in ("positions", "velocities", "inputs"):
        assert getattr(result, name).shape == (n_t, n_v, 2), name
    assert result.modes.shape == result.problems.shape == (n_t, n_v)
    assert result.info_ages.shape == result.faulty.shape == result.lost.shape == (n_t, n_v, n_v)
    assert result.pairs == ((1, 2), (1, 3), (2, 3))
    assert result.distances.shape == (n_t, 3)
    assert result.linked.tolist() == [True, True, True]


def test_arrays_are_the_records(record: RunRecord, result: RunResult) -> None:
    np.testing.assert_array_equal(result.positions, record.positions)
    np.testing.assert_array_equal(result.times, record.times)
    dist = pair_distances(record.positions)
    np.testing.assert_array_equal(result.distances[:, result.pair_index(3, 1)], dist[:, 0, 2])
    for row, problem in zip(record.telemetry, record.problems, strict=True):
        n, k = result.index(row.sender), row.step
        np.testing.assert_array_equal(result.velocities[k, n], row.state[2:4])
        np.testing.assert_array_equal(result.inputs[k, n], row.applied)
        assert result.modes[k, n] == row.mode.value
        assert result.problems[k, n] == problem
        for j, age in row.info_age.items():
            assert result.info_ages[k, n, result.index(j)] == age
        for j in result.ids:
            assert result.faulty[k, n, result.index(j)] == (j in row.faulty_neighbours)
    # the state after the last step has no telemetry row
    assert np.isnan(result.inputs[-1]).all() and (result.modes[-1] == "").all()
    assert result.summary == summarize(record)


def test_the_fault_shows_in_the_arrays(result: RunResult) -> None:
    """Vehicle 2's fast channel fails at 1 s: its neighbours put it in V_F and use older plans."""
    k = 20
    one, two = result.index(1), result.index(2)
    assert result.faulty[k, one, two] and not result.faulty[5, one, two]
    assert result.modes[k, two] == "faulty" and result.modes[5, two] == "normal"
    assert result.info_ages[k, one, two] > result.info_ages[5, one, two]
    assert np.isnan(result.info_ages[k, one, one])
    assert not result.safe and result.summary["min_distance"] < result.d_min


def test_folder_round_trip(record: RunRecord, result: RunResult, tmp_path: Path) -> None:
    summary = write_run(record, tmp_path)
    write_run_inputs(record, tmp_path)
    back = load_run(tmp_path)
    assert back.ids == result.ids and back.scenario == record.scenario
    assert back.summary == summary and back.mode == "sim"
    steps = record.scenario.steps  # the folder has no row for the state after the last step
    assert back.times.shape == (steps,)
    np.testing.assert_allclose(back.positions, result.positions[:steps], atol=1e-6)
    np.testing.assert_allclose(back.velocities, result.velocities[:steps], atol=1e-6)
    np.testing.assert_array_equal(back.modes, result.modes[:steps])
    np.testing.assert_array_equal(back.faulty, result.faulty[:steps])
    assert list(back.events) == record.events


def test_a_folder_without_scenario_is_refused(record: RunRecord, tmp_path: Path) -> None:
    write_run(record, tmp_path)
    with pytest.raises(RunFolderError, match=r"scenario\.toml"):
        load_run(tmp_path)
