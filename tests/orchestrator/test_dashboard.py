"""Tests for the live dashboard rendering (orchestrator/dashboard.py)."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest
from rich.console import Console, RenderableType

from agents.scenario import Scenario, load_scenario
from bus.messages import Channel, VehicleMode
from orchestrator.dashboard import ascii_map, render, render_progress_line
from orchestrator.fleet_state import FleetState, ProcessState
from orchestrator.keyboard import KeyMapper
from tests.orchestrator.fleet_states import tm

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="module")
def triangle() -> Scenario:
    return load_scenario(SCENARIOS / "paper_triangle.toml")


def to_text(renderable: RenderableType, width: int = 140) -> str:
    buffer = io.StringIO()
    console = Console(file=buffer, width=width, color_system=None, force_terminal=False)
    console.print(renderable)
    return buffer.getvalue()


def faulted_triangle(scenario: Scenario) -> FleetState:
    """Step 13 of the paper triangle: vehicle 2's fast channel failed at 1 s, detected."""
    s = FleetState.from_scenario(scenario)
    for vid in scenario.vehicle_ids:
        s.set_process(vid, ProcessState.STARTING, 0.0)
    s.on_telemetry(tm(1, 0, (0.0, 0.0), ages={2: 1, 3: 1}))
    s.on_telemetry(tm(2, 0, (10.0, 0.0), ages={1: 1, 3: 1}))
    s.on_telemetry(tm(3, 0, (5.0, 8.66), ages={1: 1, 2: 1}))
    s.set_channel(2, Channel.FAST, True, 1.0)
    s.on_telemetry(
        tm(
            1,
            13,
            (1.3, 0.0),
            mode=VehicleMode.NEIGHBOUR_FAULTY,
            vf=(2,),
            ages={2: 5, 3: 1},
            solve_ms=0.8,
        )
    )
    s.on_telemetry(
        tm(
            2,
            13,
            (7.3, 0.0),
            mode=VehicleMode.FAULTY,
            vf=(1, 3),
            ages={1: 5, 3: 5},
            fast_ok=False,
            solve_ms=1.2,
            qp_failures=2,
            misses=1,
        )
    )
    s.on_telemetry(tm(3, 13, (6.3, 8.66), mode=VehicleMode.LOST_NEIGHBOUR, vf=(2,), lost=(2,)))
    return s


def row(text: str, first: str) -> str:
    """The table line starting with ``first`` (after blanks and box characters)."""
    for line in text.splitlines():
        if re.match(rf"^[\s│]*{re.escape(first)}\s", line):
            return line
    raise AssertionError(f"no line starting with {first!r} in\n{text}")


def test_render_contains_everything(triangle: Scenario) -> None:
    s = faulted_triangle(triangle)
    text = to_text(render(s, triangle, width=140))
    # header
    assert "paper_triangle" in text
    assert "reconfigurable" in text
    assert "step 13" in text
    assert "1.30 s" in text
    assert "d_min 4.00 m" in text
    assert "min distance 6.00 m (1-2, t=1.30 s)" in text
    # vehicle rows
    r1, r2, r3 = row(text, "1"), row(text, "2"), row(text, "3")
    assert "running" in r1 and "neighbour_faulty" in r1 and "2:5 3:1" in r1
    assert "faulty" in r2 and "DOWN" in r2 and "1,3" in r2 and "1:5 3:5" in r2
    assert "lost_neighbour" in r3 and "DOWN" not in r3
    assert r1.count("up") == 2
    assert "DOWN" in r2 and " up " in r2  # fast down, slow up
    assert "0.65/" in r1  # median of 0.5 and 0.8
    # pair table: distances and minima
    p12 = row(text, "1-2")
    assert "6.00" in p12 and "10.00" in p12  # current 6 m, desired 10 m (before t = 2 s)
    assert "8.72" in row(text, "2-3")
    # map: the three ids drawn
    map_lines = [line for line in text.splitlines() if line.count("│") >= 2]
    drawn = "".join(line.rsplit("│", 2)[-2] for line in map_lines if "map" not in line)
    for digit in "123":
        assert digit in drawn
    # events and footer
    assert "t=1.30 s  vehicle 1 detects vehicle 2 faulty" in text
    assert "vehicle 2: own fast channel failed" in text
    assert "vehicle 3: vehicle 2 lost" in text
    assert "injected: vehicle 2 fast channel DOWN" in text
    assert KeyMapper(triangle.vehicle_ids).footer_text() in text


def test_render_is_deterministic(triangle: Scenario) -> None:
    s = faulted_triangle(triangle)
    first = to_text(render(s, triangle, width=140))
    assert to_text(render(s, triangle, width=140)) == first
    assert to_text(render(faulted_triangle(triangle), triangle, width=140)) == first


def test_render_before_any_telemetry(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    text = to_text(render(s, triangle))
    assert "no telemetry" in text
    assert "no events yet" in text
    assert "starting" in text


def test_render_narrow_with_a_pending_prefix(triangle: Scenario) -> None:
    s = faulted_triangle(triangle)
    mapper = KeyMapper(triangle.vehicle_ids)
    mapper.feed("k")
    text = to_text(render(s, triangle, width=90, keys=mapper), width=90)
    assert "keys: k… kill/restart vehicle [123]?" in text
    assert "vehicle 1 detects vehicle 2 faulty" in text


def test_pair_below_d_min_and_killed_vehicle(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    s.on_telemetry(tm(1, 30, (0.0, 0.0)))
    s.on_telemetry(tm(2, 30, (3.5, 0.0)))
    s.on_telemetry(tm(3, 30, (1.75, 6.0)))
    s.set_process(3, ProcessState.KILLED, 3.0, "SIGKILL")
    text = to_text(render(s, triangle))
    assert "min distance 3.50 m (1-2" in text
    assert "3.50" in row(text, "1-2")
    assert "killed" in row(text, "3")
    line = render_progress_line(s, triangle)
    assert "BELOW d_min" in line
    assert "normal 3" in line


def test_events_show_the_last_eight(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    for n in range(20):
        s.log(n * 0.1, "info", f"note number {n:02d}")
    text = to_text(render(s, triangle))
    assert "note number 11" not in text
    for n in range(12, 20):
        assert f"note number {n:02d}" in text


def test_ascii_map_geometry(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    s.on_telemetry(tm(1, 0, (0.0, 0.0)))
    s.on_telemetry(tm(2, 0, (10.0, 0.0)))
    s.on_telemetry(tm(3, 0, (5.0, 8.66)))
    lines = ascii_map(s, triangle).plain.splitlines()
    grid = lines[:15]
    assert len(grid) == 15 and all(len(line) == 40 for line in grid)
    where = {ch: (r, line.index(ch)) for r, line in enumerate(grid) for ch in "123" if ch in line}
    assert where["1"][0] == where["2"][0]  # same y
    assert where["3"][0] < where["1"][0]  # north is up
    assert where["1"][1] < where["3"][1] < where["2"][1]
    assert "1 col=" in lines[15]
    # two vehicles in one cell
    s.on_telemetry(tm(2, 1, (0.01, 0.0)))
    s.on_telemetry(tm(1, 1, (0.0, 0.0)))
    assert "*" in ascii_map(s, triangle).plain


def test_progress_line(triangle: Scenario) -> None:
    s = faulted_triangle(triangle)
    line = render_progress_line(s, triangle)
    assert "\n" not in line
    assert "t=   1.30 s" in line
    assert "step    13" in line
    assert "min distance 6.00 m (1-2)" in line
    assert "BELOW" not in line
    assert "faulty 1, lost_neighbour 1, neighbour_faulty 1" in line
    assert "down 2:fast" in line
    empty = render_progress_line(FleetState.from_scenario(triangle), triangle)
    assert "no telemetry" in empty
