"""One draw of a Monte Carlo safety campaign, flown (:mod:`orchestrator.campaign`).

A triangle-style draw (:mod:`orchestrator.campaign_draws`) flies with Algorithm 1 and
Algorithm 2 (:data:`orchestrator.campaign_report.ALGORITHMS`); a family draw
(:mod:`orchestrator.families`) fault-free and with Algorithm 2, plus Algorithm 1 and the paper
variant on the first ``all_algorithms_first`` draws
(:func:`orchestrator.family_report.family_labels`).
Each case's figures: :func:`orchestrator.campaign_metrics.run_metrics`; a case that raises is
recorded with ``error`` (not collision-free).
"""

from __future__ import annotations

from typing import Any

from agents.scenario import Scenario
from orchestrator.campaign_draws import Draw, campaign_of, draw_run, draw_scenario
from orchestrator.campaign_metrics import run_metrics
from orchestrator.campaign_report import ALGORITHMS
from orchestrator.families import FamilyDraw, draw_family, family_scenario
from orchestrator.family_report import FAMILY_CASES, family_labels
from orchestrator.sim import RunRecord, run_sim

__all__ = [
    "all_algorithms_first",
    "family_case_scenarios",
    "run_draw",
    "run_draw_records",
    "run_family_draw",
    "run_index",
]


def all_algorithms_first(scenario: Scenario, override: int | None = None) -> int:
    """How many first draws of a family campaign fly Algorithm 1 and the paper variant too:
    ``override`` (``--all-algorithms-first``) or the campaign file's key."""
    if override is not None:
        return override
    families = campaign_of(scenario).families
    return families.all_algorithms_first if families is not None else 0


def run_draw_records(scenario: Scenario, draw: Draw) -> dict[str, RunRecord]:
    """Fly a triangle-style ``draw`` with both algorithms (labels of :data:`ALGORITHMS`)."""
    variant = draw_scenario(scenario, draw)
    return {label: run_sim(variant.with_algorithm(alg)) for label, alg in ALGORITHMS.items()}


def _figures(case: Scenario) -> dict[str, Any]:
    try:
        return run_metrics(run_sim(case))
    except Exception as exc:  # a crash is a finding, not a reason to lose the campaign
        return {"collision_free": False, "error": f"{type(exc).__name__}: {exc}"}


def run_draw(scenario: Scenario, draw: Draw) -> dict[str, Any]:
    """One triangle-style run: the draw and both algorithms' figures."""
    out: dict[str, Any] = {"index": draw.index, "draw": draw.to_dict()}
    variant = draw_scenario(scenario, draw)
    for label, alg in ALGORITHMS.items():
        out[label] = _figures(variant.with_algorithm(alg))
    return out


def family_case_scenarios(variant: Scenario, labels: tuple[str, ...]) -> dict[str, Scenario]:
    """The scenario of each label (:data:`FAMILY_CASES`) for a drawn family scenario."""
    out = {}
    for label in labels:
        algorithm, faults = FAMILY_CASES[label]
        out[label] = (variant if faults else variant.without_faults()).with_algorithm(algorithm)
    return out


def run_family_draw(scenario: Scenario, draw: FamilyDraw, first: int) -> dict[str, Any]:
    """One family run: the draw, the labels flown (:func:`family_labels`) and each label's
    figures. A draw without faults flies Algorithm 2 once: its fault-free run is the same."""
    labels = family_labels(draw.index, first)
    out: dict[str, Any] = {
        "index": draw.index,
        "family": draw.family,
        "draw": draw.to_dict(),
        "algorithms": list(labels),
    }
    try:
        cases = family_case_scenarios(family_scenario(scenario, draw), labels)
    except Exception as exc:  # a draw the loader rejects is a finding of the generator
        for label in labels:
            out[label] = {"collision_free": False, "error": f"{type(exc).__name__}: {exc}"}
        return out
    for label, case in cases.items():
        same = label == "algorithm 2" and case == cases["fault-free"]
        out[label] = dict(out["fault-free"]) if same else _figures(case)
    return out


def run_index(scenario: Scenario, seed: int, index: int, first: int) -> dict[str, Any]:
    """Run ``index`` of the campaign with ``seed`` (a family campaign when the ``[campaign]``
    table has ``families``; ``first`` is its ``all_algorithms_first``)."""
    if campaign_of(scenario).families is not None:
        return run_family_draw(scenario, draw_family(scenario, seed, index), first)
    return run_draw(scenario, draw_run(scenario, seed, index))
