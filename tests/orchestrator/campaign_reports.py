"""Campaign reports of both kinds without flying: the shipped campaigns' real draws with made-up
figures, aggregated by the real report functions and passed through JSON like ``campaign.json``
(sorted keys). For the CSV, table and picture tests."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from agents.scenario import load_scenario
from bench.short_campaign import FAMILIES_TOML
from orchestrator.campaign_draws import draw_run
from orchestrator.campaign_report import campaign_report
from orchestrator.families import draw_family
from orchestrator.family_report import family_labels, family_report

TRIANGLE_TOML = Path(__file__).resolve().parents[2] / "scenarios" / "campaign_triangle.toml"


def figures(
    min_linked: float, *, qp: int = 0, final: float = 0.1, alarms: int = 0
) -> dict[str, Any]:
    """One algorithm's figures of one run, every key of ``run_metrics`` (d_min = 4 m)."""
    below = 0 if min_linked >= 4.0 else 3
    return {
        "min_distance": min_linked,
        "min_distance_linked": min_linked,
        "collision_free": below == 0,
        "steps_below_d_min": below,
        "steps_below_d_min_linked": below,
        "formation_error_rms": 1.0 + final,
        "formation_error_final": final,
        "detection_latency_max": 0.25,
        "detections_missed": 0,
        "false_alarms": alarms,
        "qp_failures": qp,
        "fallback_steps": qp,
        "retreat_steps": 0,
    }


ERROR = {"collision_free": False, "error": "RuntimeError: boom"}
"""A run that raised."""


def as_written(report: dict[str, Any]) -> dict[str, Any]:
    """``report`` as ``campaign.json`` holds it (JSON, keys sorted)."""
    loaded: dict[str, Any] = json.loads(json.dumps(report, sort_keys=True))
    return loaded


def triangle_report(runs: int = 8, seed: int = 3) -> dict[str, Any]:
    """A triangle-style report of ``runs`` real draws: Algorithm 1 below d_min on every third
    run (and raising on run 1), Algorithm 2 always collision-free."""
    sc = load_scenario(TRIANGLE_TOML)
    out = []
    for i in range(runs):
        draw = draw_run(sc, seed, i)
        a1 = (
            ERROR
            if i == 1
            else figures(round(3.0 + 0.1 * i, 6) if i % 3 == 0 else 4.5, qp=i, alarms=i % 2)
        )
        out.append(
            {
                "index": i,
                "draw": draw.to_dict(),
                "algorithm 1": a1,
                "algorithm 2": figures(round(4.1 + 0.01 * i, 6)),
            }
        )
    return as_written(campaign_report(sc, seed, out))


def family_report_of(runs: int = 10, seed: int = 1, first: int = 4) -> dict[str, Any]:
    """A family report of ``runs`` real draws of the shipped file, the first ``first`` with
    every label: Algorithm 1 below d_min on even draws, the paper variant raising on draw 1."""
    sc = load_scenario(FAMILIES_TOML)
    out = []
    for i in range(runs):
        draw = draw_family(sc, seed, i)
        labels = family_labels(i, first)
        run: dict[str, Any] = {"index": i, "family": draw.family, "draw": draw.to_dict()}
        run["algorithms"] = list(labels)
        for label in labels:
            if label == "algorithm 1":
                run[label] = figures(3.5 if i % 2 == 0 else 4.2, qp=7, final=2.0)
            elif label == "paper":
                run[label] = ERROR if i == 1 else figures(4.05)
            else:
                run[label] = figures(round(4.0 + 0.02 * i, 6), final=0.5 * i)
        out.append(run)
    return as_written(family_report(sc, seed, first, out))
