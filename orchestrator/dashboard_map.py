"""The dashboard's map: the formation drawn in characters (north up), with its legend.

Pure: the same state and size give the same text. Distances are metres; a character cell is
taken as twice as tall as wide. The layout that sizes it: :mod:`orchestrator.dashboard`.
"""

from __future__ import annotations

from rich import box
from rich.panel import Panel
from rich.text import Text

from agents.scenario import Scenario
from bus.messages import VehicleMode
from orchestrator.fleet_state import FleetState

__all__ = [
    "MAP_COLS",
    "MAP_FRAME_COLS",
    "MAP_FRAME_ROWS",
    "MAP_ROWS",
    "MODE_STYLE",
    "SLOT",
    "ascii_map",
    "map_legend",
    "map_panel",
]

MODE_STYLE: dict[VehicleMode, str] = {
    VehicleMode.NORMAL: "green",
    VehicleMode.NEIGHBOUR_FAULTY: "yellow",
    VehicleMode.FAULTY: "red",
    VehicleMode.LOST_NEIGHBOUR: "magenta",
    VehicleMode.FAILSAFE: "bold red",
}

MAP_COLS = 40  # the map's size when the room is not limited
MAP_ROWS = 15
MAP_FRAME_COLS = 4  # columns the panel adds around the grid (borders and padding)
MAP_FRAME_ROWS = 3  # rows the panel adds: two borders and the extent line
SLOT = "·"  # a target slot
SHARED = "*"  # two vehicles in one cell
STALE_STYLE = "dim"  # a vehicle whose figures are stale (FleetState.figures_stale)


def _glyph(vid: int) -> str:
    return str(vid)[-1]


def ascii_map(
    state: FleetState, scenario: Scenario, cols: int = MAP_COLS, rows: int = MAP_ROWS
) -> Text:
    """A ``cols`` x ``rows`` character map of the formation (north up): vehicles as their id's
    last digit coloured by mode (dim when its figures are stale: killed, exited, restarting;
    ``*`` where two share a cell), their target slots as ``·``. Scaled uniformly (a character
    is taken as twice as tall as wide) to the bounding box of vehicles and targets plus a
    margin; the last line gives the extent and scale."""
    vehicles: list[tuple[int, float, float, str]] = []
    for vid in sorted(state.vehicles):
        view = state.vehicles[vid]
        pos = view.position
        if pos is not None and view.mode is not None:
            style = STALE_STYLE if state.figures_stale(vid) else MODE_STYLE.get(view.mode, "")
            vehicles.append((vid, pos[0], pos[1], style))
    targets = [scenario.target_position(vid, state.t) for vid in scenario.vehicle_ids]
    xs = [v[1] for v in vehicles] + [p[0] for p in targets]
    ys = [v[2] for v in vehicles] + [p[1] for p in targets]
    span_x = max(xs) - min(xs)
    span_y = max(ys) - min(ys)
    margin = max(2.0, 0.1 * max(span_x, span_y))
    x_lo, x_hi = min(xs) - margin, max(xs) + margin
    y_lo, y_hi = min(ys) - margin, max(ys) + margin
    per_col = max((x_hi - x_lo) / (cols - 1), (y_hi - y_lo) / (2 * (rows - 1)), 1e-6)  # m
    cx, cy = (x_lo + x_hi) / 2, (y_lo + y_hi) / 2
    x0 = cx - (cols - 1) * per_col / 2
    y_top = cy + (rows - 1) * per_col  # a row is 2 * per_col metres

    def cell(x: float, y: float) -> tuple[int, int]:
        c = round((x - x0) / per_col)
        r = round((y_top - y) / (2 * per_col))
        return min(max(r, 0), rows - 1), min(max(c, 0), cols - 1)

    grid: list[list[tuple[str, str]]] = [[(" ", "")] * cols for _ in range(rows)]
    for x, y in targets:
        r, c = cell(x, y)
        grid[r][c] = (SLOT, "dim")
    occupied: set[tuple[int, int]] = set()
    for vid, x, y, style in vehicles:
        r, c = cell(x, y)
        grid[r][c] = (SHARED, "bold red") if (r, c) in occupied else (_glyph(vid), f"bold {style}")
        occupied.add((r, c))

    text = Text(no_wrap=True, overflow="crop")
    for r, line in enumerate(grid):
        for ch, style in line:
            text.append(ch, style=style)
        if r < rows - 1:
            text.append("\n")
    x_min, x_max = x0, x0 + (cols - 1) * per_col
    y_min, y_max = y_top - (rows - 1) * 2 * per_col, y_top
    box_xy = f"x {x_min:.0f}..{x_max:.0f} m  y {y_min:.0f}..{y_max:.0f} m"
    forms = (f"{box_xy}  1 col={per_col:.2f} m", box_xy, f"1 col={per_col:.2f} m")
    extent = next((f for f in forms if len(f) <= cols), "")
    text.append("\n" + extent, style="dim")
    return text


def map_legend(scenario: Scenario, width: int) -> str:
    """What each glyph of the map is, in at most ``width`` characters ("" when even the
    shortest form does not fit)."""
    ids = scenario.vehicle_ids
    digits = f"{_glyph(ids[0])}-{_glyph(ids[-1])}" if len(ids) > 1 else _glyph(ids[0])
    for text in (
        f"{digits} vehicle (colour: mode, dim: stale)  {SLOT} target slot  {SHARED} two in a cell",
        f"{digits} vehicle  {SLOT} target slot  {SHARED} two in a cell",
        f"{digits} vehicle  {SLOT} slot  {SHARED} shared",
        f"{SLOT} slot  {SHARED} shared",
    ):
        if len(text) <= width:
            return text
    return ""


def map_panel(state: FleetState, scenario: Scenario, cols: int, rows: int) -> Panel:
    """The map of ``cols`` x ``rows`` characters in a panel titled ``map`` with the legend on
    its bottom border: ``cols + MAP_FRAME_COLS`` wide, ``rows + MAP_FRAME_ROWS`` tall."""
    legend = map_legend(scenario, cols - 2)
    return Panel(
        ascii_map(state, scenario, cols, rows),
        title="map",
        title_align="left",
        subtitle=Text(legend, style="dim") if legend else None,
        subtitle_align="left",
        box=box.ROUNDED,
        padding=(0, 1),
        expand=False,
    )
