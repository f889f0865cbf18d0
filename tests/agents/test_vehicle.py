"""Receive rules of :class:`agents.vehicle.VehicleNode` that depend on the receiver's clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.mission import mission_for
from agents.vehicle import VehicleNode
from bus.messages import Channel, PlanMsg, VehicleMode
from orchestrator.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
SCENARIO = load_scenario(REPO / "scenarios" / "paper_triangle.toml")
H = SCENARIO.timing.horizon
DT = SCENARIO.timing.dt


def plan(step: int, seq: int, sent_at: float) -> PlanMsg:
    return PlanMsg(
        sender=2,
        boot=7,
        seq=seq,
        step=step,
        sent_at=sent_at,
        states=np.tile([10.0, 0.0, 1.0, 0.0], (H + 1, 1)),
        inputs=np.zeros((H, 2)),
        mode=VehicleMode.NORMAL,
        rate_limited=False,
    )


def node_at(k: int) -> VehicleNode:
    node = VehicleNode(mission_for(SCENARIO, 1), boot=1)
    node._k = k  # as control(k, ...) leaves it
    return node


def test_a_receiver_running_late_accepts_plans_that_are_on_time_by_the_clock() -> None:
    """The control loop ran step 30 last, but the clock says step 33: a neighbour's plan of
    step 33 (and 34, the skew allowance) is on time, not from the future."""
    node = node_at(30)
    now = 33 * DT + 0.01
    assert node.on_plan(Channel.FAST, 2, plan(33, 33, 33 * DT), now)
    assert node.on_plan(Channel.FAST, 2, plan(34, 34, 34 * DT), now)
    assert node.rejected.total() == 0


def test_a_plan_stamped_two_steps_ahead_of_the_clock_is_from_the_future() -> None:
    node = node_at(30)
    now = 30 * DT + 0.01
    assert not node.on_plan(Channel.FAST, 2, plan(32, 32, 30 * DT), now)
    assert node.rejected == {"future": 1}
    assert node.on_plan(Channel.FAST, 2, plan(31, 31, 30 * DT), now)  # skew allowance


def test_a_neighbour_running_ahead_does_not_push_its_usable_plan_out() -> None:
    """Live, a neighbour may send its plan of step 31 before this node runs step 31. That plan
    waits for step 32; step 31 uses the neighbour's plan of step 30, not an older one."""
    node = node_at(30)
    assert node.on_plan(Channel.FAST, 2, plan(30, 30, 30 * DT), 30 * DT + 0.01)
    assert node.on_plan(Channel.FAST, 2, plan(31, 31, 31 * DT), 31 * DT - 0.001)
    held = node._freshest(2, 31)
    assert held is not None and held.step == 30
    held = node._freshest(2, 32)
    assert held is not None and held.step == 31
