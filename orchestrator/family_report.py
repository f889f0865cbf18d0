"""The family campaign's report: per family and algorithm aggregates and ``campaign.json`` (its
terminal table: :mod:`orchestrator.campaign_tables`; per draw: :mod:`orchestrator.campaign_csv`).

Each run (:func:`orchestrator.campaign_runs.run_family_draw`) holds ``index``, ``family``,
``draw``, ``algorithms`` (the labels flown, in :data:`FAMILY_CASES` order) and one figures dict
per label (:func:`orchestrator.campaign_metrics.run_metrics`, or ``{collision_free: False,
error}``).
Distances and formation errors in m. Deterministic (no wall-clock figure).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from agents.scenario import Algorithm, Scenario
from agents.scenario.family_spec import FAMILIES
from orchestrator.campaign_draws import campaign_of
from orchestrator.campaign_metrics import num
from orchestrator.campaign_report import mean

__all__ = [
    "ALWAYS_FLOWN",
    "FAMILY_CASES",
    "family_aggregate",
    "family_labels",
    "family_report",
]

FAMILY_CASES: dict[str, tuple[Algorithm, bool]] = {
    "fault-free": (Algorithm.RECONFIGURABLE, False),  # the draw without its fault script
    "algorithm 1": (Algorithm.NAIVE, True),
    "paper": (Algorithm.PAPER, True),
    "algorithm 2": (Algorithm.RECONFIGURABLE, True),
}
"""Label -> (algorithm, with the draw's faults), in table order."""

ALWAYS_FLOWN = ("fault-free", "algorithm 2")
"""Labels flown on every draw; the others only on the first ``all_algorithms_first`` draws."""


def family_labels(index: int, all_algorithms_first: int) -> tuple[str, ...]:
    """The labels draw ``index`` flies, in table order."""
    every = index < all_algorithms_first
    return tuple(label for label in FAMILY_CASES if every or label in ALWAYS_FLOWN)


def _cell(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    ok = [row for row in rows if "error" not in row]
    free = sum(1 for row in rows if row["collision_free"])
    linked = [row["min_distance_linked"] for row in ok if row["min_distance_linked"] is not None]
    finals = [
        row["formation_error_final"] for row in ok if row["formation_error_final"] is not None
    ]
    return {
        "runs": len(rows),
        "collision_free": free,
        "collision_free_rate": num(free / len(rows)) if rows else None,
        "errors": len(rows) - len(ok),
        "min_distance_linked_min": num(min(linked)) if linked else None,
        "qp_failures": sum(row["qp_failures"] for row in ok),
        "fallback_steps": sum(row["fallback_steps"] for row in ok),
        "false_alarms": sum(row["false_alarms"] for row in ok),
        "formation_error_rms_mean": mean([row["formation_error_rms"] for row in ok]),
        "formation_error_final_mean": mean(finals),
        "formation_error_final_max": num(max(finals)) if finals else None,
    }


def _group(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"draws": len(runs)}
    for label in FAMILY_CASES:
        out[label] = _cell([r[label] for r in runs if label in r["algorithms"]])
    return out


def family_aggregate(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per family (in :data:`FAMILIES` order, only those drawn) and over all draws: per label
    the draws flown, collision-free count and rate, the worst linked minimum distance, QP
    failures, fallback steps, false alarms and the formation errors (RMS mean, final mean and
    max: a deadlock shows in the final error)."""
    drawn = [f for f in FAMILIES if any(r["family"] == f for r in runs)]
    by_family = [{"family": f, **_group([r for r in runs if r["family"] == f])} for f in drawn]
    return {"by_family": by_family, "all": _group(runs)}


def family_report(
    scenario: Scenario, seed: int, all_algorithms_first: int, runs: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """The content of a family campaign's ``campaign.json``."""
    failing = {
        label: [r["index"] for r in runs if label in r and not r[label]["collision_free"]]
        for label in FAMILY_CASES
    }
    return {
        "scenario": scenario.name,
        "seed": seed,
        "run_count": len(runs),
        "d_min": num(scenario.safety.d_min),
        "dt": num(scenario.timing.dt),
        "campaign": campaign_of(scenario).to_dict(),
        "all_algorithms_first": all_algorithms_first,
        "cases": {
            label: {"algorithm": alg.value, "faults": faults}
            for label, (alg, faults) in FAMILY_CASES.items()
        },
        "summary": family_aggregate(runs),
        "not_collision_free": failing,
        "runs": list(runs),
    }
