"""``distances.png`` of one run: pair distances over time, with its faults, detections and modes.

One panel per vehicle pair (linked pairs first, then the closest others, at most
:data:`orchestrator.plot.MAX_PANELS`): the true distance (m) against time (s), ``d_min`` (red),
the pair's desired spacing in the final formation (dashed grey), the formation commands
(dash-dotted), every fault span shaded from its start to its end
(:func:`orchestrator.run_marks.fault_spans`: fast channel red, slow orange, process grey; live
keyboard faults included), and on a linked pair the detections by one of its two vehicles of a
fault of one of them (``v`` on the curve). A
strip below shows each vehicle's reported mode over time, a mode change being a change of
colour, with every detection marked. Constrained layout keeps a 15-panel grid's labels apart.
A pure function of a :class:`orchestrator.run_result.RunResult`; needs matplotlib.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from orchestrator.plot import MAX_PANELS
from orchestrator.plot_style import MODE_COLOURS, span_colour, span_label
from orchestrator.run_marks import FaultSpan, detections, fault_spans, mode_segments
from orchestrator.run_result import RunResult

__all__ = ["distances_figure", "grid_shape", "panel_pairs"]


def grid_shape(panels: int) -> tuple[int, int]:
    """``(rows, columns)`` of a grid of ``panels`` panels."""
    if panels <= 3:
        return max(panels, 1), 1
    if panels == 4:
        return 2, 2
    cols = 3 if panels <= 9 else 4
    return math.ceil(panels / cols), cols


def panel_pairs(result: RunResult) -> list[int]:
    """Indices on the pair axis of the pairs drawn: linked ones, then the others by their
    closest approach, :data:`~orchestrator.plot.MAX_PANELS` at most."""
    lows = [
        float(np.nanmin(d)) if not np.all(np.isnan(d)) else math.inf for d in result.distances.T
    ]
    order = sorted(range(len(result.pairs)), key=lambda p: (not result.linked[p], lows[p], p))
    linked = [p for p in order if result.linked[p]]
    linked.sort(key=lambda p: result.pairs[p])
    others = [p for p in order if not result.linked[p]]
    return (linked + others)[:MAX_PANELS]


def _desired(result: RunResult, i: int, j: int) -> float:
    final = result.scenario.formations[-1]
    a, b = final.offset(i), final.offset(j)
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _shade(ax: Axes, spans: list[FaultSpan]) -> None:
    for span in spans:
        ax.axvspan(
            span.start,
            span.end,
            color=span_colour(span),
            alpha=0.14,
            linewidth=0,
            label=f"fault {span_label(span)}",
            gid="fault-span",
        )


def _pair_panel(ax: Axes, result: RunResult, p: int, spans: list[FaultSpan]) -> None:
    i, j = result.pairs[p]
    series = result.distances[:, p]
    _shade(ax, spans)
    ax.plot(result.times, series, color="tab:blue", linewidth=1.6, label="distance", gid="distance")
    desired = _desired(result, i, j)
    ax.axhline(desired, color="0.45", linestyle="--", linewidth=1.0, label="desired spacing")
    ax.axhline(result.d_min, color="red", linewidth=1.2, label="d_min")
    for formation in result.scenario.formations[1:]:
        ax.axvline(
            formation.at, color="0.6", linestyle="-.", linewidth=1.0, label="formation command"
        )
    for d in detections(result) if result.linked[p] else ():
        if d.vehicle in (i, j) and d.suspect in (i, j):
            k = min(int(np.searchsorted(result.times, d.t - 1e-9)), len(result.times) - 1)
            ax.plot(
                d.t,
                series[k],
                marker="v",
                color="black",
                markersize=6,
                linestyle="none",
                label="detection",
                gid="detection",
            )
    kind = "linked" if result.linked[p] else "not linked"
    ax.set_title(f"{i}-{j} ({kind}), desired {desired:.1f} m", fontsize=10)
    ax.grid(True, alpha=0.3)
    lo, hi = ax.get_ylim()
    ax.set_ylim(min(lo, result.d_min - 0.5), max(hi, result.d_min + 0.5))


def _mode_strip(ax: Axes, result: RunResult, spans: list[FaultSpan]) -> None:
    _shade(ax, spans)
    rows = {vid: n for n, vid in enumerate(result.ids)}
    for seg in mode_segments(result):
        ax.broken_barh(
            [(seg.start, seg.end - seg.start)],
            (rows[seg.vehicle] - 0.35, 0.7),
            facecolors=MODE_COLOURS.get(seg.mode, "0.85"),
            gid=f"mode-{seg.vehicle}",
        )
    for d in detections(result):
        if d.vehicle in rows:
            ax.plot(d.t, rows[d.vehicle], marker="v", color="black", markersize=6, linestyle="none")
    ax.set_yticks(range(len(result.ids)), [f"vehicle {vid}" for vid in result.ids])
    ax.set_ylim(len(result.ids) - 0.5, -0.5)
    ax.set_xlabel("time (s)")
    ax.set_title("reported mode (v: detection)", fontsize=10)


def distances_figure(result: RunResult) -> Figure:
    """The distance picture of ``result`` (see the module docstring)."""
    panels = panel_pairs(result)
    rows, cols = grid_shape(len(panels))
    strip = 0.25 + 0.12 * len(result.ids)
    height = min(3.0 + 2.1 * rows + 2.2 * strip, 16.0)
    fig = Figure(figsize=(13 if cols > 1 else 11, height), dpi=100, layout="constrained")
    grid = fig.add_gridspec(rows + 1, cols, height_ratios=[1.0] * rows + [strip])
    end = float(result.times[-1]) if result.times.size else 0.0
    spans = [s for s in fault_spans(result.events, end) if s.vehicle in result.ids]
    axes: list[Axes] = []
    for n, p in enumerate(panels):
        ax = fig.add_subplot(grid[n // cols, n % cols], sharex=axes[0] if axes else None)
        _pair_panel(ax, result, p, spans)
        if n % cols == 0:
            ax.set_ylabel("distance (m)")
        ax.tick_params(labelbottom=False)  # the time axis is shared: labelled on the strip
        axes.append(ax)
    strip_ax = fig.add_subplot(grid[rows, :], sharex=axes[0] if axes else None)
    _mode_strip(strip_ax, result, spans)
    strip_ax.set_xlim(0.0, max(end, 1e-9))
    handles: dict[str, Artist] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    seen = {seg.mode for seg in mode_segments(result)}
    for mode, colour in MODE_COLOURS.items():
        if mode in seen:
            handles[f"mode {mode}"] = Patch(facecolor=colour)
    fig.legend(
        list(handles.values()),
        list(handles.keys()),
        loc="outside lower center",
        ncol=min(len(handles), 5),
        fontsize=9,
        frameon=False,
    )
    sc = result.scenario
    total = len(result.pairs)
    shown = "" if len(panels) == total else f" ({len(panels)} of {total} pairs)"
    fig.suptitle(
        f"{sc.name} ({sc.algorithm.value}, {result.mode}): inter-vehicle distances{shown},"
        f" d_min = {result.d_min:g} m",
        fontsize=12,
        fontweight="bold",
    )
    return fig
