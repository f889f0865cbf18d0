"""Per-run figures of a campaign: one simulated run -> a JSON-ready dict (see :func:`run_metrics`).

Measured on the true states, like ``summary.json``: distances in m, times in s. Collisions are
judged on the *linked* pairs (neighbours in the interaction graph), the pairs the controllers
keep apart; a complete graph (the paper's triangle) links every pair.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from agents.scenario import TIME_EPS, Channel, FaultAction, Scenario
from bus.messages import TelemetryMsg
from orchestrator.metrics import DetectorSeries, detection_missed, detector_series
from orchestrator.results import summarize
from orchestrator.run_record import RunRecord

__all__ = ["count_false_alarms", "false_alarms", "num", "run_metrics"]

_METRIC_DECIMALS = 6


def num(x: float | None) -> float | None:
    """``x`` rounded to 6 decimals; ``None`` when it is ``None`` or not finite."""
    if x is None:
        return None
    value = float(x)
    if not math.isfinite(value):
        return None
    return round(value, _METRIC_DECIMALS) + 0.0


def false_alarms(scenario: Scenario, telemetry: Iterable[TelemetryMsg]) -> int:
    """False fault alarms of a run's telemetry (see :func:`count_false_alarms`)."""
    return count_false_alarms(scenario, detector_series(telemetry))


def count_false_alarms(scenario: Scenario, series: DetectorSeries) -> int:
    """False fault alarms of a run: per vehicle, the number of times it enters a state with an
    alarm that no scripted fault explains.

    An alarm is a vehicle declaring its own fast channel failed, or a neighbour ``s`` in its
    ``V_F``. At time ``t`` an own alarm of ``v`` is explained when ``v``'s fast channel has failed
    by ``t`` (a scripted ``fail``, not restored); an alarm about ``s`` when ``s``'s or ``v``'s has.
    A vehicle that raises several unexplained alarms at once, or keeps one, counts once until it
    is free of unexplained alarms again. (Lost-neighbour flags are not counted.)
    """
    down: dict[int, list[tuple[float, bool]]] = {}
    for ev in scenario.faults:
        if ev.channel is Channel.FAST and ev.action in (FaultAction.FAIL, FaultAction.RESTORE):
            down.setdefault(ev.vehicle, []).append((ev.at, ev.action is FaultAction.FAIL))

    def failed(vid: int, t: float) -> bool:
        state = False
        for at, is_fail in down.get(vid, ()):
            if at <= t + TIME_EPS:
                state = is_fail
        return state

    count = 0
    for vid, rows in sorted(series.items()):
        alarmed = False
        for t, vf, own in rows:
            if own:
                bad = not failed(vid, t)
            else:
                bad = any(not failed(s, t) and not failed(vid, t) for s in vf)
            if bad and not alarmed:
                count += 1
            alarmed = bad
    return count


def run_metrics(record: RunRecord) -> dict[str, Any]:
    """The campaign's figures of one simulated run: minimum distance over all pairs and over
    the linked pairs (m), ``collision_free`` (no linked pair below ``d_min`` at any recorded
    step), formation error RMS and final (m), detection latency (s), false alarms, QP
    failures, fallback and retreat steps."""
    summary = summarize(record)
    d_min = record.scenario.safety.d_min
    latencies = [d["latency_s"] for d in summary["detections"] if d["latency_s"] is not None]
    linked = summary.get("min_distance_linked", summary["min_distance"])
    below_linked = summary.get("steps_below_d_min_linked", summary["steps_below_d_min"])
    return {
        "min_distance": summary["min_distance"],
        "min_distance_linked": linked,
        "collision_free": below_linked == 0 and linked is not None and linked >= d_min,
        "steps_below_d_min": summary["steps_below_d_min"],
        "steps_below_d_min_linked": below_linked,
        "formation_error_rms": summary["formation_error_rms"],
        "formation_error_final": summary["formation_error_final"],
        "detection_latency_max": num(max(latencies)) if latencies else None,
        "detections_missed": sum(1 for d in summary["detections"] if detection_missed(d)),
        "false_alarms": false_alarms(record.scenario, record.telemetry),
        "qp_failures": summary["qp_failures"],
        "fallback_steps": summary["fallback_steps"],
        "retreat_steps": sum(1 for t in record.telemetry if t.qp_status.endswith(":retreat")),
    }
