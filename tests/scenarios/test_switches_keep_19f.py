"""Every mode switch keeps (19f): across detection, lost, the failsafe latch, a vehicle coming
back, the detector's hysteresis and the release to Problem 1, each Algorithm 2 plan's inputs stay
within ``mu`` of the previous plan's for the same steps, so no switch changes what a neighbour's
tube assumes and no switch saturates the fleet at once."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from agents.controller import Controller, Decision, Situation
from agents.scenario import load_scenario
from orchestrator.sim import run_sim

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@dataclass(frozen=True)
class Made:
    controller: int  # id() of the controller: one per vehicle
    k: int
    decision: Decision


@contextmanager
def recorded_decisions() -> Iterator[list[Made]]:
    made: list[Made] = []
    original = Controller.step

    def step(self: Controller, x: np.ndarray, s: Situation) -> Decision:
        d = original(self, x, s)
        made.append(Made(id(self), s.k, d))
        return d

    Controller.step = step  # type: ignore[method-assign]
    try:
        yield made
    finally:
        Controller.step = original  # type: ignore[method-assign]


@pytest.mark.parametrize("name", ["lost_and_back", "diamond_turn", "hexagon_recovery"])
def test_every_plan_after_the_first_obeys_19f_across_the_switches(name: str) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    mu = sc.reconfiguration.mu
    with recorded_decisions() as made:
        run_sim(sc)
    by_vehicle: dict[int, list[Made]] = {}
    for m in made:
        by_vehicle.setdefault(m.controller, []).append(m)
    switches = 0
    for plans in by_vehicle.values():
        for before, after in itertools.pairwise(plans):
            d = after.decision
            if d.status.startswith("braking") or not d.rate_limited:
                # a vehicle that hears nobody brakes (its neighbours bound it by the failsafe
                # contract); a failsafe escape says so in its plan's r flag
                assert d.status.startswith(("braking", "solved:retreat")), (after.k, d.status)
                continue
            shift = after.k - before.k
            previous = before.decision.inputs[shift:]
            n = previous.shape[0]
            assert np.all(np.abs(d.inputs[:n] - previous) <= mu + 1e-7), (after.k, d.problem)
            switches += d.problem != before.decision.problem or d.latched != before.decision.latched
    assert switches > 0  # the run did switch modes
