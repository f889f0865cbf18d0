"""The live dashboard: a pure function from :class:`~orchestrator.fleet_state.FleetState` to a
``rich`` renderable (the caller owns the ``rich.live.Live`` and refreshes it), plus a one-line
progress string for headless runs.

Nothing here reads a clock or does I/O: the same state renders to the same text. Distances are
metres, times seconds on the fleet's shared time axis, solve times milliseconds.
"""

from __future__ import annotations

import math
from collections import Counter

from rich import box
from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from agents.scenario import Scenario
from bus.messages import VehicleMode
from orchestrator.fleet_state import Event, FleetState, PairView, ProcessState, VehicleView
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

MODE_STYLE: dict[VehicleMode, str] = {
    VehicleMode.NORMAL: "green",
    VehicleMode.NEIGHBOUR_FAULTY: "yellow",
    VehicleMode.FAULTY: "red",
    VehicleMode.LOST_NEIGHBOUR: "magenta",
    VehicleMode.FAILSAFE: "bold red",
}

PROCESS_STYLE: dict[ProcessState, str] = {
    ProcessState.STARTING: "yellow",
    ProcessState.RUNNING: "green",
    ProcessState.EXITED: "dim",
    ProcessState.KILLED: "bold red",
    ProcessState.RESTARTING: "yellow",
}

EVENT_STYLE: dict[str, str] = {
    "detect": "yellow",
    "lost": "magenta",
    "failsafe": "bold red",
    "recover": "green",
    "inject": "cyan",
    "process": "blue",
}

EVENTS_SHOWN = 8
MAP_COLS = 40
MAP_ROWS = 15
WARN_MARGIN = 0.5  # m: a linked pair within this of its desired spacing (below) turns yellow
NARROW = 110  # columns: below this the pair table and the map are stacked
COMPACT = 125  # columns: below this the vehicle table drops its QP status and step columns
NONE = "–"


def _fmt_m(value: float | None) -> str:
    return NONE if value is None or not math.isfinite(value) else f"{value:.2f}"


def _ids(values: tuple[int, ...] | list[int]) -> str:
    return ",".join(map(str, values)) if values else NONE


def _distance_style(distance: float, desired: float | None, d_min: float) -> str:
    if distance < d_min:
        return "bold red"
    if desired is not None and distance < desired - WARN_MARGIN:
        return "yellow"
    return "green"


# ---- header -------------------------------------------------------------------------------------


def _header(state: FleetState, scenario: Scenario) -> RenderableType:
    d_min = scenario.safety.d_min
    line = Text()
    line.append(scenario.name, style="bold")
    line.append(f"   algorithm {scenario.algorithm.value}")
    line.append(f"   t = {state.t:6.2f} s   step {state.step}")
    line.append("   min distance ")
    if state.min_pair is None or not math.isfinite(state.min_distance):
        line.append(NONE, style="dim")
    else:
        style = "bold red" if state.min_distance < d_min else "green"
        i, j = state.min_pair
        when = f", t={state.min_t:.2f} s" if state.min_t is not None else ""
        line.append(f"{state.min_distance:.2f} m", style=style)
        line.append(f" ({i}-{j}{when})")
    line.append(f"   d_min {d_min:.2f} m")
    drops = (
        ("old-boot", state.old_boot_dropped),
        ("stale", sum(v.stale_dropped for v in state.vehicles.values())),
        ("unknown", state.unknown_dropped),
    )
    if any(n for _, n in drops):
        line.append("   dropped telemetry: ", style="dim")
        line.append(", ".join(f"{n} {what}" for what, n in drops if n), style="dim")
    return Panel(line, box=box.ROUNDED, padding=(0, 1))


# ---- vehicles -----------------------------------------------------------------------------------


def _channel_cell(failed: bool) -> Text:
    return Text("DOWN", style="bold red") if failed else Text("up", style="green")


def _vehicle_row(view: VehicleView) -> list[RenderableType]:
    process = Text(view.process.value, style=PROCESS_STYLE[view.process])
    msg = view.telemetry
    if msg is None:
        mode: Text = Text("no telemetry", style="dim")
        status: Text = Text(NONE, style="dim")
        vf = lost = age = solve = misses = qp = step = NONE
    else:
        mode = Text(msg.mode.value, style=MODE_STYLE.get(msg.mode, ""))
        if msg.qp_status == "solved":
            status = Text("ok", style="green")
        else:
            status = Text(msg.qp_status, style="red")
        vf = _ids(msg.faulty_neighbours)
        lost = _ids(msg.lost_neighbours)
        age = " ".join(f"{j}:{a}" for j, a in sorted(msg.info_age.items())) or NONE
        solve = f"{_fmt_m(view.solve_median)}/{_fmt_m(view.solve_p99)}"
        misses = str(msg.deadline_misses)
        qp = str(msg.qp_failures)
        step = str(msg.step)
    return [
        str(view.vid),
        process,
        mode,
        _channel_cell(view.fast_failed),
        _channel_cell(view.slow_failed),
        vf,
        lost,
        age,
        solve,
        misses,
        qp,
        status,
        step,
    ]


def _vehicle_table(state: FleetState, compact: bool) -> Table:
    """``compact`` drops the QP status and step columns (narrow terminals)."""
    table = Table(
        box=box.SIMPLE_HEAD, padding=(0, 1), pad_edge=False, show_edge=False, collapse_padding=True
    )
    table.add_column("id", justify="right", no_wrap=True)
    table.add_column("process", no_wrap=True)
    table.add_column("mode", no_wrap=True, min_width=len(VehicleMode.NEIGHBOUR_FAULTY.value))
    table.add_column("fast", no_wrap=True, min_width=4)
    table.add_column("slow", no_wrap=True, min_width=4)
    table.add_column("V_F", min_width=3, overflow="fold")
    table.add_column("lost", min_width=4, overflow="fold")
    table.add_column("info age", min_width=7)
    table.add_column("p50/p99 ms", justify="right", min_width=9)
    table.add_column("misses", justify="right", min_width=4)
    table.add_column("QP fail", justify="right", min_width=4)
    if not compact:
        table.add_column("QP", no_wrap=True, max_width=16, overflow="ellipsis")
        table.add_column("step", justify="right", no_wrap=True)
    for vid in sorted(state.vehicles):
        cells = _vehicle_row(state.vehicles[vid])
        table.add_row(*(cells[:-2] if compact else cells))
    return table


# ---- pairs --------------------------------------------------------------------------------------


def _pair_row(pair: PairView, d_min: float) -> list[RenderableType]:
    if pair.distance is None:
        distance = Text(NONE, style="dim")
    else:
        distance = Text(
            f"{pair.distance:.2f}", style=_distance_style(pair.distance, pair.desired, d_min)
        )
    if math.isfinite(pair.min_distance):
        low = Text(
            f"{pair.min_distance:.2f}", style="bold red" if pair.min_distance < d_min else ""
        )
    else:
        low = Text(NONE, style="dim")
    return [
        pair.key,
        "link" if pair.linked else "",
        distance,
        low,
        _fmt_m(pair.desired),
    ]


def _pair_table(state: FleetState, scenario: Scenario) -> Table:
    table = Table(
        box=box.SIMPLE_HEAD, padding=(0, 1), pad_edge=False, show_edge=False, collapse_padding=True
    )
    table.add_column("pair")
    table.add_column("")
    table.add_column("dist m", justify="right")
    table.add_column("min m", justify="right")
    table.add_column("desired m", justify="right")
    for key in sorted(state.pairs):
        table.add_row(*_pair_row(state.pairs[key], scenario.safety.d_min))
    return table


# ---- map ----------------------------------------------------------------------------------------


def _glyph(vid: int) -> str:
    return str(vid)[-1]


def ascii_map(
    state: FleetState, scenario: Scenario, cols: int = MAP_COLS, rows: int = MAP_ROWS
) -> Text:
    """A ``cols`` x ``rows`` character map of the formation (north up): vehicles as their id's
    last digit coloured by mode (``*`` where two share a cell), their target slots as ``·``.
    Scaled uniformly (a character is taken as twice as tall as wide) to the bounding box of
    vehicles and targets plus a margin; the last line gives the extent and scale."""
    vehicles: list[tuple[int, float, float, str]] = []
    for vid in sorted(state.vehicles):
        view = state.vehicles[vid]
        pos = view.position
        if pos is not None and view.mode is not None:
            vehicles.append((vid, pos[0], pos[1], MODE_STYLE.get(view.mode, "")))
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
        grid[r][c] = ("·", "dim")
    occupied: set[tuple[int, int]] = set()
    for vid, x, y, style in vehicles:
        r, c = cell(x, y)
        grid[r][c] = ("*", "bold red") if (r, c) in occupied else (_glyph(vid), f"bold {style}")
        occupied.add((r, c))

    text = Text(no_wrap=True, overflow="crop")
    for r, line in enumerate(grid):
        for ch, style in line:
            text.append(ch, style=style)
        if r < rows - 1:
            text.append("\n")
    x_min, x_max = x0, x0 + (cols - 1) * per_col
    y_min, y_max = y_top - (rows - 1) * 2 * per_col, y_top
    text.append(
        f"\nx {x_min:.0f}..{x_max:.0f} m  y {y_min:.0f}..{y_max:.0f} m  1 col={per_col:.2f} m",
        style="dim",
    )
    return text


# ---- events and footer --------------------------------------------------------------------------


def _event_line(event: Event) -> Text:
    return Text(event.format(), style=EVENT_STYLE.get(event.kind, ""), no_wrap=True)


def _events(state: FleetState) -> RenderableType:
    shown = list(state.events)[-EVENTS_SHOWN:]
    empty = Text("no events yet", style="dim")
    body: RenderableType = Group(*(_event_line(e) for e in shown)) if shown else empty
    return Panel(body, title="events", title_align="left", box=box.ROUNDED, padding=(0, 1))


# ---- public -------------------------------------------------------------------------------------


def render(
    state: FleetState,
    scenario: Scenario,
    *,
    width: int | None = None,
    footer: str | None = None,
) -> RenderableType:
    """The whole dashboard for ``state``. ``width`` (columns, when known) picks the layout:
    below ``COMPACT`` the vehicle table drops its QP status and step columns, below ``NARROW``
    the pair table and the map are stacked. ``footer`` defaults to the key help
    of a fresh :class:`KeyMapper`; pass ``mapper.footer_text()`` to show a pending prefix."""
    map_panel = Panel(
        ascii_map(state, scenario),
        title="map",
        title_align="left",
        box=box.ROUNDED,
        padding=(0, 1),
        expand=False,
    )
    pairs = _pair_table(state, scenario)
    middle: RenderableType
    if width is not None and width < NARROW:
        middle = Group(pairs, map_panel)
    else:
        grid = Table.grid(padding=(0, 3))
        grid.add_column(vertical="top")
        grid.add_column(vertical="top")
        grid.add_row(pairs, map_panel)
        middle = grid
    help_text = footer if footer is not None else KeyMapper(scenario.vehicle_ids).footer_text()
    return Group(
        _header(state, scenario),
        _vehicle_table(state, compact=width is not None and width < COMPACT),
        Text(""),
        middle,
        _events(state),
        Text(help_text, style="dim"),
    )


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
