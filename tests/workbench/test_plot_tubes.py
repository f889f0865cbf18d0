"""The tubes drawn in ``paths.png`` (orchestrator/plot_tubes.py): around the vehicle of a fault
only, of the age its detecting neighbour used, with the half-widths of the algorithm's tube."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from agents.dynamics import discretize
from agents.scenario import Algorithm, Scenario, load_scenario
from agents.tube import Tube, paper_half_widths
from orchestrator.plot_paths import paths_figure
from orchestrator.plot_tubes import AHEAD_S, INSTANTS, tube_boxes
from orchestrator.run_result import RunResult, result_of_record
from orchestrator.sim import run_sim

ROOT = Path(__file__).resolve().parents[2]
PAPER = load_scenario(ROOT / "scenarios" / "paper_triangle.toml")


def _result(scenario: Scenario) -> RunResult:
    return result_of_record(run_sim(scenario))


@pytest.mark.parametrize("algorithm", [Algorithm.RECONFIGURABLE, Algorithm.PAPER])
def test_boxes_are_the_held_tube_around_the_faulty_vehicle(algorithm: Algorithm) -> None:
    sc = PAPER.with_algorithm(algorithm)
    result = _result(sc)
    boxes = tube_boxes(result)
    assert len(boxes) == INSTANTS * len(AHEAD_S)
    model = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
    mu = np.full(2, sc.reconfiguration.mu)
    f = result.index(2)
    for n, (holder, faulty, t, cx, cy, hx, hy) in enumerate(boxes):
        assert faulty == 2 and holder in sc.neighbours(2)  # the vehicle of the fault only
        k = round(t / sc.timing.dt)
        h = result.index(holder)
        assert result.faulty[k, h, f]  # the holder held it faulty then
        age = int(result.info_ages[k, h, f])
        tau = round(AHEAD_S[n % len(AHEAD_S)] / sc.timing.dt)
        widths = (
            paper_half_widths(model, age, sc.timing.horizon, mu)
            if algorithm is Algorithm.PAPER
            else Tube(model, sc.timing.horizon, mu).over_horizon(age)
        )
        assert (hx, hy) == pytest.approx(tuple(widths[tau - 1]))
        assert (cx, cy) == pytest.approx(tuple(result.positions[k + tau, f]))
    instants = sorted({b[2] for b in boxes})
    assert len(instants) == INSTANTS and instants[0] >= PAPER.faults[0].at
    figure = paths_figure(result)
    drawn = [a for a in figure.axes[0].patches if (a.get_gid() or "").startswith("tube-")]
    assert len(drawn) == len(boxes)


def test_no_tube_without_a_fault_or_for_algorithm_1() -> None:
    assert tube_boxes(_result(PAPER.with_algorithm(Algorithm.NAIVE))) == []
    assert tube_boxes(_result(PAPER.without_faults())) == []
