"""Figure-4-style plots of inter-vehicle distances (paper section IV).

One panel per vehicle pair (pairs linked in the interaction graph first, then the others), the
true distance (m) against time (s) for each case in its own colour and line style, the desired
spacing of the pair in the final formation (dashed grey), ``d_min`` (red), the scripted fault
times (dotted) and the formation commands (dash-dotted); constrained layout keeps the labels of
a 15-panel grid apart. matplotlib (Agg backend) is imported lazily: without it the plot
functions print a one-line hint and return False.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agents.scenario import Scenario
from orchestrator.metrics import pair_distances
from orchestrator.run_record import RunRecord

__all__ = ["MAX_PANELS", "pair_order", "plot_distances", "plot_run"]

MAX_PANELS = 16
"""Most panels in one figure; a larger fleet shows its linked pairs first, then the closest."""

_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:cyan")
_STYLES = ("-", "--", "-.", ":")
_HINT = "plot skipped: matplotlib is not installed (pip install -e '.[plot]')"


def pair_order(scenario: Scenario) -> list[tuple[int, int]]:
    """All vehicle pairs ``(i, j)``, ``i < j``: linked pairs first, each group sorted."""
    ids = scenario.vehicle_ids
    links = set(scenario.edges)
    pairs = [(a, b) for n, a in enumerate(ids) for b in ids[n + 1 :]]
    return sorted(pairs, key=lambda p: (p not in links, p))


def _load_pyplot() -> Any | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print(_HINT, file=sys.stderr)
        return None
    return plt


def _grid(n: int) -> tuple[int, int]:
    if n <= 3:
        return n, 1
    if n == 4:
        return 2, 2
    cols = 3 if n <= 9 else 4
    return math.ceil(n / cols), cols


def _panels(cases: Mapping[str, RunRecord], scenario: Scenario) -> list[tuple[int, int]]:
    pairs = pair_order(scenario)
    if len(pairs) <= MAX_PANELS:
        return pairs
    links = set(scenario.edges)
    closest: dict[tuple[int, int], float] = dict.fromkeys(pairs, math.inf)
    for record in cases.values():
        index = {v: n for n, v in enumerate(record.ids)}
        dist = pair_distances(record.positions)
        for i, j in pairs:
            closest[(i, j)] = min(closest[(i, j)], float(dist[:, index[i], index[j]].min()))
    linked = [p for p in pairs if p in links]
    others = sorted((p for p in pairs if p not in links), key=lambda p: (closest[p], p))
    return (linked + others)[:MAX_PANELS]


def plot_distances(cases: Mapping[str, RunRecord], path: Path) -> bool:
    """Plot the pair distances of every case (label -> record, all of the same fleet) into the
    PNG ``path``. Returns False (after a one-line hint) when matplotlib is missing."""
    if not cases:
        raise ValueError("plot_distances needs at least one case")
    plt = _load_pyplot()
    if plt is None:
        return False
    first = next(iter(cases.values()))
    scenario = first.scenario
    d_min = scenario.safety.d_min
    final = scenario.formations[-1]
    links = set(scenario.edges)
    panels = _panels(cases, scenario)
    total_pairs = len(pair_order(scenario))
    fault_times = sorted({ev.at for record in cases.values() for ev in record.scenario.faults})
    command_times = [f.at for f in scenario.formations[1:]]

    rows, cols = _grid(len(panels))
    fig, axes = plt.subplots(
        rows, cols, figsize=(12, 8), dpi=100, sharex=True, squeeze=False, layout="constrained"
    )
    flat = list(axes.flat)
    series = {
        label: ({v: k for k, v in enumerate(r.ids)}, pair_distances(r.positions))
        for label, r in cases.items()
    }
    for n_panel, (ax, (i, j)) in enumerate(zip(flat, panels, strict=False)):
        for n, (label, record) in enumerate(cases.items()):
            index, dist = series[label]
            ax.plot(
                record.times,
                dist[:, index[i], index[j]],
                color=_COLOURS[n % len(_COLOURS)],
                linestyle=_STYLES[n % len(_STYLES)],
                linewidth=1.8,
                label=label,
            )
        a, b = final.offset(i), final.offset(j)
        desired = math.hypot(a[0] - b[0], a[1] - b[1])
        ax.axhline(desired, color="0.45", linestyle="--", linewidth=1.0, label="desired spacing")
        ax.axhline(d_min, color="red", linestyle="-", linewidth=1.2, label="d_min")
        for t in fault_times:
            ax.axvline(t, color="black", linestyle=":", linewidth=1.2, label="scripted fault")
        for t in command_times:
            ax.axvline(t, color="0.6", linestyle="-.", linewidth=1.0, label="formation command")
        if cols == 1:
            kind = "linked" if (i, j) in links else "not linked"
            ax.set_title(f"vehicles {i}-{j} ({kind}): desired {desired:.2f} m", fontsize=11)
        else:
            kind = " (linked)" if (i, j) in links else ""
            ax.set_title(f"{i}-{j}{kind}: desired {desired:.1f} m", fontsize=10)
        if n_panel % cols == 0:
            ax.set_ylabel("distance (m)")
        ax.grid(True, alpha=0.3)
        lo, hi = ax.get_ylim()
        ax.set_ylim(min(lo, d_min - 0.5), max(hi, d_min + 0.5))
    for ax in flat[len(panels) :]:
        ax.set_visible(False)
    for col in range(cols):
        bottom = flat[max(n for n in range(col, len(panels), cols))]
        bottom.xaxis.set_tick_params(labelbottom=True)
        bottom.set_xlabel("time (s)")
    end = max(float(record.times[-1]) for record in cases.values())
    flat[0].set_xlim(0.0, end)

    handles, labels = flat[0].get_legend_handles_labels()
    unique: dict[str, Any] = {}
    for handle, label in zip(handles, labels, strict=True):
        unique.setdefault(label, handle)
    fig.legend(
        list(unique.values()),
        list(unique.keys()),
        loc="outside lower center",
        ncol=min(len(unique), 7),
        frameon=False,
        fontsize=10,
    )
    shown = "" if len(panels) == total_pairs else f" ({len(panels)} of {total_pairs} pairs)"
    fig.suptitle(
        f"{scenario.name}: inter-vehicle distances{shown}, d_min = {d_min:g} m",
        fontsize=13,
        fontweight="bold",
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return True


def plot_run(record: RunRecord, path: Path) -> bool:
    """:func:`plot_distances` of a single run, labelled with its algorithm and fault state."""
    scenario = record.scenario
    label = f"{scenario.algorithm.value}, {'faults' if scenario.faults else 'no faults'}"
    return plot_distances({label: record}, path)
