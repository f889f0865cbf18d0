"""The tubes a vehicle held around a faulty neighbour, for ``paths.png``: at a few instants of
each fault, the 19f tube (eq. 19f; Algorithm 2) or the paper's constant tube (eqs. 16-17; the
paper variant) of the plan age the first detecting neighbour used, drawn as boxes 0.5, 1.0 and
1.5 s ahead. Runs do not record plans, so each box is centred on where the faulty vehicle
really flew at that time (within its tube, when it obeyed 19f), not on its plan.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Rectangle

from agents.dynamics import discretize
from agents.scenario import Algorithm
from agents.tube import Tube, paper_half_widths
from orchestrator.plot_style import vehicle_colour
from orchestrator.run_marks import fault_spans
from orchestrator.run_result import RunResult

__all__ = ["AHEAD_S", "INSTANTS", "held_tubes", "tube_boxes"]

AHEAD_S = (0.5, 1.0, 1.5)  # s ahead of each instant where a box is drawn
INSTANTS = 3  # instants per fault at which the tube is drawn


def tube_boxes(result: RunResult) -> list[tuple[int, int, float, float, float, float, float]]:
    """``(holder, faulty, t, cx, cy, hx, hy)`` of every box to draw (m, world frame): for each
    vehicle ``f`` of a fault of the run that some neighbour held faulty, at ``INSTANTS`` steps spread over the first
    stretch it did, the tube of the age that neighbour used, ``AHEAD_S`` ahead."""
    sc = result.scenario
    if sc.algorithm is Algorithm.NAIVE or not result.times.size:
        return []
    v = sc.vehicle
    model = discretize(v.damping, sc.timing.dt, v.u_max, v.v_max)
    mu = np.full(2, sc.reconfiguration.mu)
    tube = Tube(model, sc.timing.horizon, mu)
    horizon = sc.timing.horizon
    ahead = [round(s / sc.timing.dt) for s in AHEAD_S if s / sc.timing.dt <= horizon]
    end = float(result.times[-1])
    subjects = {span.vehicle for span in fault_spans(result.events, end)}
    boxes = []
    for f_n, f in enumerate(result.ids):
        if f not in subjects:  # a faulty vehicle also holds its neighbours faulty: not drawn
            continue
        held = result.faulty[:, :, f_n]  # (T, N): i holds f faulty
        steps = np.flatnonzero(held.any(axis=1))
        if steps.size == 0:
            continue
        first = steps[: int(np.argmax(np.diff(steps, append=steps[-1] + 2) > 1)) + 1]
        holder_n = int(np.flatnonzero(held[first[0]])[0])
        last = min(int(first[-1]), result.times.size - 1 - max(ahead, default=0))
        if last < first[0]:
            continue
        picks = np.unique(np.linspace(first[0], last, INSTANTS).round().astype(int))
        for k in picks:
            age = result.info_ages[k, holder_n, f_n]
            if not np.isfinite(age):
                continue
            a = int(age)
            widths = (
                paper_half_widths(model, a, horizon, mu)
                if sc.algorithm is Algorithm.PAPER
                else tube.over_horizon(a)
            )
            for tau in ahead:
                if k + tau >= result.times.size:
                    break
                cx, cy = result.positions[k + tau, f_n]
                hx, hy = widths[tau - 1]
                boxes.append((result.ids[holder_n], f, float(result.times[k]), cx, cy, hx, hy))
    return boxes


def held_tubes(result: RunResult, ax: Axes) -> None:
    """Draw :func:`tube_boxes` of ``result`` on ``ax`` (one legend entry per faulty vehicle)."""
    labelled: set[int] = set()
    for holder, f, t, cx, cy, hx, hy in tube_boxes(result):
        colour = vehicle_colour(result.index(f))
        label = None
        if f not in labelled:
            labelled.add(f)
            label = f"tube vehicle {holder} held for vehicle {f}, +{'/'.join(map(str, AHEAD_S))} s"
        ax.add_patch(
            Rectangle(
                (cx - hx, cy - hy),
                2 * hx,
                2 * hy,
                facecolor=colour,
                edgecolor=colour,
                alpha=0.18,
                linewidth=0.8,
                zorder=2,
                label=label,
                gid=f"tube-{holder}-{f}-{t:.2f}",
            )
        )
