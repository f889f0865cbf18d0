"""The dashboard fits the terminal (orchestrator/dashboard.py): at every size the header, every
vehicle, the latest event and the key legend are on screen, nothing is wider than the
terminal, nothing essential is cut; larger terminals get the pair table, the map and more
events."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console

from agents.scenario import Scenario, load_scenario
from orchestrator.dashboard import render
from orchestrator.fleet_state import FleetState, ProcessState
from orchestrator.keyboard import KeyMapper
from tests.orchestrator.fleet_states import flying

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
TRIANGLE = load_scenario(SCENARIOS / "paper_triangle.toml")
HEXAGON = load_scenario(SCENARIOS / "hexagon_recovery.toml")
BANNER = "run finished: end of scenario at t = 12.00 s"


def screen(
    state: FleetState,
    scenario: Scenario,
    width: int,
    height: int,
    *,
    keys: KeyMapper | None = None,
    finished: str | None = None,
) -> list[str]:
    """The lines a terminal of ``width`` x ``height`` shows."""
    console = Console(width=width, height=height, record=True, file=io.StringIO())
    console.print(render(state, scenario, width=width, height=height, keys=keys, finished=finished))
    return console.export_text().splitlines()


def vehicle_row(lines: list[str], vid: int) -> str:
    found = [line for line in lines if re.match(rf"\s*{vid}\s+(running|killed|exited)\b", line)]
    assert len(found) == 1, (vid, lines)
    return found[0]


def check_essentials(lines: list[str], state: FleetState, width: int, height: int) -> None:
    assert len(lines) == height, "\n".join(lines)
    too_wide = [line for line in lines if len(line) > width]
    assert not too_wide, too_wide
    assert lines[0].startswith(state.scenario.name) and "t = " in lines[0]
    assert "d_min 4.00 m" in lines[0]
    assert lines[-1].startswith("keys:")
    for vid in state.scenario.vehicle_ids:
        vehicle_row(lines, vid)
    assert any(line.startswith("id ") and " mode " in line for line in lines)
    latest = sorted(state.events, key=lambda e: e.t)[-1].format()  # stable: the last logged
    assert latest in lines, (latest, lines)
    cut = [line for line in lines[:-1] if "…" in line]  # the legend may show a prefix: "k…"
    assert not cut, cut


@settings(max_examples=80, deadline=None)
@given(
    width=st.integers(60, 250),
    height=st.integers(20, 70),
    hexagon=st.booleans(),
    steps=st.integers(0, 120),
    events=st.integers(0, 60),
    killed=st.booleans(),
    prefix=st.sampled_from(["", "s", "k"]),
    finished=st.booleans(),
)
def test_the_essentials_fit_every_size(
    width: int,
    height: int,
    hexagon: bool,
    steps: int,
    events: int,
    killed: bool,
    prefix: str,
    finished: bool,
) -> None:
    scenario = HEXAGON if hexagon else TRIANGLE
    state = flying(scenario, steps, events=events)
    if killed:
        state.set_process(2, ProcessState.KILLED, 2.0, "signal 9")
    keys = KeyMapper(scenario.vehicle_ids)
    if prefix:
        keys.feed(prefix)
    banner = BANNER if finished else None
    lines = screen(state, scenario, width, height, keys=keys, finished=banner)
    check_essentials(lines, state, width, height)
    if finished:
        assert lines[1] == BANNER and lines[-1].startswith("keys: q quit")
    elif prefix:
        assert lines[-1].startswith(f"keys: {prefix}… ")
    pairs = [line for line in lines if re.match(r"\s*\d+-\d+\s", line)]
    summary = [line for line in lines if line.startswith("closest:")]
    assert pairs or summary, "no pair at all"


@pytest.mark.parametrize(
    ("scenario", "width", "height"),
    [(TRIANGLE, 80, 24), (HEXAGON, 80, 24), (HEXAGON, 120, 40), (HEXAGON, 200, 50)],
)
def test_the_sizes_of_the_terminals_tried(scenario: Scenario, width: int, height: int) -> None:
    state = flying(scenario, 63, events=20)
    lines = screen(state, scenario, width, height)
    check_essentials(lines, state, width, height)
    text = "\n".join(lines)
    assert len(lines[0].strip()) <= width  # the header on one line
    pair_rows = [line for line in lines if re.match(r"\s*\d+-\d+\s", line)]
    distances = [float(line.split()[2 if "link" in line else 1]) for line in pair_rows]
    assert distances == sorted(distances), "the closest pairs first"
    n_pairs = len(state.pairs)
    if (width, height) == (80, 24):
        assert len(pair_rows) >= 3
        assert "map" in text and ("more" in text or len(pair_rows) == n_pairs)
        assert len([line for line in lines if line.startswith("t=")]) >= 3
    if (width, height) == (120, 40):
        assert len(pair_rows) == n_pairs and "more" not in text  # the full table
    if (width, height) == (200, 50):
        assert len(pair_rows) == n_pairs
        framed = [line for line in lines if "│" in line]
        assert len(framed) > 15 + 1  # a map taller than its default 15 rows
        assert max(len(line.rsplit("│", 2)[-2]) for line in framed if line.count("│") >= 2) > 42
        assert len([line for line in lines if line.startswith("t=")]) > 8  # more events


def test_a_resize_gives_a_new_layout() -> None:
    state = flying(HEXAGON, 63, events=20)
    big = screen(state, HEXAGON, 200, 50)
    small = screen(state, HEXAGON, 80, 24)
    assert len(big) == 50 and len(small) == 24
    check_essentials(small, state, 80, 24)
    assert screen(state, HEXAGON, 200, 50) == big  # a pure function of the state and the size


def test_a_killed_vehicle_is_greyed_and_its_figures_blanked() -> None:
    state = flying(TRIANGLE, 40)
    live = vehicle_row(screen(state, TRIANGLE, 140, 40), 2)
    assert "neighbour_faulty" in live and " up " in live and "40" in live
    state.set_process(2, ProcessState.KILLED, 4.1, "signal 9")
    lines = screen(state, TRIANGLE, 140, 40)
    row = vehicle_row(lines, 2)
    assert row.split() == ["2", "killed"] + ["–"] * (len(row.split()) - 2)
    assert "up" not in row and "faulty" not in row and "40" not in row
    console = Console(width=140, height=40, record=True, file=io.StringIO())
    console.print(render(state, TRIANGLE, width=140, height=40))
    styled = console.export_text(styles=True)
    killed_line = next(line for line in styled.splitlines() if "killed" in line)
    assert "\x1b[2" in killed_line  # dim: greyed
    # a vehicle that flew to the last step and exited keeps its final figures
    done = flying(TRIANGLE, TRIANGLE.steps - 1)
    done.set_process(3, ProcessState.EXITED, 12.0, "code 0")
    assert "neighbour_faulty" in vehicle_row(screen(done, TRIANGLE, 140, 40), 3)


def test_events_are_shown_in_time_order() -> None:
    state = FleetState.from_scenario(TRIANGLE)
    state.log(0.0, "start", "start epoch broadcast to 3 vehicles")
    state.log(-0.5, "refused", "key 1 refused: the fleet is not flying yet")
    state.log(1.0, "inject", "injected: vehicle 2 fast channel DOWN")
    lines = [line for line in screen(state, TRIANGLE, 100, 30) if line.startswith("t=")]
    assert [float(line[2:].split()[0]) for line in lines] == [-0.5, 0.0, 1.0]


def test_the_map_has_a_legend() -> None:
    lines = screen(flying(TRIANGLE, 20), TRIANGLE, 120, 40)
    assert any("1-3 vehicle" in line and "· target slot" in line for line in lines)
