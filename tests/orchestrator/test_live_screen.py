"""The keys of the live dashboard against the run's clock (orchestrator/live_screen.py): a
fleet key before step 0 or after the scenario's duration is refused with an event line, ``q``
stops a run in flight and only skips the wait at the end once the duration is over."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import pytest
from rich.console import Console

from agents.scenario import Scenario, load_scenario
from bus.messages import Channel
from orchestrator.fleet_state import FleetState
from orchestrator.live_screen import LiveScreen

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


class FakeRun:
    """What the keys reach of a live run, recorded."""

    def __init__(self, scenario: Scenario, t: float) -> None:
        self.scenario = scenario
        self.t = t
        self.calls: list[tuple[Any, ...]] = []
        self.stop_reason = ""

    def now(self) -> float:
        return self.t

    def request_stop(self, reason: str) -> None:
        self.stop_reason = reason

    def toggle_channel(self, vid: int, channel: Channel) -> None:
        self.calls.append(("toggle", vid, channel))

    def kill_or_restart(self, vid: int) -> None:
        self.calls.append(("kill_or_restart", vid))


@pytest.fixture
def triangle() -> Scenario:
    return load_scenario(SCENARIOS / "paper_triangle.toml")


def press(scenario: Scenario, t: float, keys: str) -> tuple[FakeRun, LiveScreen]:
    state = FleetState.from_scenario(scenario)
    screen = LiveScreen(scenario, state, Console())
    run = FakeRun(scenario, t)
    screen.typed(cast(Any, run), keys)
    return run, screen


def test_keys_act_during_the_flight(triangle: Scenario) -> None:
    run, screen = press(triangle, 3.0, "2s3k1")
    assert run.calls == [
        ("toggle", 2, Channel.FAST),
        ("toggle", 3, Channel.SLOW),
        ("kill_or_restart", 1),
    ]
    assert not [e for e in screen.state.events if e.kind == "refused"]


def test_keys_before_the_start_epoch_are_refused(triangle: Scenario) -> None:
    run, screen = press(triangle, -0.6, "1s2k3")
    assert run.calls == [] and run.stop_reason == ""
    texts = [(e.t, e.text) for e in screen.state.events]
    assert texts == [
        (-0.6, "key 1 refused: the fleet is not flying yet"),
        (-0.6, "key s2 refused: the fleet is not flying yet"),
        (-0.6, "key k3 refused: the fleet is not flying yet"),
    ]


def test_after_the_duration_keys_are_refused_and_q_keeps_the_run_complete(
    triangle: Scenario,
) -> None:
    run, screen = press(triangle, triangle.timing.duration + 0.2, "2q")
    assert run.calls == [] and run.stop_reason == ""
    assert [e.text for e in screen.state.events] == ["key 2 refused: the run has ended"]
    assert screen.leave_at_end


def test_q_in_flight_stops_the_run(triangle: Scenario) -> None:
    run, screen = press(triangle, 4.0, "kq")
    assert run.stop_reason == "quit key" and not screen.leave_at_end
    assert screen.mapper.pending is None
