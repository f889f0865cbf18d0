"""``paths.png``: the x-y paths of every vehicle of one run (world frame, m).

Drawn: each vehicle's path (start ``o``, end ``s``), the slots of each formation where the
formation ends (the reference point ``target.position + target.velocity t`` plus each slot
offset, linked slots joined), the closest approach of every linked pair (a dotted segment
between the two positions, red below ``d_min``, with discs of radius ``d_min / 2`` around the
closest linked pair: they overlap exactly when it is below ``d_min``), where each fault
started and the tubes held around a faulty vehicle (:mod:`orchestrator.plot_tubes`). A pure function of a :class:`orchestrator.run_result.RunResult`; needs matplotlib.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from orchestrator.plot_style import span_label, vehicle_colour
from orchestrator.plot_tubes import held_tubes
from orchestrator.run_marks import fault_spans
from orchestrator.run_result import RunResult

__all__ = ["paths_figure"]

_SLOT_MARKERS = ("D", "^", "v", "P", "*", "h")
_LABEL_AT = 0.35  # where a closest-approach label sits along its segment, from the lower id


def _formation_slots(result: RunResult, ax: Axes) -> None:
    sc = result.scenario
    end = float(result.times[-1])
    for f, formation in enumerate(sc.formations):
        if formation.at > end:
            break
        until = sc.formations[f + 1].at if f + 1 < len(sc.formations) else end
        until = min(until, end)
        ref = sc.target.at(until)
        slots = {vid: (ref[0] + off[0], ref[1] + off[1]) for vid, off in formation.slots}
        for i, j in sc.edges:
            if i in slots and j in slots:
                xs, ys = zip(slots[i], slots[j], strict=True)
                ax.plot(xs, ys, color="0.6", linewidth=0.8, linestyle="--", zorder=1)
        xy = np.array([slots[vid] for vid in result.ids if vid in slots])
        ax.scatter(
            xy[:, 0],
            xy[:, 1],
            marker=_SLOT_MARKERS[f % len(_SLOT_MARKERS)],
            s=55,
            facecolors="none",
            edgecolors="0.3",
            linewidths=1.2,
            zorder=2,
            label=f"formation {f + 1} slots at t = {until:g} s",
            gid=f"slots-{f + 1}",
        )


def _closest_linked(result: RunResult, ax: Axes) -> None:
    linked = [p for p in range(len(result.pairs)) if result.linked[p]]
    if not linked:
        return
    closest_p, closest_d = linked[0], math.inf
    for p in linked:
        series = result.distances[:, p]
        if np.all(np.isnan(series)):
            continue
        k = int(np.nanargmin(series))
        d = float(series[k])
        a, b = (result.index(v) for v in result.pairs[p])
        pa, pb = result.positions[k, a], result.positions[k, b]
        colour = "red" if d < result.d_min else "black"
        (line,) = ax.plot(
            [pa[0], pb[0]],
            [pa[1], pb[1]],
            color=colour,
            linestyle=":",
            linewidth=1.4,
            zorder=4,
            gid=f"closest-{result.pairs[p][0]}-{result.pairs[p][1]}",
        )
        i, j = result.pairs[p]
        line.set_label(f"closest {i}-{j}: {d:.2f} m at {result.times[k]:.1f} s")
        ax.annotate(
            f"{i}-{j}",
            xy=(pa[0] + _LABEL_AT * (pb[0] - pa[0]), pa[1] + _LABEL_AT * (pb[1] - pa[1])),
            fontsize=8,
            color=colour,
            ha="center",
            va="center",
            bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none"},
            zorder=6,
        )
        if d < closest_d:
            closest_p, closest_d = p, d
    series = result.distances[:, closest_p]
    if math.isfinite(closest_d):
        k = int(np.nanargmin(series))
        for n, vid in enumerate(result.pairs[closest_p]):
            centre = result.positions[k, result.index(vid)]
            disc = Circle(
                (float(centre[0]), float(centre[1])),
                result.d_min / 2,
                facecolor="none",
                edgecolor="red" if closest_d < result.d_min else "0.4",
                linestyle="-",
                linewidth=0.9,
                zorder=3,
                label="discs of radius d_min/2 at the closest linked approach" if n == 0 else None,
            )
            ax.add_patch(disc)


def paths_figure(result: RunResult) -> Figure:
    """The x-y picture of ``result`` (see the module docstring)."""
    fig = Figure(figsize=(10, 7.5), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    for n, vid in enumerate(result.ids):
        xy = result.positions[:, n]
        colour = vehicle_colour(n)
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            color=colour,
            linewidth=1.8,
            label=f"vehicle {vid}",
            gid=f"path-{vid}",
        )
        ax.plot(*xy[0], marker="o", color=colour, markersize=6)
        ax.plot(*xy[-1], marker="s", color=colour, markersize=6)
    _formation_slots(result, ax)
    _closest_linked(result, ax)
    held_tubes(result, ax)
    for span in fault_spans(result.events, float(result.times[-1])):
        if span.vehicle not in result.ids:
            continue
        k = int(np.searchsorted(result.times, span.start - 1e-9))
        k = min(k, len(result.times) - 1)
        p = result.positions[k, result.index(span.vehicle)]
        ax.plot(
            p[0],
            p[1],
            marker="X",
            color="black",
            markersize=9,
            linestyle="none",
            zorder=5,
            label=f"fault {span_label(span)} at {span.start:.2f} s",
            gid="fault-start",
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    sc = result.scenario
    faults = "faults" if result.summary.get("faults", bool(sc.faults)) else "no faults"
    ax.set_title(f"{sc.name}: paths ({sc.algorithm.value}, {faults}, {result.mode})", fontsize=12)
    ax.plot([], [], marker="o", color="0.3", linestyle="none", label="start")
    ax.plot([], [], marker="s", color="0.3", linestyle="none", label="end")
    fig.legend(loc="outside right upper", fontsize=9)
    return fig
