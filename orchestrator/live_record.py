"""The record of a live run, built from the telemetry rows the orchestrator kept.

Ground truth: the rows (one per vehicle and step, see :mod:`orchestrator.recorder`) give the
true states; a step a vehicle did not report after one it did (it is dead, or not restarted
yet) continues its previous state with zero input, ``x+ = A x`` (damped drift: a dead computer,
motors off), never a frozen position. The run ends with the last step anyone reported (a
stopped run ends early). Channel faults injected from the keyboard are added to the scenario's
fault script, so that the run's detections are measured for them as for scripted ones.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from agents.dynamics import discretize
from agents.scenario import FaultEvent, Scenario
from bus.messages import Channel, FaultAction, TelemetryMsg
from orchestrator.run_record import RunRecord

__all__ = ["ground_truth", "key_faults", "live_record"]


def live_record(
    scenario: Scenario, rows: Sequence[TelemetryMsg], events: list[dict[str, object]]
) -> RunRecord:
    """The :class:`RunRecord` of a live run from its kept ``rows`` (at most one per vehicle and
    step, ``0 <= step < steps``) and its event rows."""
    sc = scenario
    ids = sc.vehicle_ids
    telemetry = sorted(rows, key=lambda m: (m.step, m.sender))
    model = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
    reported = {(m.sender, m.step): m.state for m in telemetry}
    steps = 1 + max((step for _, step in reported), default=0)
    positions = ground_truth(ids, steps, reported, model.A)
    extra = key_faults(events)
    if extra:
        faults = tuple(sorted((*sc.faults, *extra), key=lambda ev: ev.at))
        sc = dataclasses.replace(sc, faults=faults)
    record = RunRecord(
        sc,
        "live",
        ids,
        np.arange(steps, dtype=np.float64) * sc.timing.dt,
        positions,
        telemetry=telemetry,
        problems=[m.problem for m in telemetry],
    )
    last: dict[int, TelemetryMsg] = {}
    for m in telemetry:
        last[m.sender] = m
    record.messages = {
        name: sum(m.counters.get(name, 0) for m in last.values())
        for name in ("sent", "received", "rejected")
    }
    by_reason: dict[str, int] = {}
    for m in last.values():
        for name, n in m.counters.items():
            if name.startswith("rejected_"):
                reason = name.removeprefix("rejected_")
                by_reason[reason] = by_reason.get(reason, 0) + n
    record.rejected_by_reason = dict(sorted(by_reason.items()))
    record.events = list(events)
    return record


def key_faults(events: list[dict[str, object]]) -> list[FaultEvent]:
    """Channel faults injected from the keyboard, as fault-script entries."""
    out = []
    for ev in events:
        kind = str(ev.get("kind", ""))
        if ev.get("source") != "key" or "_" not in kind:
            continue
        action, _, channel = kind.partition("_")
        if action in ("fail", "restore") and channel in ("fast", "slow"):
            t, vid = ev["t"], ev["vehicle"]
            assert isinstance(t, int | float) and isinstance(vid, int)
            out.append(FaultEvent(float(t), vid, Channel(channel), FaultAction(action)))
    return out


def ground_truth(
    ids: tuple[int, ...],
    steps: int,
    reported: Mapping[tuple[int, int], np.ndarray],
    A: np.ndarray,
) -> np.ndarray:
    """Positions ``(steps, N, 2)`` from the reported states ``(vid, step) -> x (4,)``. A step a
    vehicle did not report after one it did (it is dead, or not restarted yet) continues the
    previous state with zero input, ``x+ = A x`` (damped drift: motors off); steps before its
    first report hold that first state; a vehicle that never reported is NaN."""
    out = np.full((steps, len(ids), 2), np.nan)
    for n, vid in enumerate(ids):
        first = next((k for k in range(steps) if (vid, k) in reported), None)
        if first is None:
            continue
        x = np.asarray(reported[(vid, first)], dtype=np.float64)
        out[:first, n] = x[:2]
        for k in range(first, steps):
            got = reported.get((vid, k))
            x = np.asarray(got, dtype=np.float64) if got is not None else A @ x
            out[k, n] = x[:2]
    return out
