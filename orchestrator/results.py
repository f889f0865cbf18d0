"""Result files of one run: ``summary.json``, ``timing.json``, ``telemetry.jsonl`` and
``telemetry.csv`` (its rows as flat columns, :mod:`orchestrator.flat_telemetry`).

Figures on the true states; distances in m, times in s, solve times in ms, floats rounded to
:data:`DECIMALS` decimals. In sim mode ``summary.json`` is byte-identical for the same scenario
and seed (wall-clock figures go to ``timing.json``). See ``docs/orchestrator.md``, "Result
files".
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from bus.messages import TelemetryMsg
from orchestrator.flat_telemetry import TELEMETRY_CSV, flat_row, write_telemetry_csv
from orchestrator.metrics import (
    FloatArray,
    detections,
    detector_series,
    distance_stats,
    formation_errors,
    linked_distance_stats,
    percentiles_ms,
    rms,
)
from orchestrator.run_record import RunRecord

__all__ = [
    "DECIMALS",
    "SUMMARY_FILE",
    "TELEMETRY_FILE",
    "TIMING_FILE",
    "formation_error_series",
    "json_rows",
    "summarize",
    "telemetry_row",
    "timing",
    "write_json",
    "write_run",
]

DECIMALS = 6
SUMMARY_FILE = "summary.json"
TIMING_FILE = "timing.json"
TELEMETRY_FILE = "telemetry.jsonl"

_WALL_CLOCK_NOTE = "wall-clock; see timing.json"


def _num(x: float) -> float | None:
    """``x`` rounded to :data:`DECIMALS` decimals; ``None`` when not finite (JSON has no inf);
    ``-0.0`` becomes ``0.0`` so that signs of zero never differ between equal runs."""
    value = float(x)
    if not math.isfinite(value):
        return None
    return round(value, DECIMALS) + 0.0


def formation_error_series(record: RunRecord) -> FloatArray:
    """``(T, E)`` formation errors (m) of ``record``, per recorded step and link."""
    return formation_errors(record.scenario, record.ids, record.positions, record.times)


def _last_per_vehicle(record: RunRecord) -> dict[int, TelemetryMsg]:
    last: dict[int, TelemetryMsg] = {}
    for row in record.telemetry:
        prev = last.get(row.sender)
        if prev is None or row.step >= prev.step:
            last[row.sender] = row
    return last


def _solve_ms(record: RunRecord) -> dict[str, float | None]:
    figures = percentiles_ms(row.solve_ms for row in record.telemetry)
    return {key: _num(value) for key, value in figures.items()}


def _deadline_misses(record: RunRecord) -> int:
    return max((row.deadline_misses for row in record.telemetry), default=0)


def summarize(record: RunRecord) -> dict[str, Any]:
    """The run's summary as a JSON-ready dict (see the module docstring)."""
    scenario = record.scenario
    d_min = scenario.safety.d_min
    stats = distance_stats(record.ids, record.positions, d_min)
    linked = linked_distance_stats(record.ids, record.positions, d_min, scenario.edges)
    errors = formation_error_series(record)
    final_error = float(errors[-1].max()) if errors.size else 0.0
    live = record.mode == "live"
    last = _last_per_vehicle(record)

    solve_ms: dict[str, Any]
    if live:
        solve_ms = _solve_ms(record)
        deadline_misses = _deadline_misses(record)
    else:
        solve_ms = {"p50": None, "p99": None, "max": None, "note": _WALL_CLOCK_NOTE}
        deadline_misses = 0

    return {
        "scenario": scenario.name,
        "mode": record.mode,
        "algorithm": scenario.algorithm.value,
        "faults": bool(scenario.faults or scenario.process_faults),
        "seed": scenario.seed,
        "dt": _num(scenario.timing.dt),
        "steps": scenario.steps,
        "d_min": _num(d_min),
        "min_distance": _num(stats.min_distance),
        "min_distance_pairs": {
            pair: _num(value) for pair, value in sorted(stats.min_distance_pairs.items())
        },
        "steps_below_d_min": stats.steps_below_d_min,
        "min_distance_linked": _num(linked.min_distance_linked),
        "steps_below_d_min_linked": linked.steps_below_d_min_linked,
        "min_distance_unlinked": (
            None if linked.min_distance_unlinked is None else _num(linked.min_distance_unlinked)
        ),
        "formation_error_rms": _num(rms(errors)),
        "formation_error_final": _num(final_error),
        "detections": [
            {key: _num(v) if isinstance(v, float) else v for key, v in d.to_dict().items()}
            for d in detections(scenario, detector_series(record.telemetry))
        ],
        "solve_ms": solve_ms,
        "fast_latency_ms": percentiles_ms(
            v for row in record.telemetry for v in row.fast_latency_ms
        ),
        "deadline_misses": deadline_misses,
        "qp_failures": sum(row.qp_failures for row in last.values()),
        "fallback_steps": sum(1 for problem in record.problems if problem == "fallback"),
        "messages": {
            "sent": int(record.messages.get("sent", 0)),
            "received": int(record.messages.get("received", 0)),
            "rejected": int(record.messages.get("rejected", 0)),
            "rejected_by_reason": {
                reason: int(count) for reason, count in sorted(record.rejected_by_reason.items())
            },
        },
    }


def timing(record: RunRecord) -> dict[str, Any]:
    """The wall-clock figures of a run (not reproducible, even in sim mode)."""
    vehicle_steps = len(record.telemetry)
    return {
        "mode": record.mode,
        "solve_ms": _solve_ms(record),
        "deadline_misses": _deadline_misses(record),
        "step_late_ms_max": _num(max((row.step_late_ms for row in record.telemetry), default=0.0)),
        "wall_s": _num(record.wall_s),
        "vehicle_steps": vehicle_steps,
        "vehicle_steps_per_s": _num(vehicle_steps / record.wall_s) if record.wall_s > 0 else None,
    }


def telemetry_row(row: TelemetryMsg, problem: str | None) -> dict[str, Any]:
    """One telemetry row as a JSON-ready dict."""
    return {
        "t": _num(row.t),
        "vehicle": row.sender,
        "step": row.step,
        "state": [_num(v) for v in np.asarray(row.state, dtype=np.float64).tolist()],
        "applied": [_num(v) for v in np.asarray(row.applied, dtype=np.float64).tolist()],
        "mode": row.mode.value,
        "problem": problem,
        "faulty_neighbours": sorted(row.faulty_neighbours),
        "lost_neighbours": sorted(row.lost_neighbours),
        "info_age": {str(j): int(age) for j, age in sorted(row.info_age.items())},
        "solve_ms": _num(row.solve_ms),
        "qp_status": row.qp_status,
        "fast_ok": row.fast_ok,
        "slow_ok": row.slow_ok,
        "deadline_misses": row.deadline_misses,
        "qp_failures": row.qp_failures,
        "step_late_ms": _num(row.step_late_ms),
    }


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Write ``data`` as stable JSON: sorted keys, indent 2, trailing newline, no NaN."""
    path.write_text(
        json.dumps(data, sort_keys=True, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )


def json_rows(record: RunRecord) -> list[tuple[TelemetryMsg, dict[str, Any]]]:
    """Every telemetry row of ``record`` with its JSON row (:func:`telemetry_row`), in the
    record's order."""
    problems: list[str | None] = list(record.problems)
    problems += [None] * (len(record.telemetry) - len(problems))
    return [
        (row, telemetry_row(row, problem))
        for row, problem in zip(record.telemetry, problems, strict=False)
    ]


def write_run(record: RunRecord, out_dir: Path, *, telemetry: bool = True) -> dict[str, Any]:
    """Write ``summary.json``, ``timing.json``, ``telemetry.csv`` and (unless ``telemetry`` is
    False: a live run streamed it already) ``telemetry.jsonl`` of ``record`` into ``out_dir``
    (created if missing) and return the summary."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarize(record)
    write_json(out_dir / SUMMARY_FILE, summary)
    write_json(out_dir / TIMING_FILE, timing(record))
    rows = json_rows(record)
    flat = (flat_row(data, row.counters, record.ids) for row, data in rows)
    write_telemetry_csv(out_dir / TELEMETRY_CSV, flat, record.ids)
    if not telemetry:
        return summary
    with (out_dir / TELEMETRY_FILE).open("w", encoding="utf-8") as fh:
        for _, data in rows:
            fh.write(json.dumps(data, sort_keys=True, allow_nan=False))
            fh.write("\n")
    return summary
