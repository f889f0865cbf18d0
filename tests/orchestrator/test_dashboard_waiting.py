"""The waiting panel of the live dashboard (orchestrator/dashboard_waiting.py): a folded
command runs in a shell as the one-line command does, every vehicle not joined yet has its
whole command on screen or is named with a pointer to the file, and the dashboard's essentials
stay."""

from __future__ import annotations

import io
import re
import shlex
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console

from agents.scenario import Scenario, load_scenario
from orchestrator.dashboard import render
from orchestrator.dashboard_waiting import ExternalCommand, Waiting, folded_command
from orchestrator.fleet_state import FleetState, ProcessState
from tests.orchestrator.fleet_states import argv_of

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
TRIANGLE = load_scenario(SCENARIOS / "paper_triangle.toml")
HEXAGON = load_scenario(SCENARIOS / "hexagon_recovery.toml")
FILE = "/tmp/pytest-of-someone/pytest-12/test_external0/run/external_vehicles.txt"
WAITING_EVENT = "external, waiting for it"

# the words of shell commands that need no quotes: paths, options, numbers
SAFE_WORD = st.text(
    alphabet="abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789/._-:=@%+,",
    min_size=1,
    max_size=90,
)


def unfold(lines: list[str]) -> list[str]:
    """The words a POSIX shell reads from the folded lines (backslash-newline removed)."""
    return shlex.split("\n".join(lines).replace("\\\n", ""))


@settings(max_examples=200, deadline=None)
@given(argv=st.lists(SAFE_WORD, min_size=1, max_size=20), width=st.integers(1, 200))
def test_a_folded_command_fits_and_reads_back(argv: list[str], width: int) -> None:
    lines = folded_command(argv, width)
    assert all(len(line) <= max(width, 12) for line in lines), lines
    assert unfold(lines) == argv


def test_a_quoted_word_that_fits_stays_whole() -> None:
    argv = ["python", "-m", "agents", "/a folder/with spaces/scenario.toml", "--vehicle", "2"]
    lines = folded_command(argv, 50)
    assert "'/a folder/with spaces/scenario.toml'" in "\n".join(lines)
    assert unfold(lines) == argv and all(len(line) <= 50 for line in lines)


def waiting_state(scenario: Scenario, external: list[int], joined: set[int]) -> FleetState:
    """The fleet at start-up: the spawned vehicles and those joined running, the others
    starting."""
    state = FleetState.from_scenario(scenario)
    for vid in scenario.vehicle_ids:
        up = vid not in external or vid in joined
        state.set_process(vid, ProcessState.RUNNING if up else ProcessState.STARTING, -1.0)
    for vid in external:
        state.log(-1.0, "process", f"vehicle {vid}: {WAITING_EVENT}")
    return state


def shown(state: FleetState, scenario: Scenario, waiting: Waiting, width: int, height: int):
    console = Console(width=width, height=height, record=True, file=io.StringIO())
    console.print(render(state, scenario, width=width, height=height, waiting=waiting))
    return console.export_text().splitlines()


def command_on_screen(lines: list[str], vid: int) -> list[str] | None:
    """The folded command under vehicle ``vid``'s label, unfolded; None without its label."""
    label = f"vehicle {vid}: not joined yet; start it with"
    if label not in lines:
        return None
    block: list[str] = []
    for line in lines[lines.index(label) + 1 :]:
        block.append(line)
        if not line.endswith("\\"):
            break
    return unfold(block)


@settings(max_examples=80, deadline=None)
@given(
    width=st.integers(60, 250),
    height=st.integers(20, 70),
    hexagon=st.booleans(),
    data=st.data(),
)
def test_every_vehicle_waited_for_is_on_screen_with_its_command_or_pointed_to_the_file(
    width: int, height: int, hexagon: bool, data: st.DataObject
) -> None:
    scenario = HEXAGON if hexagon else TRIANGLE
    ids = list(scenario.vehicle_ids)
    external = sorted(data.draw(st.sets(st.sampled_from(ids), min_size=1)))
    joined = data.draw(st.sets(st.sampled_from(external)))
    commands = tuple(ExternalCommand(v, argv_of(v), v in joined) for v in external)
    state = waiting_state(scenario, external, joined)
    lines = shown(state, scenario, Waiting(commands, FILE), width, height)

    assert len(lines) == height and all(len(line) <= width for line in lines), lines
    assert lines[0].startswith(scenario.name) and lines[-1].startswith("keys:")
    for vid in ids:
        assert any(re.match(rf"\s*{vid}\s+(running|starting)\b", line) for line in lines)
    assert f"t=-1.00 s  vehicle {external[-1]}: {WAITING_EVENT}" in lines  # the latest event
    assert lines[3 + len(ids)].startswith("waiting for the vehicles started by hand")
    pointed = " ".join(line for line in lines if "not joined yet: see the file" in line)
    for vid in external:
        if vid in joined:
            assert command_on_screen(lines, vid) is None
            continue
        on_screen = command_on_screen(lines, vid)
        assert on_screen == list(argv_of(vid)) or re.search(rf"\b{vid}\b", pointed), lines
    if joined:
        assert f"joined: vehicle{'s' if len(joined) > 1 else ''} " in "\n".join(lines)


@pytest.mark.parametrize(("width", "height"), [(80, 24), (120, 40), (200, 50)])
def test_one_vehicle_waited_for_shows_its_command_and_the_file(width: int, height: int) -> None:
    commands = (ExternalCommand(2, argv_of(2), True), ExternalCommand(3, argv_of(3), False))
    state = waiting_state(TRIANGLE, [2, 3], {2})
    lines = shown(state, TRIANGLE, Waiting(commands, FILE), width, height)
    assert command_on_screen(lines, 3) == list(argv_of(3))
    assert FILE in "".join(lines)  # (the title may wrap the path)
    assert "joined: vehicle 2" in lines


def test_without_a_height_every_command_is_shown() -> None:
    commands = tuple(ExternalCommand(v, argv_of(v), False) for v in (1, 2, 3))
    state = waiting_state(TRIANGLE, [1, 2, 3], set())
    console = Console(width=100, record=True, file=io.StringIO())
    console.print(render(state, TRIANGLE, width=100, waiting=Waiting(commands, FILE)))
    lines = console.export_text().splitlines()
    assert [command_on_screen(lines, v) for v in (1, 2, 3)] == [list(argv_of(v)) for v in (1, 2, 3)]
