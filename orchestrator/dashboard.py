"""The live dashboard: a pure function from :class:`~orchestrator.fleet_state.FleetState` and
the terminal's size to a ``rich`` renderable (the caller owns the ``rich.live.Live`` and
refreshes it), plus a one-line progress string for headless runs.

Nothing here reads a clock or does I/O: the same state and size render to the same text. The
layout (``docs/orchestrator.md``, "The dashboard"): the header line, the vehicle table (every
vehicle; as many columns as fit), the pairs (closest first) beside or above the map (while the
fleet waits for vehicles started by hand, the waiting panel of
:mod:`orchestrator.dashboard_waiting` in their place), the latest events, the key legend; the
parts shrink in that order of importance to fit ``height`` rows.
Distances are metres, times seconds on the fleet's shared time axis.
"""

from __future__ import annotations

import math
from collections import Counter

from rich.console import Group, RenderableType
from rich.rule import Rule
from rich.table import Table
from rich.text import Text

from agents.scenario import Scenario
from orchestrator.dashboard_map import (
    MAP_COLS,
    MAP_FRAME_COLS,
    MAP_FRAME_ROWS,
    MAP_ROWS,
    MODE_STYLE,
    ascii_map,
    map_panel,
)
from orchestrator.dashboard_parts import (
    NONE,
    Part,
    event_lines,
    header_line,
    pair_summary,
    pair_table,
    vehicle_table,
)
from orchestrator.dashboard_waiting import Waiting, waiting_part
from orchestrator.fleet_state import FleetState
from orchestrator.keyboard import KeyMapper

__all__ = [
    "EVENTS_SHOWN",
    "MAP_COLS",
    "MAP_ROWS",
    "MODE_STYLE",
    "ascii_map",
    "render",
    "render_progress_line",
]

EVENTS_SHOWN = 8  # event lines without a height limit
EVENTS_MIN = 3  # event lines kept before the pairs and the map get room
MAP_MIN_ROWS = 5  # the map's grid, at least (else no map)
MAP_MIN_COLS = 30
SIDE_GAP = 3  # columns between the pair table and the map beside it
NARROW = 110  # columns: without a height limit, below this the pairs and the map are stacked


def _legend(keys: KeyMapper, width: int | None, finished: bool) -> Text:
    forms = keys.legends(finished=finished)
    text = next((f for f in forms if width is None or len(f) <= width), forms[-1])
    return Text(text, style="dim", no_wrap=True, overflow="crop")


def _map_size(rows: int, cols: int) -> tuple[int, int]:
    """The map grid for a room of ``rows`` x ``cols`` (frame included): all the rows, columns
    at most three per row (a character is half as wide as tall: a square area spans 2 per
    row) so that a wide room does not make a thin strip."""
    grid_rows = rows - MAP_FRAME_ROWS
    return grid_rows, min(cols - MAP_FRAME_COLS, max(MAP_MIN_COLS, 3 * grid_rows))


def _side_by_side(left: RenderableType, right: RenderableType) -> Table:
    grid = Table.grid(padding=(0, SIDE_GAP, 0, 0))
    grid.add_column(vertical="top")
    grid.add_column(vertical="top")
    grid.add_row(left, right)
    return grid


def _middle(state: FleetState, scenario: Scenario, width: int, rows: int) -> Part:
    """The pairs and the map in ``rows`` rows of ``width``: the map beside the pair table when
    both fit across, else under it when there is room; at worst one line of the closest
    pairs."""
    n_pairs = len(state.pairs)
    if rows <= 0:
        return Part(Text(""), 0, width)
    if rows < min(n_pairs, 3) + 2:  # a table would show fewer than three pairs
        return Part(pair_summary(state, scenario, width), 1, width)
    table = pair_table(state, scenario, rows - 2)
    map_cols = width - table.cols - SIDE_GAP
    if map_cols >= MAP_MIN_COLS + MAP_FRAME_COLS and rows >= MAP_MIN_ROWS + MAP_FRAME_ROWS:
        grid_rows, grid_cols = _map_size(rows, map_cols)
        panel = map_panel(state, scenario, grid_cols, grid_rows)
        return Part(_side_by_side(table.renderable, panel), rows, width)
    table = pair_table(state, scenario, min(n_pairs + 1, rows - 2))
    below = rows - table.rows
    if below >= MAP_MIN_ROWS + MAP_FRAME_ROWS and width >= MAP_MIN_COLS + MAP_FRAME_COLS:
        grid_rows, grid_cols = _map_size(below, width)
        panel = map_panel(state, scenario, grid_cols, grid_rows)
        return Part(Group(table.renderable, panel), rows, width)
    return Part(table.renderable, table.rows, width)


def _unlimited_middle(state: FleetState, scenario: Scenario, width: int | None) -> Part:
    """Without a height limit: every pair, and the map at its default size beside the pairs
    (under them below ``NARROW`` columns)."""
    table = pair_table(state, scenario, None)
    panel = map_panel(state, scenario, MAP_COLS, MAP_ROWS)
    if width is not None and width < NARROW:
        return Part(Group(table.renderable, panel), table.rows + MAP_ROWS + MAP_FRAME_ROWS, 0)
    return Part(
        _side_by_side(table.renderable, panel), max(table.rows, MAP_ROWS + MAP_FRAME_ROWS), 0
    )


def render(
    state: FleetState,
    scenario: Scenario,
    *,
    width: int | None = None,
    height: int | None = None,
    keys: KeyMapper | None = None,
    finished: str | None = None,
    waiting: Waiting | None = None,
) -> RenderableType:
    """The whole dashboard for ``state`` in ``width`` columns and ``height`` rows (None: no
    limit): exactly ``height`` lines when the essentials fit. ``keys`` gives the key legend
    and its pending prefix (default: a fresh :class:`KeyMapper`); ``finished``: the banner of
    a run that has ended (the legend then offers only ``q``); ``waiting``: the vehicles started
    by hand that the fleet waits for, shown instead of the pairs and the map."""
    keys = keys if keys is not None else KeyMapper(scenario.vehicle_ids)
    top: list[RenderableType] = [header_line(state, scenario, width)]
    if finished is not None:
        top.append(Text(finished, style="bold reverse", no_wrap=True, overflow="crop"))
    vehicles = vehicle_table(state, width)
    top.append(vehicles.renderable)
    legend = _legend(keys, width, finished is not None)
    title = Rule("events", align="left", style="dim")
    if height is None:
        if waiting is not None:
            middle = waiting_part(waiting, width, None)
        else:
            middle = _unlimited_middle(state, scenario, width)
        lines = event_lines(state.events, width, EVENTS_SHOWN)
        shown = lines or [Text("no events yet", style="dim")]
        return Group(*top, Text(""), middle.renderable, title, *shown, legend)

    free = height - (len(top) - 1) - vehicles.rows - 1  # less the header, banner, table, legend
    all_lines = event_lines(state.events, width, None)
    wanted = max(len(all_lines), 1)
    events_min = 1 + min(wanted, EVENTS_MIN)  # the title and the latest few
    if free < events_min + 1:
        events_rows = max(free, 0)
        middle = Part(Text(""), 0, 0)
    elif waiting is not None:  # the commands first, the events in what they leave
        middle = waiting_part(waiting, width or NARROW, free - events_min)
        events_rows = min(free - middle.rows, wanted + 1)
    else:
        events_rows = min(max(events_min, free // 3), wanted + 1)
        middle = _middle(state, scenario, width or NARROW, free - events_rows)
        events_rows = min(free - middle.rows, wanted + 1)
    lines = event_lines(state.events, width, max(events_rows - 1, 0))
    shown = lines or [Text("no events yet", style="dim")]
    body: list[RenderableType] = [*top]
    if middle.rows:
        body.append(middle.renderable)
    padding = free - middle.rows - events_rows
    body += [Text("") for _ in range(max(padding, 0))]
    if events_rows >= 1:
        body += [title, *shown[: events_rows - 1]] if events_rows > 1 else [shown[-1]]
    return Group(*body, legend)


def render_progress_line(state: FleetState, scenario: Scenario) -> str:
    """One line for headless runs: time, step, minimum distance so far, modes count, telemetry
    rows on disk (``rows N``: every row counted is already written)."""
    if state.min_pair is None or not math.isfinite(state.min_distance):
        low = f"min distance {NONE}"
    else:
        flag = " BELOW d_min" if state.min_distance < scenario.safety.d_min else ""
        i, j = state.min_pair
        low = f"min distance {state.min_distance:.2f} m ({i}-{j}){flag}"
    counts = Counter({mode.value: n for mode, n in state.mode_counts().items()})
    modes = ", ".join(f"{name} {counts[name]}" for name in sorted(counts)) or "no telemetry"
    down = [
        f"{vid}:{ch}"
        for vid in sorted(state.vehicles)
        for ch, failed in (
            ("fast", state.vehicles[vid].fast_failed),
            ("slow", state.vehicles[vid].slow_failed),
        )
        if failed
    ]
    injected = f"  down {' '.join(down)}" if down else ""
    return (
        f"t={state.t:7.2f} s  step {state.step:5d}  {low} (d_min {scenario.safety.d_min:.2f} m)"
        f"  modes: {modes}{injected}  rows {state.recorded}"
    )
