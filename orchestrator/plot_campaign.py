"""``campaign.png``: a campaign's collision-free rate and worst linked minimum distance against
the slow-channel delay and, for a family campaign, against the fault family.

One column per axis (delay in steps; family), two rows: the collision-free rate (%) and the
worst linked minimum distance (m, ``d_min`` as a red line), one marker per group and algorithm
label side by side (the rate on a stem from 0). Each tick names its group's draw count, the
legend the labels and how many draws each flew. A pure function of a campaign report (``campaign.json``'s
content, :mod:`orchestrator.campaign_groups`); needs matplotlib.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.gridspec import GridSpec

from orchestrator.campaign_csv import is_family_report, report_labels, run_labels
from orchestrator.campaign_groups import Groups, delay_groups, family_groups
from orchestrator.plot_style import case_colour, case_marker

__all__ = ["campaign_figure"]

_GROUP_SPAN = 0.7  # of the distance between two groups, shared by a group's markers


def _offsets(count: int) -> list[float]:
    """Position of each of ``count`` markers of a group, relative to the group's."""
    width = _GROUP_SPAN / max(count, 1)
    return [(n - (count - 1) / 2) * width for n in range(count)]


def _draws(report: Mapping[str, Any], groups: Groups, attr: str) -> list[int]:
    """Draws per group (a draw counts once whatever it flew)."""
    counts = dict.fromkeys(groups, 0)
    for run in report["runs"]:
        counts[int(run["draw"]["delay_steps"]) if attr == "delay" else run["family"]] += 1
    return list(counts.values())


def _rate_panel(
    ax: Axes, groups: Groups, xs: Sequence[float], labels: Sequence[str], attr: str
) -> None:
    """Collision-free rate (%) per group and label: a stem from 0 to a marker (a rate of 0
    still shows its marker)."""
    for label, dx in zip(labels, _offsets(len(labels)), strict=True):
        shown = [
            (x + dx, 100.0 * rate)
            for x, figures in zip(xs, groups.values(), strict=True)
            if label in figures and (rate := figures[label].rate) is not None
        ]
        colour = case_colour(label)
        ax.vlines(
            [x for x, _ in shown],
            0.0,
            [r for _, r in shown],
            color=colour,
            linewidth=1.5,
            alpha=0.6,
        )
        ax.plot(
            [x for x, _ in shown],
            [r for _, r in shown],
            linestyle="none",
            marker=case_marker(label),
            markersize=6,
            color=colour,
            label=label,
            gid=f"rate-{attr}-{label}",
            clip_on=False,
        )
    ax.set_ylim(0.0, 105.0)
    ax.set_yticks([0, 25, 50, 75, 100])
    ax.grid(True, axis="y", alpha=0.3)


def _distance_panel(
    ax: Axes, groups: Groups, xs: Sequence[float], labels: Sequence[str], attr: str, d_min: float
) -> None:
    lowest = d_min
    for label, dx in zip(labels, _offsets(len(labels)), strict=True):
        shown = [
            (x + dx, distance)
            for x, figures in zip(xs, groups.values(), strict=True)
            if label in figures and (distance := figures[label].min_distance_linked) is not None
        ]
        lowest = min([lowest, *(d for _, d in shown)])
        ax.plot(
            [x for x, _ in shown],
            [d for _, d in shown],
            linestyle="none",
            marker=case_marker(label),
            markersize=6,
            color=case_colour(label),
            label=label,
            gid=f"min-distance-{attr}-{label}",
        )
    ax.axhline(d_min, color="red", linewidth=1.2, label="d_min", gid="d-min")
    ax.set_ylim(0.0 if lowest < 0.5 * d_min else math.floor(lowest - 0.5), None)
    ax.grid(True, axis="y", alpha=0.3)


def _legend_entry(report: Mapping[str, Any], label: str) -> str:
    flown = sum(1 for run in report["runs"] if label in run_labels(report, run))
    return f"{label} ({flown} draws)"


def _column(
    fig: Figure, grid: GridSpec, c: int, report: Mapping[str, Any], attr: str, labels: Sequence[str]
) -> None:
    """Column ``c``: rate above, worst distance below, against ``attr`` (delay or family)."""
    groups = delay_groups(report) if attr == "delay" else family_groups(report)
    # delays at their value (a delay no draw had leaves a gap), families side by side
    xs = [float(g) for g in groups] if attr == "delay" else [float(n) for n in range(len(groups))]
    top = fig.add_subplot(grid[0, c])
    bottom = fig.add_subplot(grid[1, c], sharex=top)
    _rate_panel(top, groups, xs, labels, attr)
    _distance_panel(bottom, groups, xs, labels, attr, float(report["d_min"]))
    draws = _draws(report, groups, attr)
    top.tick_params(labelbottom=False)
    if attr == "delay":
        bottom.set_xticks(xs, [f"{g}\n({n})" for g, n in zip(groups, draws, strict=True)])
        bottom.set_xlabel("slow-channel delay (steps), draws in brackets")
    else:
        names = [f"{g} ({n})" for g, n in zip(groups, draws, strict=True)]
        bottom.set_xticks(xs, names, rotation=30, ha="right", rotation_mode="anchor")
        bottom.set_xlabel("fault family, draws in brackets")
    if xs:
        bottom.set_xlim(min(xs) - 0.6, max(xs) + 0.6)
    if c == 0:
        top.set_ylabel("collision-free (%)")
        bottom.set_ylabel("worst linked min distance (m)")


def campaign_figure(report: Mapping[str, Any]) -> Figure:
    """The campaign picture of ``report`` (see the module docstring)."""
    flown = [label for run in report["runs"] for label in run_labels(report, run)]
    labels = [label for label in report_labels(report) if label in flown]
    attrs = ["delay", "family"] if is_family_report(report) else ["delay"]
    fig = Figure(figsize=(13.0 if len(attrs) > 1 else 9.0, 7.5), dpi=100, layout="constrained")
    grid = fig.add_gridspec(2, len(attrs), width_ratios=[1.0, 1.4][: len(attrs)])
    for c, attr in enumerate(attrs):
        _column(fig, grid, c, report, attr, labels)
    handles, _ = fig.axes[1].get_legend_handles_labels()  # the labels' markers, then d_min
    entries = [_legend_entry(report, label) for label in labels]
    entries.append(f"d_min = {float(report['d_min']):g} m")
    fig.legend(handles, entries, loc="outside lower center", ncol=len(entries))
    fig.suptitle(
        f"{report['scenario']}: {report['run_count']} draws, seed {report['seed']}:"
        " collision-free rate and worst linked minimum distance"
    )
    return fig
