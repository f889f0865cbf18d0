"""``campaign.csv``: one row per draw and algorithm of a campaign report, both kinds.

A row holds the draw's parameters flattened to scalars (:data:`TRIANGLE_DRAW_COLUMNS` for a
triangle-style campaign, :data:`FAMILY_DRAW_COLUMNS` for a family campaign: counts, extremes and
a one-cell fault script instead of the lists of ``campaign.json``) and the algorithm's figures
(:data:`FIGURE_COLUMNS`, :func:`orchestrator.campaign_metrics.run_metrics`). Built from the
report's ``runs`` alone, so it follows ``campaign.json`` exactly. Units: m, s, degrees, steps;
every column is described in ``docs/orchestrator.md`` ("Campaign files").
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from orchestrator.campaign_report import ALGORITHMS
from orchestrator.family_report import FAMILY_CASES

__all__ = [
    "CSV_FILE",
    "FAMILY_DRAW_COLUMNS",
    "FIGURE_COLUMNS",
    "TRIANGLE_DRAW_COLUMNS",
    "campaign_csv",
    "campaign_rows",
    "csv_columns",
    "is_family_report",
    "report_labels",
    "run_labels",
    "write_campaign_csv",
]

CSV_FILE = "campaign.csv"

_FAULT_COLUMNS = ("fault_events", "faulty_vehicles", "first_fault_at", "faults")

TRIANGLE_DRAW_COLUMNS = (
    "seed",
    "delay_steps",
    "fast_loss",
    "slow_loss",
    *_FAULT_COLUMNS,
    "formation_scale",
    "formation_rotation_deg",
    "command_time",
)
"""A triangle-style draw (:class:`orchestrator.campaign_draws.Draw`), flattened."""

FAMILY_DRAW_COLUMNS = (
    "family",
    "seed",
    "vehicles",
    "topology",
    "links",
    "spacing",
    "heading_deg",
    "speed",
    "course_deg",
    "margin",
    "delay_steps",
    "fast_loss",
    "slow_loss",
    "commands",
    "first_command_at",
    "min_scale",
    "max_scale",
    "max_abs_rotation_deg",
    "swaps",
    "max_stretch",
    *_FAULT_COLUMNS,
)
"""A family draw (:class:`orchestrator.families.FamilyDraw`), flattened."""

FIGURE_COLUMNS = (
    "collision_free",
    "min_distance_linked",
    "min_distance",
    "steps_below_d_min_linked",
    "steps_below_d_min",
    "qp_failures",
    "fallback_steps",
    "retreat_steps",
    "formation_error_rms",
    "formation_error_final",
    "detection_latency_max",
    "detections_missed",
    "false_alarms",
    "error",
)
"""One algorithm's figures of one draw; empty where the run has none (an ``error`` run)."""


def is_family_report(report: Mapping[str, Any]) -> bool:
    """Whether ``report`` is a family campaign's (its ``[campaign]`` table has ``families``)."""
    return "families" in report["campaign"]


def report_labels(report: Mapping[str, Any]) -> tuple[str, ...]:
    """Every algorithm label of the campaign, in table order (:data:`FAMILY_CASES`,
    :data:`ALGORITHMS`; ``campaign.json`` keeps its keys sorted)."""
    named = report["cases"] if is_family_report(report) else report["algorithms"]
    order = FAMILY_CASES if is_family_report(report) else ALGORITHMS
    return (*(label for label in order if label in named), *sorted(set(named) - set(order)))


def run_labels(report: Mapping[str, Any], run: Mapping[str, Any]) -> tuple[str, ...]:
    """The labels ``run`` flew, in table order (a family draw lists its own)."""
    return tuple(run["algorithms"]) if is_family_report(report) else report_labels(report)


def csv_columns(report: Mapping[str, Any]) -> tuple[str, ...]:
    """The header of ``report``'s ``campaign.csv``."""
    draw = FAMILY_DRAW_COLUMNS if is_family_report(report) else TRIANGLE_DRAW_COLUMNS
    return ("index", "algorithm", *draw, *FIGURE_COLUMNS)


def _event(fault: Mapping[str, Any]) -> str:
    """``"2 fail fast at 1.25"``: a triangle draw's ``{vehicle, at}`` is a fast-channel
    failure; a family draw's entry names its action (and channel, for fail and restore)."""
    action = fault.get("action", "fail")
    channel = fault.get("channel", "fast" if "action" not in fault else None)
    what = action if channel is None else f"{action} {channel}"
    return f"{fault['vehicle']} {what} at {fault['at']}"


def _faults(faults: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The fault columns: event count, distinct vehicles (space-separated ids), the first
    event's time (s) and the script in time order (:func:`_event`, ``"; "`` between)."""
    events = sorted(faults, key=lambda f: (f["at"], f["vehicle"]))
    return {
        "fault_events": len(events),
        "faulty_vehicles": " ".join(str(v) for v in sorted({f["vehicle"] for f in events})),
        "first_fault_at": events[0]["at"] if events else None,
        "faults": "; ".join(_event(f) for f in events),
    }


_TRIANGLE_COPIED = tuple(c for c in TRIANGLE_DRAW_COLUMNS if c not in _FAULT_COLUMNS)
_FAMILY_COPIED = (
    "seed",
    "vehicles",
    "topology",
    "spacing",
    "heading_deg",
    "speed",
    "course_deg",
    "margin",
    "delay_steps",
    "fast_loss",
    "slow_loss",
)


def _triangle_draw(draw: Mapping[str, Any]) -> dict[str, Any]:
    return {**{key: draw[key] for key in _TRIANGLE_COPIED}, **_faults(draw["faults"])}


def _family_draw(run: Mapping[str, Any]) -> dict[str, Any]:
    draw = run["draw"]
    commands = draw["commands"]
    scales = [c["scale"] for c in commands]
    return {
        "family": run["family"],
        **{key: draw[key] for key in _FAMILY_COPIED},
        "links": len(draw["edges"]),
        "commands": len(commands),
        "first_command_at": commands[0]["at"] if commands else None,
        "min_scale": min(scales, default=None),
        "max_scale": max(scales, default=None),
        "max_abs_rotation_deg": max((abs(c["rotation_deg"]) for c in commands), default=None),
        "swaps": sum(1 for c in commands if c["swap"] is not None),
        "max_stretch": max((c["stretch"] for c in commands), default=None),
        **_faults(draw["faults"]),
    }


def campaign_rows(report: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The rows of ``campaign.csv`` as dicts keyed by :func:`csv_columns` (``None`` for an
    empty cell), by draw index and then label in table order."""
    family = is_family_report(report)
    rows = []
    for run in report["runs"]:
        drawn = _family_draw(run) if family else _triangle_draw(run["draw"])
        for label in run_labels(report, run):
            figures = run[label]
            rows.append(
                {
                    "index": run["index"],
                    "algorithm": label,
                    **drawn,
                    **{key: figures.get(key) for key in FIGURE_COLUMNS},
                }
            )
    return rows


def campaign_csv(report: Mapping[str, Any]) -> str:
    """The text of ``campaign.csv`` (``\\n`` line ends; floats as in ``campaign.json``)."""
    columns = csv_columns(report)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in campaign_rows(report):
        writer.writerow(["" if row[key] is None else row[key] for key in columns])
    return buffer.getvalue()


def write_campaign_csv(out_dir: Path, report: Mapping[str, Any]) -> Path:
    """Write ``campaign.csv`` into ``out_dir``; returns its path."""
    path = Path(out_dir) / CSV_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(campaign_csv(report), encoding="utf-8")
    return path
