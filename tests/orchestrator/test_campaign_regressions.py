"""Replays of campaign draws that Algorithm 2 once failed (``fleet campaign
scenarios/campaign_triangle.toml --runs 1000 --seed 1``, before the hardened rows).

A draw is a pure function of (scenario, seed, index) (``orchestrator.campaign.draw_run``) and
the simulated runner is deterministic, so each replay flies exactly the conditions of the
campaign run. Both draws command a formation with sides at or near d_min, where the collision
constraints are active in steady state:

* run 13 (worst, 3.974 m): the healthy pair 1-2 (vehicle 3 faulty) -- both QPs infeasible at
  the executed step under the rate limit, both followed their shifted plans into each other;
* run 135 (3.993 m): the faulty vehicle's pair 1-3 -- no QP failure, but the executed rows
  against the tubes out of reach ("solved:retreat"), relaxed to the best reachable value.

Both had the same cause: rows the previous plan could keep were traded for formation cost
(slack on later steps), and under (19f) the rate box then left too little authority to
recover before they became the executed row.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.scenario import Algorithm, Scenario, load_scenario
from orchestrator.campaign import draw_run, draw_scenario
from orchestrator.metrics import distance_stats
from orchestrator.sim import run_sim

CAMPAIGN_TOML = Path(__file__).resolve().parents[2] / "scenarios" / "campaign_triangle.toml"


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load_scenario(CAMPAIGN_TOML)


@pytest.mark.parametrize("index", [13, 135])
def test_formerly_failing_draws_keep_d_min_with_every_qp_solved(
    scenario: Scenario, index: int
) -> None:
    draw = draw_run(scenario, 1, index)
    assert draw.formation_scale is not None and draw.formation_scale < 0.43  # sides < 4.3 m
    variant = draw_scenario(scenario, draw).with_algorithm(Algorithm.RECONFIGURABLE)
    record = run_sim(variant)
    stats = distance_stats(record.ids, record.positions, variant.safety.d_min)
    assert stats.steps_below_d_min == 0
    assert stats.min_distance >= variant.safety.d_min
    rows = [t for t in record.telemetry if t.problem == "P3"]
    assert rows  # the fault was flown with Problem 3
    assert all(t.qp_status == "solved" for t in record.telemetry)  # no fallback, no retreat
