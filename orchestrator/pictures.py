"""The pictures of a run folder, ``paths.png`` and ``distances.png``, and of a campaign folder,
``campaign.png``: the thin file side.

:func:`save_run_pictures` is what ``fleet sim``, ``fleet compare`` (per case) and ``fleet live``
call after writing a run's result files; :func:`redraw` is ``fleet plot RUN_DIR`` (from the
folder's files, :func:`orchestrator.run_folder.load_run`). The figures themselves are pure
functions of the run's arrays (:mod:`orchestrator.plot_paths`, :mod:`orchestrator.plot_timeline`);
:func:`write_campaign_picture` is what ``fleet campaign`` calls after ``campaign.json``
(:mod:`orchestrator.plot_campaign`, a pure function of the report). Without matplotlib (the ``plot`` extra) nothing is drawn and a one-line hint goes to stderr.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.scenario import Scenario
from orchestrator.run_folder import load_run, write_run_inputs
from orchestrator.run_record import RunRecord
from orchestrator.run_result import RunResult, result_of_record

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "CAMPAIGN_PICTURE_FILE",
    "DISTANCES_FILE",
    "PATHS_FILE",
    "redraw",
    "save_figure",
    "save_run_pictures",
    "write_campaign_picture",
    "write_pictures",
]

PATHS_FILE = "paths.png"
DISTANCES_FILE = "distances.png"
CAMPAIGN_PICTURE_FILE = "campaign.png"
_HINT = "pictures skipped: matplotlib is not installed (pip install -e '.[plot]')"


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix), creating the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def write_pictures(result: RunResult, out_dir: Path) -> list[Path]:
    """Draw ``paths.png`` and ``distances.png`` of ``result`` into ``out_dir``; the files
    written (none, after a hint on stderr, without matplotlib)."""
    try:
        from orchestrator.plot_paths import paths_figure
        from orchestrator.plot_timeline import distances_figure
    except ImportError:
        print(_HINT, file=sys.stderr)
        return []
    out_dir = Path(out_dir)
    return [
        save_figure(paths_figure(result), out_dir / PATHS_FILE),
        save_figure(distances_figure(result), out_dir / DISTANCES_FILE),
    ]


def write_campaign_picture(report: Mapping[str, Any], out_dir: Path) -> Path | None:
    """Draw ``campaign.png`` of a campaign ``report`` (``campaign.json``'s content) into
    ``out_dir``; its path, or ``None`` after a hint on stderr without matplotlib."""
    try:
        from orchestrator.plot_campaign import campaign_figure
    except ImportError:
        print(_HINT, file=sys.stderr)
        return None
    return save_figure(campaign_figure(report), Path(out_dir) / CAMPAIGN_PICTURE_FILE)


def save_run_pictures(
    record: RunRecord,
    out_dir: Path,
    *,
    scenario: Scenario | None = None,
    summary: Mapping[str, Any] | None = None,
    draw: bool = True,
) -> list[Path]:
    """After a run's result files: write ``scenario.toml`` (``scenario``, default the
    record's) and a simulated run's ``events.jsonl`` (:func:`write_run_inputs`), then the
    pictures unless ``draw`` is false (``--no-pictures``: ``fleet plot`` draws them later);
    ``summary`` is the one written (default: summarised again)."""
    write_run_inputs(record, out_dir, scenario)
    if not draw:
        return []
    return write_pictures(result_of_record(record, summary), out_dir)


def redraw(folder: Path) -> list[Path]:
    """``fleet plot``: draw both pictures of the run folder ``folder`` again from its files."""
    return write_pictures(load_run(folder), folder)
