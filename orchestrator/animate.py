"""``fleet animate``: a GIF of the formation flying, one frame every few recorded steps.

Each frame shows every vehicle (world frame, m) with a trail of its last second, coloured by its
reported mode at the edge, and the links of the interaction graph, red while a linked pair is
closer than ``d_min``; the title gives the time and the faults in force
(:func:`orchestrator.run_marks.fault_spans`). :func:`formation_animation` is a pure function of a
:class:`orchestrator.run_result.RunResult` (a matplotlib animation); :func:`write_gif` writes it
with Pillow (a dependency of matplotlib).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.artist import Artist
from matplotlib.figure import Figure

from orchestrator.plot_style import MODE_COLOURS, span_label, vehicle_colour
from orchestrator.run_marks import fault_spans
from orchestrator.run_result import RunResult

__all__ = ["MAX_FRAMES", "formation_animation", "frame_steps", "write_gif"]

MAX_FRAMES = 150
"""Most frames in one animation: a longer run shows every few steps."""

TRAIL_S = 1.0  # s of path drawn behind each vehicle


def frame_steps(result: RunResult, max_frames: int = MAX_FRAMES) -> list[int]:
    """The recorded steps shown, evenly spaced, the last one included."""
    n = result.times.shape[0]
    if n == 0:
        return []
    stride = max(1, math.ceil(n / max_frames))
    steps = list(range(0, n, stride))
    if steps[-1] != n - 1:
        steps.append(n - 1)
    return steps


def formation_animation(
    result: RunResult, fps: int = 10, max_frames: int = MAX_FRAMES
) -> FuncAnimation:
    """The animation of ``result``'s formation (see the module docstring)."""
    pos = result.positions
    finite = pos[np.isfinite(pos).all(axis=-1)]
    if finite.size == 0:  # no vehicle ever reported
        finite = np.zeros((1, 2))
    lo, hi = finite.min(axis=0) - 2.0, finite.max(axis=0) + 2.0
    height = min(max(6.0 * float(hi[1] - lo[1]) / float(hi[0] - lo[0]) + 1.2, 3.5), 9.0)
    fig = Figure(figsize=(7, height), dpi=80)  # a fixed layout: one frame is drawn per step
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.6 / height, top=1 - 0.45 / height)
    ax = fig.add_subplot()
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    index = {vid: n for n, vid in enumerate(result.ids)}
    edges = [(index[i], index[j]) for i, j in result.scenario.edges]
    links = [ax.plot([], [], color="0.6", linewidth=1.0)[0] for _ in edges]
    trails = [
        ax.plot([], [], color=vehicle_colour(n), linewidth=1.5, alpha=0.7)[0]
        for n in range(len(result.ids))
    ]
    dots = [
        ax.plot([], [], marker="o", markersize=11, color=vehicle_colour(n), markeredgewidth=2.5)[0]
        for n in range(len(result.ids))
    ]
    names = [
        ax.annotate(str(vid), (0.0, 0.0), fontsize=8, ha="center", va="center", color="white")
        for vid in result.ids
    ]
    end = float(result.times[-1])
    spans = fault_spans(result.events, end)
    dt = result.scenario.timing.dt
    trail_steps = max(1, round(TRAIL_S / dt))
    title = ax.set_title("")

    def draw(k: int) -> list[Artist]:
        for line, (a, b) in zip(links, edges, strict=True):
            line.set_data([pos[k, a, 0], pos[k, b, 0]], [pos[k, a, 1], pos[k, b, 1]])
            close = float(np.hypot(*(pos[k, a] - pos[k, b]))) < result.d_min
            line.set_color("red" if close else "0.6")
        for n in range(len(result.ids)):
            tail = pos[max(0, k - trail_steps) : k + 1, n]
            trails[n].set_data(tail[:, 0], tail[:, 1])
            dots[n].set_data([pos[k, n, 0]], [pos[k, n, 1]])
            dots[n].set_markeredgecolor(MODE_COLOURS.get(str(result.modes[k, n]), "white"))
            names[n].set_position((float(pos[k, n, 0]), float(pos[k, n, 1])))
        t = float(result.times[k])
        active = [span_label(s) for s in spans if s.start <= t + 1e-9 < s.end]
        faults = f"; faults: {', '.join(active)}" if active else ""
        title.set_text(f"{result.scenario.name}  t = {t:5.1f} s{faults}")
        return [*links, *trails, *dots, *names, title]

    frames = frame_steps(result, max_frames)
    return FuncAnimation(fig, draw, frames=frames, interval=1000 / fps, blit=False)


def write_gif(result: RunResult, path: Path, fps: int = 10, max_frames: int = MAX_FRAMES) -> Path:
    """Write the animation of ``result`` to the GIF ``path`` (its folder created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    animation = formation_animation(result, fps, max_frames)
    animation.save(str(path), writer=PillowWriter(fps=fps))
    return path
