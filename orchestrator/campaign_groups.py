"""What ``campaign.png`` shows, from a campaign report: per slow-channel delay and per fault
family, per algorithm label, the runs flown, how many were collision-free and the worst linked
minimum distance (m). A pure function of the report's ``runs`` (no matplotlib), so it agrees
with the report's own aggregates (``summary``) wherever both exist.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from typing import Any

from agents.scenario.family_spec import FAMILIES
from orchestrator.campaign_csv import is_family_report, report_labels, run_labels

__all__ = ["GroupFigures", "Groups", "delay_groups", "family_groups"]


@dataclass(frozen=True, slots=True)
class GroupFigures:
    """One label's runs in one group: ``runs`` flown, ``collision_free`` of them (a run that
    raised counts as not collision-free) and the worst ``min_distance_linked`` (m) over the
    runs that have one (``None`` when none has)."""

    runs: int
    collision_free: int
    min_distance_linked: float | None

    @property
    def rate(self) -> float | None:
        """Collision-free share in [0, 1]; ``None`` for no runs."""
        return self.collision_free / self.runs if self.runs else None


Groups = dict[Any, dict[str, GroupFigures]]
"""Group key (a delay in steps, or a family) -> label -> figures; labels in table order, only
those flown in the group."""


def _groups(report: Mapping[str, Any], key: Callable[[Mapping[str, Any]], Hashable]) -> Groups:
    runs: dict[Any, dict[str, list[Mapping[str, Any]]]] = {}
    for run in report["runs"]:
        group = runs.setdefault(key(run), {})
        for label in run_labels(report, run):
            group.setdefault(label, []).append(run[label])
    out: Groups = {}
    for group_key, by_label in runs.items():
        out[group_key] = {}
        for label in report_labels(report):
            rows = by_label.get(label, [])
            if not rows:
                continue
            linked = [
                r["min_distance_linked"] for r in rows if r.get("min_distance_linked") is not None
            ]
            out[group_key][label] = GroupFigures(
                runs=len(rows),
                collision_free=sum(1 for r in rows if r["collision_free"]),
                min_distance_linked=min(linked) if linked else None,
            )
    return out


def delay_groups(report: Mapping[str, Any]) -> Groups:
    """Per slow-channel delay (steps, ascending)."""
    groups = _groups(report, lambda run: int(run["draw"]["delay_steps"]))
    return {d: groups[d] for d in sorted(groups)}


def family_groups(report: Mapping[str, Any]) -> Groups:
    """Per fault family, in :data:`FAMILIES` order (only those drawn); empty for a
    triangle-style report (it has no families)."""
    if not is_family_report(report):
        return {}
    groups = _groups(report, lambda run: str(run["family"]))
    return {f: groups[f] for f in FAMILIES if f in groups}
