"""Tests for the family campaign's aggregates and report (orchestrator/family_report.py) and its
table (orchestrator/campaign_tables.py), on hand-made run records (no flight)."""

from __future__ import annotations

from typing import Any

import pytest
from rich.console import Console

from agents.scenario import load_scenario
from bench.short_campaign import FAMILIES_TOML
from orchestrator.campaign_tables import render_family_table
from orchestrator.family_report import (
    FAMILY_CASES,
    family_aggregate,
    family_labels,
    family_report,
)


def figures(min_linked: float, *, qp: int = 0, final: float = 0.1) -> dict[str, Any]:
    return {
        "min_distance": min_linked,
        "min_distance_linked": min_linked,
        "collision_free": min_linked >= 4.0,
        "formation_error_rms": 1.0,
        "formation_error_final": final,
        "false_alarms": 0,
        "qp_failures": qp,
        "fallback_steps": qp,
    }


def run(index: int, family: str, labels: tuple[str, ...], **per_label: Any) -> dict[str, Any]:
    draw = {
        "vehicles": 4,
        "topology": "grid-2x2",
        "delay_steps": 3,
        "fast_loss": 0.1,
        "slow_loss": 0.0,
        "margin": 0.5,
    }
    out: dict[str, Any] = {"index": index, "family": family, "draw": draw}
    out["algorithms"] = list(labels)
    for label in labels:
        out[label] = per_label.get(label.replace(" ", "_").replace("-", "_"), figures(5.0))
    return out


ALL = tuple(FAMILY_CASES)
TWO = ("fault-free", "algorithm 2")
RUNS = [
    run(0, "fast", ALL, algorithm_1=figures(3.2, qp=7, final=0.0)),
    run(1, "slow", ALL, paper={"collision_free": False, "error": "RuntimeError: boom"}),
    run(2, "fast", TWO, algorithm_2=figures(4.5, final=2.5)),
]


def test_labels_flown_depend_on_the_first_k() -> None:
    assert family_labels(0, 1) == ("fault-free", "algorithm 1", "paper", "algorithm 2")
    assert family_labels(1, 1) == TWO
    assert family_labels(5, 0) == TWO


def test_aggregate_per_family_and_label() -> None:
    summary = family_aggregate(RUNS)
    assert [g["family"] for g in summary["by_family"]] == ["fast", "slow"]  # FAMILIES order
    fast = summary["by_family"][0]
    assert fast["draws"] == 2
    assert fast["algorithm 1"]["runs"] == 1 and fast["algorithm 1"]["collision_free"] == 0
    assert fast["algorithm 1"]["min_distance_linked_min"] == 3.2
    assert fast["algorithm 1"]["qp_failures"] == 7 and fast["algorithm 1"]["fallback_steps"] == 7
    a2 = fast["algorithm 2"]
    assert a2["runs"] == 2 and a2["collision_free_rate"] == 1.0
    assert a2["formation_error_final_mean"] == pytest.approx(1.3)
    assert a2["formation_error_final_max"] == 2.5
    slow = summary["by_family"][1]
    assert slow["paper"] == {**slow["paper"], "runs": 1, "errors": 1, "collision_free": 0}
    assert summary["all"]["draws"] == 3 and summary["all"]["fault-free"]["runs"] == 3


def test_report_and_table() -> None:
    sc = load_scenario(FAMILIES_TOML)
    report = family_report(sc, 7, 2, RUNS)
    assert report["run_count"] == 3 and report["all_algorithms_first"] == 2
    assert report["not_collision_free"]["algorithm 1"] == [0]
    assert report["not_collision_free"]["paper"] == [1]
    assert report["cases"]["fault-free"] == {"algorithm": "reconfigurable", "faults": False}
    assert report["campaign"]["families"]["vehicles"] == [3, 8]
    console = Console(width=100, record=True)
    console.print(render_family_table(report))
    text = console.export_text()
    for word in ("fast", "2 draws", "slow", "1 draw", "all", "3 draws", "fault-free", "paper"):
        assert word in text
    assert "0.0 % (0/1)" in text and "100.0 % (2/2)" in text
