"""The paper's three cases on identical conditions (section IV, Figure 4).

- ``fault-free``: the scenario without its fault script, flown with Algorithm 2 (which, with no
  fault ever detected, is Problem 1 throughout: the paper's fault-free DRHC);
- ``algorithm 1``: with the faults, the naive DRHC that treats stale plans as current;
- ``algorithm 2``: with the faults, the reconfigurable DRHC with tubes.

Same seed, fleet, weights and formations for all three; only the algorithm and the fault script
differ. Each case's run files and pictures go into ``out_dir/<case slug>/``
(:mod:`orchestrator.pictures`); ``compare.json`` and the Figure-4-style ``distances.png`` of all
three into ``out_dir``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rich.table import Table
from rich.text import Text

from agents.scenario import Algorithm, Scenario
from orchestrator.metrics import detection_missed
from orchestrator.pictures import save_run_pictures
from orchestrator.plot import plot_distances
from orchestrator.results import write_json, write_run
from orchestrator.sim import RunRecord, run_sim

__all__ = [
    "CASES",
    "COMPARED_KEYS",
    "COMPARE_FILE",
    "PLOT_FILE",
    "case_scenarios",
    "compare",
    "compare_records",
    "detection_latency_max",
    "render_compare_table",
    "run_cases",
    "slug",
]

CASES = ("fault-free", "algorithm 1", "algorithm 2")
COMPARE_FILE = "compare.json"
PLOT_FILE = "distances.png"
COMPARED_KEYS = (
    "min_distance",
    "min_distance_pairs",
    "steps_below_d_min",
    "formation_error_rms",
    "formation_error_final",
    "detections",
    "qp_failures",
    "fallback_steps",
)


def slug(label: str) -> str:
    """Folder name of a case: ``"algorithm 1"`` -> ``"algorithm-1"``."""
    return "-".join(label.lower().split())


def case_scenarios(scenario: Scenario) -> dict[str, Scenario]:
    """The three case scenarios derived from ``scenario``, in :data:`CASES` order."""
    return {
        "fault-free": scenario.without_faults().with_algorithm(Algorithm.RECONFIGURABLE),
        "algorithm 1": scenario.with_algorithm(Algorithm.NAIVE),
        "algorithm 2": scenario.with_algorithm(Algorithm.RECONFIGURABLE),
    }


def run_cases(scenario: Scenario) -> dict[str, RunRecord]:
    """Run the three cases in simulated time (deterministic), in :data:`CASES` order."""
    return {label: run_sim(case) for label, case in case_scenarios(scenario).items()}


def compare_records(
    records: Mapping[str, RunRecord], out_dir: Path, *, pictures: bool = True
) -> dict[str, Any]:
    """Write the run files of already simulated cases, ``compare.json`` and the plot into
    ``out_dir`` (each case's pictures unless ``pictures`` is false); return the comparison
    (the content of ``compare.json``)."""
    if not records:
        raise ValueError("compare_records needs at least one case")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    first = next(iter(records.values())).scenario
    d_min = first.safety.d_min
    cases: dict[str, dict[str, Any]] = {}
    verdicts: dict[str, bool] = {}
    for label, record in records.items():
        summary = write_run(record, out_dir / slug(label))
        save_run_pictures(record, out_dir / slug(label), summary=summary, draw=pictures)
        entry = {key: summary[key] for key in COMPARED_KEYS}
        entry["algorithm"] = summary["algorithm"]
        entry["faults"] = summary["faults"]
        entry["dir"] = slug(label)
        cases[label] = entry
        min_distance = summary["min_distance"]
        verdicts[label] = min_distance is not None and min_distance >= d_min
    plotted = pictures and plot_distances(records, out_dir / PLOT_FILE)
    result: dict[str, Any] = {
        "scenario": first.name,
        "seed": first.seed,
        "d_min": round(d_min, 6),
        "case_order": list(records),
        "cases": cases,
        "verdicts": verdicts,
        "plot": PLOT_FILE if plotted else None,
    }
    write_json(out_dir / COMPARE_FILE, result)
    return result


def compare(scenario: Scenario, out_dir: Path, *, pictures: bool = True) -> dict[str, Any]:
    """Run the paper's three cases of ``scenario`` and write their results into ``out_dir``
    (each case's pictures unless ``pictures`` is false)."""
    return compare_records(run_cases(scenario), out_dir, pictures=pictures)


def detection_latency_max(detections: list[dict[str, Any]]) -> tuple[float | None, int]:
    """``(largest detection latency in s or None, number of missed detections)``."""
    latencies = [d["latency_s"] for d in detections if d.get("latency_s") is not None]
    missed = sum(1 for d in detections if detection_missed(d))
    return (max(latencies) if latencies else None), missed


def _fmt_m(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def render_compare_table(result: Mapping[str, Any]) -> Table:
    """A terminal table of a :func:`compare` result: one row per case."""
    d_min = float(result["d_min"])
    table = Table(
        title=f"{result['scenario']}: three cases (d_min = {d_min:g} m)",
        caption="distances and errors in m, latencies in s",
    )
    table.add_column("case", style="bold", no_wrap=True)
    table.add_column("min\ndist", justify="right", no_wrap=True)
    table.add_column("steps\n< d_min", justify="right")
    table.add_column("form err\nRMS", justify="right")
    table.add_column("form err\nfinal", justify="right")
    table.add_column("detection\nmax", justify="right", no_wrap=True)
    table.add_column("QP fail /\nfallback", justify="right", no_wrap=True)
    order = result.get("case_order") or list(result["cases"])
    for label in order:
        case = result["cases"][label]
        min_distance = case["min_distance"]
        safe = min_distance is not None and min_distance >= d_min
        latency, missed = detection_latency_max(case["detections"])
        if not case["detections"]:
            detection = "–"
        else:
            detection = "–" if latency is None else f"{latency:.2f}"
            if missed:
                detection += f" ({missed} missed)"
        table.add_row(
            label,
            Text(_fmt_m(min_distance), style="green" if safe else "red"),
            str(case["steps_below_d_min"]),
            _fmt_m(case["formation_error_rms"]),
            _fmt_m(case["formation_error_final"]),
            detection,
            f"{case['qp_failures']} / {case['fallback_steps']}",
        )
    return table
