"""Tests for ``campaign.png`` (orchestrator/campaign_groups.py, orchestrator/plot_campaign.py,
``write_campaign_picture`` in orchestrator/pictures.py): what it shows is the report's, its
texts do not overlap, and without matplotlib it is skipped with a hint."""

from __future__ import annotations

import importlib.util
import itertools
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

from orchestrator.campaign_groups import delay_groups, family_groups
from orchestrator.pictures import write_campaign_picture
from tests.orchestrator.campaign_reports import family_report_of, triangle_report

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from matplotlib.text import Text

needs_matplotlib = pytest.mark.skipif(
    importlib.util.find_spec("matplotlib") is None, reason="matplotlib not installed"
)


def test_groups_agree_with_the_reports_own_aggregates() -> None:
    triangle = triangle_report(8)
    by_delay = delay_groups(triangle)
    assert list(by_delay) == [g["delay_steps"] for g in triangle["summary"]["by_delay"]]
    for group in triangle["summary"]["by_delay"]:
        for label in ("algorithm 1", "algorithm 2"):
            shown = by_delay[group["delay_steps"]][label]
            assert (shown.runs, shown.collision_free) == (
                group["runs"],
                group[label]["collision_free"],
            )
            assert shown.min_distance_linked == group[label]["min_distance_min"]
    assert family_groups(triangle) == {}

    families = family_report_of(10, first=4)
    by_family = family_groups(families)
    assert list(by_family) == [g["family"] for g in families["summary"]["by_family"]]
    for group in families["summary"]["by_family"]:
        flown = [label for label in by_family[group["family"]]]
        assert flown == [
            k for k in ("fault-free", "algorithm 1", "paper", "algorithm 2") if group[k]["runs"]
        ]
        for label in flown:
            shown, cell = by_family[group["family"]][label], group[label]
            assert (shown.runs, shown.collision_free) == (cell["runs"], cell["collision_free"])
            assert shown.min_distance_linked == cell["min_distance_linked_min"]
    delays = delay_groups(families)
    assert sum(g["fault-free"].runs for g in delays.values()) == 10
    assert sum(g["paper"].runs for g in delays.values() if "paper" in g) == 4


def _series(fig: Figure, gid: str) -> list[tuple[float, float]]:
    (line,) = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == gid]
    return [(float(x), float(y)) for x, y in line.get_xydata()]


def _texts(fig: Figure) -> list[tuple[str, Text]]:
    """Every visible text but the tick labels of one axis among themselves: ``(owner, text)``."""
    found: list[tuple[str, Text]] = [("title", fig._suptitle)] if fig._suptitle else []
    for n, ax in enumerate(fig.axes):
        found += [(f"axes {n}", t) for t in (ax.title, ax.xaxis.label, ax.yaxis.label)]
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            lo, hi = sorted(axis.get_view_interval())
            ticks = [t.label1 for t in axis.get_major_ticks() if lo <= t.get_loc() <= hi]
            found += [(f"axes {n} {name} ticks", t) for t in ticks if t.get_visible()]
    for legend in fig.legends:
        found += [(f"legend {k}", t) for k, t in enumerate(legend.get_texts())]
    return [(owner, t) for owner, t in found if t.get_text()]


def assert_readable(fig: Figure) -> None:
    """No two texts of different owners overlap, nor leave the figure; rotated tick labels of
    one axis are farther apart (across their slant) than they are high."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    boxes = [(owner, t, t.get_window_extent(renderer)) for owner, t in _texts(fig)]
    page = fig.bbox
    for owner, t, box in boxes:
        assert (
            page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0 and box.y1 <= page.y1
        ), (
            owner,
            t.get_text(),
        )
    clashes = [
        (a, ta.get_text(), b, tb.get_text())
        for (a, ta, box_a), (b, tb, box_b) in itertools.combinations(boxes, 2)
        if a != b and box_a.overlaps(box_b)
    ]
    assert clashes == []
    for ax in fig.axes:
        lo, hi = sorted(ax.xaxis.get_view_interval())
        ticks = [t for t in ax.xaxis.get_major_ticks() if lo <= t.get_loc() <= hi]
        labels = [t.label1 for t in ticks if t.label1.get_visible() and t.label1.get_text()]
        turned = [t for t in labels if t.get_rotation() != 0]
        for left, right in itertools.pairwise(turned):
            gap = abs(right.get_window_extent(renderer).x1 - left.get_window_extent(renderer).x1)
            height = right.get_fontsize() * fig.dpi / 72.0 * 1.2
            assert gap * math.sin(math.radians(right.get_rotation())) > height
        flat = [t.get_window_extent(renderer) for t in labels if t.get_rotation() == 0]
        assert not any(a.overlaps(b) for a, b in itertools.pairwise(flat))


@needs_matplotlib
def test_triangle_picture_shows_rate_and_worst_distance_per_delay() -> None:
    from orchestrator.plot_campaign import campaign_figure

    report = triangle_report(8)
    fig = campaign_figure(report)
    assert len(fig.axes) == 2
    groups = delay_groups(report)
    for label in ("algorithm 1", "algorithm 2"):
        rates = _series(fig, f"rate-delay-{label}")
        distances = _series(fig, f"min-distance-delay-{label}")
        assert [y for _, y in rates] == pytest.approx(
            [100.0 * g[label].rate for g in groups.values()]
        )
        assert [y for _, y in distances] == [g[label].min_distance_linked for g in groups.values()]
        # each at its delay, the labels side by side
        assert [round(x) for x, _ in rates] == list(groups)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["algorithm 1 (8 draws)", "algorithm 2 (8 draws)", "d_min = 4 m"]
    (d_min,) = [ln for ln in fig.axes[1].get_lines() if ln.get_gid() == "d-min"]
    assert list(d_min.get_ydata()) == [4.0, 4.0]
    assert fig.axes[1].get_xlabel().startswith("slow-channel delay (steps)")
    assert fig.axes[0].get_ylabel() == "collision-free (%)"
    assert fig.axes[1].get_ylabel() == "worst linked min distance (m)"
    assert_readable(fig)


@needs_matplotlib
def test_family_picture_adds_the_fault_families() -> None:
    from orchestrator.plot_campaign import campaign_figure

    report = family_report_of(12, first=4)
    fig = campaign_figure(report)
    assert len(fig.axes) == 4
    families = family_groups(report)
    for label in ("fault-free", "algorithm 1", "paper", "algorithm 2"):
        flown = [g[label] for g in families.values() if label in g]
        rates = [y for _, y in _series(fig, f"rate-family-{label}")]
        assert rates[-len(flown) :] == pytest.approx([100.0 * f.rate for f in flown])
        worst = [f.min_distance_linked for f in flown if f.min_distance_linked is not None]
        assert [y for _, y in _series(fig, f"min-distance-family-{label}")][-len(worst) :] == worst
    ticks = [t.get_text() for t in fig.axes[3].get_xticklabels()]
    draws = {f: sum(1 for r in report["runs"] if r["family"] == f) for f in families}
    assert ticks == [f"{f} ({n})" for f, n in draws.items()]
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend[:4] == [
        "fault-free (12 draws)",
        "algorithm 1 (4 draws)",
        "paper (4 draws)",
        "algorithm 2 (12 draws)",
    ]
    assert_readable(fig)


@needs_matplotlib
def test_every_family_fits_below_the_picture() -> None:
    """All nine families, the longest names among them, keep their tick labels apart."""
    from orchestrator.plot_campaign import campaign_figure

    report: dict[str, Any] = family_report_of(60, first=20)
    assert len(family_groups(report)) == 9
    assert_readable(campaign_figure(report))


@needs_matplotlib
def test_the_picture_is_written_as_png(tmp_path: Path) -> None:
    path = write_campaign_picture(triangle_report(3), tmp_path / "c")
    assert path == tmp_path / "c" / "campaign.png"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_without_matplotlib_no_picture_and_a_hint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "orchestrator.plot_campaign", None)
    assert write_campaign_picture(triangle_report(2), tmp_path) is None
    assert not (tmp_path / "campaign.png").exists()
    assert "matplotlib is not installed" in capsys.readouterr().err
