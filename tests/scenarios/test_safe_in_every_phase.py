"""The certificate across modes: scenarios a new user writes (formation commands before the
last one settled, a lost vehicle coming back, a fault during a turn) keep every linked pair at or
above d_min, fault-free and with Algorithm 2; the paper's formulations do not."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from agents.scenario import Algorithm, Scenario, load_scenario
from orchestrator.metrics import linked_distance_stats
from orchestrator.sim import RunRecord, run_sim

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
CASES = ("square_shrink_rotate", "lost_and_back", "diamond_turn")


def linked_min(record: RunRecord) -> float:
    sc = record.scenario
    stats = linked_distance_stats(record.ids, record.positions, sc.safety.d_min, sc.edges)
    return float(stats.min_distance_linked)


def fallbacks_below_d_min(record: RunRecord) -> int:
    """Fallback steps (a refused solve) after which some linked pair is below d_min."""
    sc = record.scenario
    d_min, ids = sc.safety.d_min, record.ids
    index = {v: n for n, v in enumerate(ids)}
    count = 0
    for row, problem in zip(record.telemetry, record.problems, strict=True):
        if problem != "fallback" or row.step + 1 >= record.positions.shape[0]:
            continue
        p = record.positions[row.step + 1]
        if any(np.linalg.norm(p[index[a]] - p[index[b]]) < d_min for a, b in sc.edges):
            count += 1
    return count


@pytest.fixture(scope="module", params=CASES)
def case(request: pytest.FixtureRequest) -> Scenario:
    return load_scenario(SCENARIOS / f"{request.param}.toml")


@pytest.mark.parametrize("faults", [False, True], ids=["fault-free", "algorithm-2"])
def test_algorithm_2_keeps_every_linked_pair_at_d_min(case: Scenario, faults: bool) -> None:
    sc = case.with_algorithm(Algorithm.RECONFIGURABLE)
    record = run_sim(sc if faults else sc.without_faults())
    assert linked_min(record) >= sc.safety.d_min
    assert fallbacks_below_d_min(record) == 0


@pytest.mark.parametrize("slack_linear", [1e3, 1e5], ids=["weak-penalty", "exact-penalty"])
def test_what_the_certificate_buys_in_the_shrink_and_rotate(slack_linear: float) -> None:
    """The same command with the slack penalty a user may pick: with a weak one (1000, the
    earlier default) the paper's Problem 1 trades collision rows for formation error and comes
    below d_min (primal-infeasible QPs); Algorithm 2 keeps d_min with either."""
    sc = load_scenario(SCENARIOS / "square_shrink_rotate.toml")
    sc = dataclasses.replace(sc, weights=dataclasses.replace(sc.weights, slack_linear=slack_linear))
    assert linked_min(run_sim(sc.with_algorithm(Algorithm.RECONFIGURABLE))) >= sc.safety.d_min
    if slack_linear < 1e4:
        for algorithm in (Algorithm.NAIVE, Algorithm.PAPER):
            record = run_sim(sc.with_algorithm(algorithm))
            assert linked_min(record) < sc.safety.d_min, algorithm
            assert any(p == "fallback" for p in record.problems), algorithm


def test_a_lost_vehicle_back_is_a_switch_without_a_refused_solve() -> None:
    """Lost -> back: the survivors latch the failsafe, release it after the detector's
    hysteresis and return to Problem 1 under 19f, each solve accepted (no fallback)."""
    sc = load_scenario(SCENARIOS / "lost_and_back.toml")
    record = run_sim(sc)
    for vid in (1, 3, 4):
        rows = [
            (row, p)
            for row, p in zip(record.telemetry, record.problems, strict=True)
            if row.sender == vid
        ]
        problems = [p for _, p in rows]
        assert "failsafe" in problems and problems[-1] == "P1", vid
        assert all(p != "fallback" for p in problems), vid
        assert all(row.qp_status.startswith("solved") for row, _ in rows), vid
    assert linked_min(record) >= sc.safety.d_min
