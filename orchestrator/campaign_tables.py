"""The terminal tables of ``fleet campaign``, both at most :data:`TABLE_WIDTH` columns wide.

Both are stacked: one row per group and algorithm label, the group named on its first row
(per slow-channel delay for a triangle-style campaign, :func:`render_campaign_table`; per fault
family for a family campaign, :func:`render_family_table`), then a section over all runs. The
caption is the legend (abbreviations, units: m and s). Every figure is the report's own
(``summary``, :mod:`orchestrator.campaign_report`, :mod:`orchestrator.family_report`); the
figures left out are in ``campaign.json`` and, per draw, ``campaign.csv``. Cells wrap rather
than being cut on a console narrower than the table.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from decimal import ROUND_FLOOR, Decimal
from typing import Any

from rich import box
from rich.console import JustifyMethod
from rich.table import Table
from rich.text import Text

from orchestrator.campaign_report import ALGORITHMS
from orchestrator.family_report import FAMILY_CASES

__all__ = [
    "TABLE_WIDTH",
    "fmt_m",
    "rate_cell",
    "render_campaign_table",
    "render_family_table",
]

TABLE_WIDTH = 100
"""Columns either table needs at most: for campaigns of up to 9,999 runs, totals below
100,000, formation errors below 100 m and detection latencies below 10 s."""

SHORT_LABELS = {"algorithm 1": "Alg. 1", "algorithm 2": "Alg. 2"}
"""Algorithm labels as the triangle table shows them."""


def rate_cell(group: Mapping[str, Any], runs: int) -> Text:
    """``"97.5 % (39/40)"``, green when every run was collision-free. The rate is rounded
    down to 0.1 %, so that only a campaign without a failure shows 100.0 %."""
    free = group["collision_free"]
    rate = (1000 * free // runs) / 10 if runs else 0.0
    style = "green" if free == runs else "red"
    return Text(f"{rate:5.1f} % ({free}/{runs})", style=style)


def fmt_m(value: float | None) -> str:
    """A distance (m) rounded down to the mm, ``–`` for none: 3.9996 m shows as 3.999, never
    as the 4.000 of a ``d_min`` it is below."""
    if value is None:
        return "–"
    return str(Decimal(repr(value)).quantize(Decimal("0.001"), rounding=ROUND_FLOOR))


def _err(value: float | None) -> str:
    """A formation error (m) with 2 decimals, ``–`` for none."""
    return "–" if value is None else f"{value:.2f}"


def _s(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def _table(title: str, caption: str, columns: Sequence[tuple[str, JustifyMethod]]) -> Table:
    table = Table(
        title=title,
        caption=caption,
        caption_justify="left",
        box=box.MINIMAL,
        show_edge=False,
        pad_edge=False,
    )
    for name, justify in columns:
        # Text: "[m]" is not markup; fold: a narrower console wraps a word instead of cutting it
        table.add_column(Text(name), justify=justify, overflow="fold")
    return table


def _heading(table: Table, name: str, count: int, noun: str) -> None:
    """A group's first row: its name (bold) and how many runs or draws (``noun``) it holds."""
    table.add_row(Text(name, style="bold"), Text(f"{count} {noun}{'s' if count != 1 else ''}"))


def render_campaign_table(report: Mapping[str, Any]) -> Table:
    """Triangle-style campaign: per delay (steps) and over all runs, per algorithm the
    collision-free rate, worst minimum distance, mean RMS formation error, detection latency,
    false alarms, QP failures and fallback steps."""
    summary = report["summary"]
    missed = {label: summary["all"][label]["detections_missed"] for label in ALGORITHMS}
    table = _table(
        f"{report['scenario']}: {report['run_count']} runs, seed {report['seed']},"
        f" d_min = {report['d_min']:g} m",
        "Alg. 1 / 2: Algorithm 1 / 2, flown on the same draws. collision-free: no pair below"
        " d_min over the whole run. min dist: worst run (m, rounded down). form err: mean over"
        " runs of the RMS formation error (m). detect: mean / max over runs of each run's slowest"
        " detection (s); missed in all runs: "
        + ", ".join(f"{SHORT_LABELS.get(label, label)} {n}" for label, n in missed.items())
        + ". false alarms: total (runs with any). QP fail / fallback: totals (steps).",
        (
            ("delay\n[steps]", "left"),
            ("collision-free", "right"),
            ("min dist\n[m]", "right"),
            ("form err\n[m]", "right"),
            ("detect [s]\nmean / max", "right"),
            ("false\nalarms", "right"),
            ("QP fail /\nfallback", "right"),
        ),
    )

    def section(name: str, group: Mapping[str, Any]) -> None:
        runs = group["runs"]
        _heading(table, name, runs, "run")
        for n, label in enumerate(ALGORITHMS):
            cell = group[label]
            table.add_row(
                f"  {SHORT_LABELS.get(label, label)}",
                rate_cell(cell, runs),
                fmt_m(cell["min_distance_min"]),
                _err(cell["formation_error_rms_mean"]),
                f"{_s(cell['detection_latency_mean'])} / {_s(cell['detection_latency_max'])}",
                f"{cell['false_alarms']} ({cell['runs_with_false_alarms']})",
                f"{cell['qp_failures']} / {cell['fallback_steps']}",
                end_section=n == len(ALGORITHMS) - 1,
            )

    for group in summary["by_delay"]:
        section(f"delay {group['delay_steps']}", group)
    section("all", summary["all"])
    return table


def render_family_table(report: Mapping[str, Any]) -> Table:
    """Family campaign: per family (and over all draws) a heading row, then one row per label
    flown: collision-free rate, worst linked minimum distance, QP failures and fallback steps,
    mean RMS formation error and the final formation error (mean / max)."""
    table = _table(
        f"{report['scenario']}: {report['run_count']} draws, seed {report['seed']},"
        f" d_min = {report['d_min']:g} m; algorithm 1 and paper on the first"
        f" {report['all_algorithms_first']} draws",
        "fault-free: Algorithm 2 on the draw without its faults. collision-free: no linked"
        " pair below d_min over the whole run. min dist: worst linked minimum distance (m, rounded"
        " down)."
        " QP fail / fallback: totals (steps). form err: mean RMS formation error (m). final:"
        " mean / max final formation error (m). False alarms and more: campaign.json,"
        " campaign.csv.",
        (
            ("family,\ncase", "left"),
            ("collision-free", "right"),
            ("min dist\n[m]", "right"),
            ("QP fail /\nfallback", "right"),
            ("form err\n[m]", "right"),
            ("final [m]\nmean / max", "right"),
        ),
    )

    def section(name: str, group: Mapping[str, Any]) -> None:
        _heading(table, name, group["draws"], "draw")
        labels = [label for label in FAMILY_CASES if group[label]["runs"]]
        for n, label in enumerate(labels):
            cell = group[label]
            table.add_row(
                f"  {label}",
                rate_cell(cell, cell["runs"]),
                fmt_m(cell["min_distance_linked_min"]),
                f"{cell['qp_failures']} / {cell['fallback_steps']}",
                _err(cell["formation_error_rms_mean"]),
                f"{_err(cell['formation_error_final_mean'])} /"
                f" {_err(cell['formation_error_final_max'])}",
                end_section=n == len(labels) - 1,
            )

    for group in report["summary"]["by_family"]:
        section(group["family"], group)
    section("all", report["summary"]["all"])
    return table
