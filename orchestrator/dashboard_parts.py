"""The parts of the live dashboard, each built to a given width and row count: the header line,
the vehicle table, the pair table (closest first) and the event lines.

Pure: the same state gives the same text. Distances are metres, times seconds on the fleet's
shared time axis, solve times milliseconds. Every part reports its height, so that
:mod:`orchestrator.dashboard` can lay them out to fit the terminal.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass

from rich import box
from rich.console import RenderableType
from rich.table import Table
from rich.text import Text

from agents.scenario import Scenario
from bus.messages import VehicleMode
from orchestrator.dashboard_map import MODE_STYLE
from orchestrator.fleet_state import Event, FleetState, PairView, ProcessState, VehicleView

__all__ = [
    "NONE",
    "Part",
    "event_lines",
    "header_line",
    "pair_summary",
    "pair_table",
    "sorted_pairs",
    "vehicle_table",
]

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
    "refused": "dim",
}

WARN_MARGIN = 0.5  # m: a linked pair within this of its desired spacing (below) turns yellow
NONE = "–"
STALE = "dim"  # the style of a vehicle row whose figures are stale


@dataclass(frozen=True, slots=True)
class Part:
    """A built part of the dashboard and the room it takes (terminal rows and columns)."""

    renderable: RenderableType
    rows: int
    cols: int


def _simple_table(gap: int) -> Table:
    """A table with a rule under its header, columns ``gap`` (1 or 2) spaces apart."""
    return Table(
        box=box.SIMPLE_HEAD,
        padding=(0, 1, 0, 1) if gap == 2 else (0, 1, 0, 0),
        pad_edge=False,
        show_edge=False,
        collapse_padding=True,
    )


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


def header_line(state: FleetState, scenario: Scenario, width: int | None) -> Text:
    """One line: scenario, algorithm, time, step, minimum distance (its pair and time), d_min,
    dropped telemetry; the longest form that fits ``width`` (the optional parts go first)."""
    d_min = scenario.safety.d_min
    low, low_style, pair, when = NONE, "dim", "", ""
    if state.min_pair is not None and math.isfinite(state.min_distance):
        low_style = "bold red" if state.min_distance < d_min else "green"
        low, pair = f"{state.min_distance:.2f} m", "{}-{}".format(*state.min_pair)
        when = f", t={state.min_t:.2f} s" if state.min_t is not None else ""
    drops = (
        ("old-boot", state.old_boot_dropped),
        ("stale", sum(v.stale_dropped for v in state.vehicles.values())),
        ("unknown", state.unknown_dropped),
    )
    dropped = ", ".join(f"{n} {what}" for what, n in drops if n)
    algorithm = scenario.algorithm.value
    t_step = f"t = {state.t:6.2f} s   step {state.step}"
    t_only = f"t = {state.t:6.2f} s"
    forms = (  # gap, algorithm, time, label of the minimum, with its pair, its time, the drops
        ("   ", f"algorithm {algorithm}", t_step, "min distance ", True, True, True),
        ("   ", f"algorithm {algorithm}", t_step, "min distance ", True, True, False),
        ("  ", algorithm, t_step, "min ", True, True, False),
        ("  ", "", t_step, "min ", True, False, False),
        ("  ", "", t_only, "min ", True, False, False),
        ("  ", "", t_only, "min ", False, False, False),
        (" ", "", f"t = {state.t:.2f} s", "min ", False, False, False),
    )
    line = Text()
    for gap, algo, time, label, with_pair, with_when, with_drops in forms:
        line = Text(no_wrap=True, overflow="crop")
        line.append(scenario.name, style="bold")
        if algo:
            line.append(gap + algo)
        line.append(gap + time + gap + label)
        line.append(low, style=low_style)
        if with_pair and pair:
            line.append(f" ({pair}{when if with_when else ''})")
        line.append(f"{gap}d_min {d_min:.2f} m")
        if with_drops and dropped:
            line.append(f"{gap}dropped telemetry: {dropped}", style="dim")
        if width is None or line.cell_len <= width:
            return line
    return line


# ---- vehicles -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Column:
    header: str
    right: bool = False  # right-justified
    min_width: int = 0


# the columns in the order shown; _OPTIONAL_ORDER: which optional ones go in first
_COLUMNS: tuple[_Column, ...] = (
    _Column("id", right=True),
    _Column("process"),
    _Column("mode", min_width=len(VehicleMode.NEIGHBOUR_FAULTY.value)),
    _Column("fast", min_width=4),
    _Column("slow", min_width=4),
    _Column("V_F"),
    _Column("lost"),
    _Column("info age"),
    _Column("p50/p99 ms", right=True),
    _Column("misses", right=True),
    _Column("QP fail", right=True),
    _Column("QP"),
    _Column("step", right=True),
)
_ESSENTIAL = 7  # id .. lost
_OPTIONAL_ORDER = (7, 8, 11, 9, 10, 12)  # info age, solve times, QP status, misses, fails, step


def _channel_cell(failed: bool) -> Text:
    return Text("DOWN", style="bold red") if failed else Text("up", style="green")


def _vehicle_cells(view: VehicleView, stale: bool) -> list[Text]:
    """The cells of one vehicle row: its telemetry figures blanked (``–``) when ``stale``."""
    process = Text(view.process.value, style=PROCESS_STYLE[view.process])
    msg = view.telemetry
    if msg is None or stale:
        blank = "dim" if msg is None else STALE
        mode = Text("no telemetry" if msg is None else NONE, style=blank)
        rest = [Text(NONE, style=blank) for _ in range(len(_COLUMNS) - 3)]
        return [Text(str(view.vid), style=STALE if stale else ""), process, mode, *rest]
    status = Text("ok", style="green") if msg.qp_status == "solved" else Text(msg.qp_status, "red")
    age = " ".join(f"{j}:{a}" for j, a in sorted(msg.info_age.items())) or NONE
    return [
        Text(str(view.vid)),
        process,
        Text(msg.mode.value, style=MODE_STYLE.get(msg.mode, "")),
        _channel_cell(view.fast_failed),
        _channel_cell(view.slow_failed),
        Text(_ids(msg.faulty_neighbours)),
        Text(_ids(msg.lost_neighbours)),
        Text(age),
        Text(f"{_fmt_m(view.solve_median)}/{_fmt_m(view.solve_p99)}"),
        Text(str(msg.deadline_misses)),
        Text(str(msg.qp_failures)),
        status,
        Text(str(msg.step)),
    ]


def vehicle_table(state: FleetState, width: int | None) -> Part:
    """Every vehicle, one row each (``len(vehicles) + 2`` rows with the header and its rule):
    the essential columns (id to lost) always, then as many of the others as fit ``width``.
    A vehicle whose figures are stale (killed, exited, restarting) is greyed, its figures
    blanked."""
    rows = [
        _vehicle_cells(state.vehicles[vid], state.figures_stale(vid))
        for vid in sorted(state.vehicles)
    ]
    natural = [
        max([len(c.header), c.min_width, *(row[k].cell_len for row in rows)])
        for k, c in enumerate(_COLUMNS)
    ]
    gap = 2
    chosen = list(range(_ESSENTIAL))
    if width is not None and sum(natural[:_ESSENTIAL]) + 2 * (_ESSENTIAL - 1) > width:
        gap = 1
    for k in _OPTIONAL_ORDER:
        wanted = sorted([*chosen, k])
        if width is None or sum(natural[i] for i in wanted) + gap * (len(wanted) - 1) <= width:
            chosen = wanted
    table = _simple_table(gap)
    for k in chosen:
        c = _COLUMNS[k]
        table.add_column(
            c.header, justify="right" if c.right else "left", no_wrap=True, min_width=natural[k]
        )
    for vid, row in zip(sorted(state.vehicles), rows, strict=True):
        style = STALE if state.figures_stale(vid) else ""
        table.add_row(*(row[k] for k in chosen), style=style)
    cols = sum(natural[k] for k in chosen) + gap * (len(chosen) - 1)
    return Part(table, len(rows) + 2, cols)


# ---- pairs --------------------------------------------------------------------------------------


def sorted_pairs(state: FleetState) -> list[PairView]:
    """Every pair, the closest first (pairs without a current distance last, by key)."""
    return sorted(
        state.pairs.values(),
        key=lambda p: (p.distance is None, p.distance or 0.0, p.i, p.j),
    )


def _pair_row(pair: PairView, d_min: float) -> list[Text]:
    if pair.distance is None:
        distance = Text(NONE, style="dim")
    else:
        style = _distance_style(pair.distance, pair.desired, d_min)
        distance = Text(f"{pair.distance:.2f}", style=style)
    if math.isfinite(pair.min_distance):
        low_style = "bold red" if pair.min_distance < d_min else ""
        low = Text(f"{pair.min_distance:.2f}", style=low_style)
    else:
        low = Text(NONE, style="dim")
    return [Text(pair.key), Text("link" if pair.linked else ""), distance, low]


def pair_table(state: FleetState, scenario: Scenario, rows: int | None) -> Part:
    """The pairs, the closest first: at most ``rows`` lines of pairs (None: all), the last one
    ``+N more`` when some are left out; two more lines for the header and its rule."""
    pairs = sorted_pairs(state)
    shown = pairs if rows is None or len(pairs) <= rows else pairs[: max(rows - 1, 0)]
    cells = [[*_pair_row(p, scenario.safety.d_min), Text(_fmt_m(p.desired))] for p in shown]
    if len(shown) < len(pairs):
        more = Text(f"+{len(pairs) - len(shown)} more", style="dim")
        cells.append([more, *(Text("") for _ in range(4))])
    headers = ("pair", "", "dist m", "min m", "desired m")
    natural = [max([len(h), 4, *(row[k].cell_len for row in cells)]) for k, h in enumerate(headers)]
    table = _simple_table(2)
    for k, h in enumerate(headers):
        table.add_column(
            h, justify="right" if k > 1 else "left", no_wrap=True, min_width=natural[k]
        )
    for row in cells:
        table.add_row(*row)
    return Part(table, len(cells) + 2, sum(natural) + 2 * (len(headers) - 1))


def pair_summary(state: FleetState, scenario: Scenario, width: int) -> Text:
    """One line: ``closest:`` and as many pairs (closest first) with their distance as fit
    ``width``, then ``+N more``."""
    pairs = [p for p in sorted_pairs(state) if p.distance is not None]
    line = Text("closest:", style="bold", no_wrap=True, overflow="crop")
    if not pairs:
        line.append(f" {NONE}", style="dim")
        return line
    d_min = scenario.safety.d_min
    cells = [(f"  {p.key} {p.distance:.2f} m", p) for p in pairs if p.distance is not None]
    shown = 0
    used = line.cell_len
    for n, (cell, _) in enumerate(cells):
        left = len(cells) - n - 1
        more = len(f"  +{left} more") if left else 0
        if used + len(cell) + more > width and n > 0:
            break
        used += len(cell)
        shown = n + 1
    for cell, pair in cells[:shown]:
        assert pair.distance is not None
        line.append(cell, style=_distance_style(pair.distance, pair.desired, d_min))
    if shown < len(cells):
        line.append(f"  +{len(cells) - shown} more", style="dim")
    return line


# ---- events -------------------------------------------------------------------------------------


def _wrapped(event: Event, width: int | None) -> list[Text]:
    text = event.format()
    style = EVENT_STYLE.get(event.kind, "")
    if width is None or len(text) <= width:
        return [Text(text, style=style, no_wrap=True)]
    parts = textwrap.wrap(text, width, subsequent_indent="    ", break_on_hyphens=False)
    return [Text(part, style=style, no_wrap=True) for part in parts]


def event_lines(events: Sequence[Event], width: int | None, rows: int | None) -> list[Text]:
    """The latest events in time order (the newest last), in at most ``rows`` lines of
    ``width`` (a long event wraps onto indented lines); None: no limit."""
    ordered = sorted(events, key=lambda e: e.t)  # stable: events of one time keep their order
    out: list[Text] = []
    for event in reversed(ordered):
        lines = _wrapped(event, width)
        if rows is not None and len(out) + len(lines) > rows:
            if not out:  # the latest event, wrapped taller than the room: its first lines
                out = lines[:rows]
            break
        out[:0] = lines
    return out
