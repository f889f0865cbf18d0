"""``recording.mcap`` of a simulated run (``fleet sim --record``), written from its record.

Channels: ``/vehicle/<id>/telemetry`` (every telemetry row, flat: :mod:`orchestrator.flat_telemetry`)
and ``/events`` (the rows of ``events.jsonl``, then the ``mode`` and ``detection`` changes of
the telemetry, :class:`orchestrator.recording.Transitions`). Time: simulated, ns since step 0
(log and publish time alike). The simulated bus carries no recorded plans: raw bus traffic is
a live run's (:mod:`orchestrator.live_recording`). See ``docs/recording.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from orchestrator.flat_telemetry import flat_row
from orchestrator.recording import McapFile, Transitions, seconds_ns
from orchestrator.recording_schemas import EVENTS_TOPIC, telemetry_topic
from orchestrator.results import json_rows
from orchestrator.run_record import RunRecord

__all__ = ["sim_messages", "write_sim_recording"]

Message = tuple[int, str, str, dict[str, Any]]
"""(ns, topic, schema name, message)."""


def sim_messages(record: RunRecord) -> list[Message]:
    """The messages of ``record`` in time order (at one time: events first, then telemetry in
    the record's order, then what that telemetry changed)."""
    out: list[tuple[int, int, int, str, str, dict[str, Any]]] = []
    for n, event in enumerate(record.events):
        t = event.get("t", 0.0)
        ns = seconds_ns(float(t) if isinstance(t, int | float) else 0.0)
        out.append((ns, 0, n, EVENTS_TOPIC, "fleet.Event", dict(event)))
    transitions = Transitions()
    for n, (row, data) in enumerate(json_rows(record)):
        ns = seconds_ns(row.t)
        flat = flat_row(data, row.counters, record.ids)
        out.append((ns, 1, n, telemetry_topic(row.sender), "fleet.Telemetry", flat))
        for event in transitions.events(data):
            out.append((ns, 2, n, EVENTS_TOPIC, "fleet.Event", event))
    out.sort(key=lambda m: m[:3])
    return [(ns, topic, schema, msg) for ns, _, _, topic, schema, msg in out]


def write_sim_recording(record: RunRecord, path: Path) -> dict[str, int]:
    """Write ``recording.mcap`` of ``record`` to ``path``; the messages written per topic."""
    mcap = McapFile(path)
    try:
        sc = record.scenario
        mcap.metadata(
            "run",
            {
                "scenario": sc.name,
                "mode": record.mode,
                "algorithm": sc.algorithm.value,
                "seed": sc.seed,
                "dt": sc.timing.dt,
                "steps": sc.steps,
                "vehicles": ",".join(str(v) for v in record.ids),
                "clock": "simulated: ns since step 0",
            },
        )
        for ns, topic, schema, message in sim_messages(record):
            mcap.write(topic, schema, message, ns)
    finally:
        mcap.close()
    return dict(mcap.counts)
