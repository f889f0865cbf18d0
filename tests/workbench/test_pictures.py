"""The run pictures (plot_paths.py, plot_timeline.py, animate.py): figures of arrays."""

from __future__ import annotations

import dataclasses
import importlib.util
import itertools
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from matplotlib.transforms import Bbox

from agents.scenario import Scenario, load_scenario
from orchestrator.run_result import RunResult, TelemetryFields, result_of_rows

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("matplotlib") is None, reason="matplotlib not installed"
)

ROOT = Path(__file__).resolve().parents[2]
HEXAGON = ROOT / "scenarios" / "hexagon_recovery.toml"
PAPER = ROOT / "scenarios" / "paper_triangle.toml"


def synthetic(scenario: Scenario, events: list[dict[str, object]]) -> RunResult:
    """Every vehicle flying its first slot's offset along the reference, 5 s; vehicle ids[0]
    reports mode "faulty" from 1 s, everyone "normal" before; no plant is simulated."""
    sc = dataclasses.replace(scenario, timing=dataclasses.replace(scenario.timing, duration=5.0))
    times = np.arange(sc.steps + 1) * sc.timing.dt
    slots = sc.formations[0].as_dict()
    positions = np.array(
        [[[t + slots[v][0], slots[v][1]] for v in sc.vehicle_ids] for t in times], dtype=float
    )
    rows = [
        TelemetryFields(k, v, [*positions[k, n], 1.0, 0.0], [0.0, 0.0],
                        "faulty" if n == 0 and times[k] >= 1.0 else "normal", "P1", (), (), {})
        for k in range(sc.steps) for n, v in enumerate(sc.vehicle_ids)
    ]  # fmt: skip
    detections = [{"vehicle": sc.vehicle_ids[0], "suspect": sc.vehicle_ids[0], "detected_at": 1.2}]
    summary = {"detections": detections, "min_distance": 5.0, "faults": True}
    return result_of_rows(sc, "sim", sc.vehicle_ids, times, positions, rows, summary, events)


EVENTS: list[dict[str, object]] = [
    {"t": 1.0, "kind": "fail_fast", "vehicle": 1},
    {"t": 3.0, "kind": "restore_fast", "vehicle": 1},
    {"t": 2.0, "kind": "kill", "vehicle": 2, "source": "key"},
]


def test_paths_has_one_line_per_vehicle_and_every_formation() -> None:
    from orchestrator.plot_paths import paths_figure

    result = synthetic(load_scenario(HEXAGON), EVENTS)
    fig = paths_figure(result)
    (ax,) = fig.axes
    paths = [line for line in ax.get_lines() if (line.get_gid() or "").startswith("path-")]
    assert sorted(line.get_gid() for line in paths) == [f"path-{v}" for v in result.ids]
    np.testing.assert_array_equal(paths[0].get_xydata(), result.positions[:, 0])
    slots = [c for c in ax.collections if (c.get_gid() or "").startswith("slots-")]
    assert len(slots) == len(result.scenario.formations) == 2
    closest = [line for line in ax.get_lines() if (line.get_gid() or "").startswith("closest-")]
    assert len(closest) == int(result.linked.sum())
    starts = [line for line in ax.get_lines() if line.get_gid() == "fault-start"]
    assert len(starts) == 2  # the channel fault and the kill


def test_distances_shades_every_fault_on_every_panel() -> None:
    from orchestrator.plot_timeline import distances_figure

    result = synthetic(load_scenario(PAPER), EVENTS)
    fig = distances_figure(result)
    panels, strip = fig.axes[:-1], fig.axes[-1]
    assert len(panels) == 3
    for ax in [*panels, strip]:
        spans = [p for p in ax.patches if p.get_gid() == "fault-span"]
        assert len(spans) == 2  # fail 1-3 s, and the kill of 2 from 2 s to the end
    for ax in panels:
        assert [line.get_gid() for line in ax.get_lines()].count("distance") == 1
    # vehicle 1's own detection is marked on its two linked pairs, not on 2-3
    marks = {
        ax.get_title().split()[0]: [ln for ln in ax.get_lines() if ln.get_gid() == "detection"]
        for ax in panels
    }
    assert {pair: len(found) for pair, found in marks.items()} == {"1-2": 1, "1-3": 1, "2-3": 0}
    modes = {c.get_gid() for c in strip.collections}
    assert modes == {f"mode-{v}" for v in result.ids}
    # vehicle 1: normal then faulty, two segments; the others one each
    assert sum(1 for c in strip.collections if c.get_gid() == "mode-1") == 2


def _text_boxes(fig: Figure) -> list[tuple[int, Bbox]]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    boxes = []
    for n, ax in enumerate(fig.axes):
        texts = [ax.title, ax.xaxis.label, ax.yaxis.label]
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            ticks = [t for t in axis.get_major_ticks() if lo <= t.get_loc() <= hi]
            texts += [t.label1 for t in ticks if t.label1.get_visible()]
        boxes += [(n, t.get_window_extent(renderer)) for t in texts if t.get_text()]
    return boxes


def test_fifteen_panels_keep_their_labels_apart() -> None:
    """Six vehicles, 15 pairs: no title, axis label or tick label of one panel overlaps a text
    of another panel."""
    from orchestrator.plot_timeline import distances_figure

    result = synthetic(load_scenario(HEXAGON), EVENTS)
    fig = distances_figure(result)
    assert len(fig.axes) == 16  # 15 pair panels and the mode strip
    boxes = _text_boxes(fig)
    assert len(boxes) > 15 * 3
    clashes = [
        (a, b)
        for (a, box_a), (b, box_b) in itertools.combinations(boxes, 2)
        if a != b and box_a.overlaps(box_b)
    ]
    assert clashes == []


def test_animation_frames_and_gif(tmp_path: Path) -> None:
    from orchestrator.animate import frame_steps, write_gif

    result = synthetic(load_scenario(PAPER), EVENTS)
    steps = frame_steps(result, max_frames=20)
    assert steps[0] == 0 and steps[-1] == len(result.times) - 1 and len(steps) <= 21
    gif = write_gif(result, tmp_path / "f.gif", fps=20, max_frames=6)
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    from PIL import Image

    with Image.open(gif) as image:
        assert image.n_frames == len(frame_steps(result, max_frames=6))
