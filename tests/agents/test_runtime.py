"""The pure parts of the live vehicle runtime (the process itself is tested in
``tests/integration`` and ``tests/reliability``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from agents.__main__ import parse_args
from agents.runtime import MAX_STAGGER, control_phase
from agents.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
SCENARIO = load_scenario(REPO / "scenarios" / "hexagon_recovery.toml")
BASE_ARGS = [
    "s.toml",
    "--vehicle",
    "1",
    "--connect",
    "tcp/127.0.0.1:7447",
    "--namespace",
    "n",
    "--run-id",
    "r",
]


def test_control_phases_are_distinct_and_inside_the_stagger() -> None:
    phases = [control_phase(SCENARIO, v, 0.5) for v in SCENARIO.vehicle_ids]
    assert phases[0] == 0.0
    assert len(set(phases)) == len(phases)
    assert all(0.0 <= p < 0.5 for p in phases)
    assert phases == sorted(phases)  # in the scenario's order


def test_no_stagger_means_everyone_at_the_tick() -> None:
    assert {control_phase(SCENARIO, v, 0.0) for v in SCENARIO.vehicle_ids} == {0.0}


def test_control_phase_of_a_stranger_is_an_error() -> None:
    with pytest.raises(ValueError):
        control_phase(replace(SCENARIO), 99, 0.5)


@pytest.mark.parametrize("bad", ["-0.1", str(MAX_STAGGER + 0.01), "nan"])
def test_the_vehicle_refuses_a_stagger_outside_its_range(
    bad: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        parse_args([*BASE_ARGS, "--stagger", bad])
    assert "--stagger" in capsys.readouterr().err
