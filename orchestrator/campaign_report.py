"""The triangle-style campaign's report: aggregation per slow-channel delay, ``campaign.json``
and ``campaign_timing.json`` (its terminal table: :mod:`orchestrator.campaign_tables`).

Distances and formation errors in m, detection latencies in s. Deterministic except the timing
file (wall clock).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.scenario import Algorithm, Scenario
from orchestrator.campaign_draws import campaign_of
from orchestrator.campaign_metrics import num as _num
from orchestrator.results import write_json

__all__ = [
    "ALGORITHMS",
    "CAMPAIGN_FILE",
    "TIMING_FILE",
    "CampaignResult",
    "aggregate",
    "campaign_report",
    "mean",
    "write_campaign",
    "write_timing",
]

CAMPAIGN_FILE = "campaign.json"
TIMING_FILE = "campaign_timing.json"

ALGORITHMS: dict[str, Algorithm] = {
    "algorithm 1": Algorithm.NAIVE,
    "algorithm 2": Algorithm.RECONFIGURABLE,
}


@dataclass(frozen=True, slots=True)
class CampaignResult:
    """What :func:`orchestrator.campaign.run_campaign` returns: the per-run results and the
    wall-clock figures (s)."""

    runs: list[dict[str, Any]]  # sorted by index
    wall_s: float
    run_wall_s: list[float]  # per run (both algorithms), by index
    jobs: int
    resumed: int = 0  # runs taken from a resumed draw log, not flown in ``wall_s``


def mean(values: Sequence[float]) -> float | None:
    """The mean, rounded to 6 decimals; ``None`` for no values."""
    return _num(sum(values) / len(values)) if values else None


def _group(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"runs": len(runs)}
    for label in ALGORITHMS:
        rows = [r[label] for r in runs]
        ok = [row for row in rows if "error" not in row]
        free = sum(1 for row in rows if row["collision_free"])
        latencies = [row["detection_latency_max"] for row in ok if row["detection_latency_max"]]
        distances = [row["min_distance"] for row in ok if row["min_distance"] is not None]
        out[label] = {
            "collision_free": free,
            "collision_free_rate": _num(free / len(rows)) if rows else None,
            "errors": len(rows) - len(ok),
            "min_distance_min": _num(min(distances)) if distances else None,
            "min_distance_mean": mean(distances),
            "formation_error_rms_mean": mean([row["formation_error_rms"] for row in ok]),
            "detection_latency_mean": mean(latencies),
            "detection_latency_max": _num(max(latencies)) if latencies else None,
            "detections_missed": sum(row["detections_missed"] for row in ok),
            "false_alarms": sum(row["false_alarms"] for row in ok),
            "runs_with_false_alarms": sum(1 for row in ok if row["false_alarms"] > 0),
            "qp_failures": sum(row["qp_failures"] for row in ok),
            "fallback_steps": sum(row["fallback_steps"] for row in ok),
            "retreat_steps": sum(row.get("retreat_steps", 0) for row in ok),
        }
    return out


def aggregate(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per slow-channel delay (steps) and over all runs: collision-free counts and rates, mean
    formation error, detection latency, false alarms and fallbacks per algorithm."""
    delays = sorted({int(r["draw"]["delay_steps"]) for r in runs})
    by_delay = []
    for d in delays:
        group = _group([r for r in runs if r["draw"]["delay_steps"] == d])
        by_delay.append({"delay_steps": d, **group})
    return {"by_delay": by_delay, "all": _group(runs)}


def campaign_report(
    scenario: Scenario, seed: int, runs: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """The content of ``campaign.json`` (deterministic: no wall-clock figure)."""
    c = campaign_of(scenario)
    failing = {
        label: [r["index"] for r in runs if not r[label]["collision_free"]] for label in ALGORITHMS
    }
    return {
        "scenario": scenario.name,
        "seed": seed,
        "run_count": len(runs),
        "d_min": _num(scenario.safety.d_min),
        "dt": _num(scenario.timing.dt),
        "campaign": c.to_dict(),
        "algorithms": {label: alg.value for label, alg in ALGORITHMS.items()},
        "summary": aggregate(runs),
        "not_collision_free": failing,
        "runs": list(runs),
    }


def write_campaign(out_dir: Path, report: Mapping[str, Any], result: CampaignResult) -> None:
    """Write ``campaign.json`` and ``campaign_timing.json`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / CAMPAIGN_FILE, report)
    write_timing(out_dir, result)


def write_timing(out_dir: Path, result: CampaignResult) -> None:
    """Write ``campaign_timing.json`` (wall clock, not reproducible) into ``out_dir``."""
    walls = np.asarray(result.run_wall_s, dtype=np.float64)
    write_json(
        out_dir / TIMING_FILE,
        {
            "note": "wall clock, not reproducible",
            "jobs": result.jobs,
            "runs": len(result.runs),
            "resumed": result.resumed,
            "wall_s": round(result.wall_s, 3),
            "runs_per_s": (
                round((len(result.runs) - result.resumed) / result.wall_s, 3)
                if result.wall_s
                else None
            ),
            "run_wall_s": {
                "p50": round(float(np.percentile(walls, 50)), 3),
                "p99": round(float(np.percentile(walls, 99)), 3),
                "max": round(float(walls.max()), 3),
                "sum": round(float(walls.sum()), 3),
            },
        },
    )
