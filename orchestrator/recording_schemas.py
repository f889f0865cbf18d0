"""The channels of ``recording.mcap``: topic names and the JSON schema of each message kind.

Every channel has message encoding ``json`` and a schema of encoding ``jsonschema`` (what
Foxglove and the ``mcap`` tools read). Units: s on the fleet's shared time axis (``t``,
``sent_at``), m, m/s and m/s^2 in the world frame, ms for solve times. The tables:
``docs/recording.md``.
"""

from __future__ import annotations

import json
from typing import Any

from bus.messages import Channel

__all__ = [
    "CONTROL_TOPIC",
    "EVENTS_TOPIC",
    "SCHEMAS",
    "UNDECODABLE_TOPIC",
    "plan_topic",
    "schema_bytes",
    "telemetry_topic",
]

EVENTS_TOPIC = "/events"
CONTROL_TOPIC = "/control"
UNDECODABLE_TOPIC = "/bus/undecodable"


def telemetry_topic(vehicle: int) -> str:
    """``/vehicle/<id>/telemetry``: the flat telemetry rows of one vehicle."""
    return f"/vehicle/{int(vehicle)}/telemetry"


def plan_topic(vehicle: int, channel: Channel) -> str:
    """``/vehicle/<id>/plan/<fast|slow>``: the plans one vehicle published on ``channel``."""
    return f"/vehicle/{int(vehicle)}/plan/{Channel(channel).value}"


def _t(kind: str | list[str], description: str) -> dict[str, Any]:
    return {"type": kind, "description": description}


_NUM = ["number", "null"]
_INT = ["integer", "null"]
_BOOL = ["boolean", "null"]

TELEMETRY: dict[str, Any] = {
    "title": "fleet.Telemetry",
    "description": "One telemetry row of one vehicle at one step, flat (docs/api.md, telemetry.csv)",
    "type": "object",
    "properties": {
        "t": _t("number", "s, shared time axis: the step's time k dt"),
        "step": _t("integer", "step k"),
        "vehicle": _t("integer", "vehicle id"),
        "px": _t(_NUM, "m, true x position at t (state[0])"),
        "py": _t(_NUM, "m, true y position at t (state[1])"),
        "vx": _t(_NUM, "m/s, true x velocity at t (state[2])"),
        "vy": _t(_NUM, "m/s, true y velocity at t (state[3])"),
        "ux": _t(_NUM, "m/s^2, x acceleration applied over [t, t + dt)"),
        "uy": _t(_NUM, "m/s^2, y acceleration applied over [t, t + dt)"),
        "mode": _t("string", "normal, faulty, neighbour_faulty, lost_neighbour, failsafe"),
        "problem": _t(["string", "null"], "P1, P3, fallback, failsafe, watchdog"),
        "qp_status": _t("string", "solved, or why the plan was not applied"),
        "solve_ms": _t(_NUM, "ms, wall time of build + solve"),
        "step_late_ms": _t(_NUM, "ms the step started late against the epoch grid"),
        "fast_ok": _t("boolean", "own fast channel believed healthy"),
        "slow_ok": _t("boolean", "own slow channel believed healthy"),
        "deadline_misses": _t("integer", "cumulative"),
        "qp_failures": _t("integer", "cumulative"),
        "plans_sent": _t(_INT, "plans made so far (counter sent), this boot"),
        "plans_received": _t(_INT, "neighbour plans taken so far (counter received)"),
        "plans_rejected": _t(_INT, "payloads refused so far (counter rejected)"),
        "lost_packets": _t(_INT, "fast-channel seq gaps so far (counter lost_packets)"),
    },
    "patternProperties": {
        "^info_age_[0-9]+$": _t(_INT, "steps: age of the plan of that vehicle used (k - m)"),
        "^faulty_[0-9]+$": _t(_BOOL, "that vehicle is in V_F (its fast channel failed)"),
        "^lost_[0-9]+$": _t(_BOOL, "that vehicle is held lost (silent on both channels)"),
    },
    "required": ["t", "step", "vehicle", "mode"],
}

_POINT = {
    "type": "object",
    "properties": {
        "px": _t("number", "m"),
        "py": _t("number", "m"),
        "vx": _t("number", "m/s"),
        "vy": _t("number", "m/s"),
    },
}
_INPUT = {
    "type": "object",
    "properties": {"ux": _t("number", "m/s^2"), "uy": _t("number", "m/s^2")},
}

PLAN: dict[str, Any] = {
    "title": "fleet.Plan",
    "description": "A plan as received on the bus (bus.messages.PlanMsg, docs/protocol.md)",
    "type": "object",
    "properties": {
        "key": _t("string", "the Zenoh key it arrived on"),
        "bytes": _t("integer", "length of the raw msgpack payload"),
        "sender": _t("integer", "vehicle id in the message"),
        "boot": _t("integer", "the sender's boot id"),
        "seq": _t("integer", "per-boot sequence number, +1 per plan (same on both channels)"),
        "step": _t("integer", "the step the plan was made at"),
        "sent_at": _t("number", "s, the sender's clock on the shared time axis at sending"),
        "mode": _t("string", "the sender's mode"),
        "rate_limited": _t("boolean", "the plan obeys the input-rate bound (19f)"),
        "degraded": _t("boolean", "no fresh solve produced it (shifted plan, or braking)"),
        "states": {
            "type": "array",
            "items": _POINT,
            "description": "predicted states of steps step..step+H (states[0] measured)",
        },
        "inputs": {
            "type": "array",
            "items": _INPUT,
            "description": "accelerations over the steps step..step+H-1",
        },
    },
    "required": ["key", "bytes", "sender", "seq", "step", "sent_at", "states", "inputs"],
}

CONTROL: dict[str, Any] = {
    "title": "fleet.Control",
    "description": "A control message on ctl/** (start, stop, fault, hang; docs/protocol.md)",
    "type": "object",
    "properties": {
        "key": _t("string", "the Zenoh key it arrived on"),
        "bytes": _t("integer", "length of the raw msgpack payload"),
        "kind": _t("string", "start, stop, fault or hang"),
        "run_id": _t("string", "the run the orchestrator gave the vehicles"),
        "epoch": _t("number", "start: wall s (Unix time) of step 0"),
        "reason": _t("string", "stop: why"),
        "vehicle": _t("integer", "fault, hang: the vehicle addressed"),
        "channel": _t("string", "fault: fast or slow"),
        "action": _t("string", "fault: fail, restore or degrade"),
        "latency": _t(_NUM, "fault degrade: s"),
        "loss": _t(_NUM, "fault degrade: probability"),
        "duplicate": _t(_NUM, "fault degrade: probability"),
        "reorder": _t(_NUM, "fault degrade: probability"),
    },
    "required": ["key", "bytes", "kind"],
}

EVENT: dict[str, Any] = {
    "title": "fleet.Event",
    "description": (
        "A row of events.jsonl (injected faults, process events) or a change in a vehicle's"
        " telemetry (kind mode or detection, source telemetry)"
    ),
    "type": "object",
    "properties": {
        "t": _t("number", "s, shared time axis"),
        "kind": _t("string", "fail_fast, restore_slow, kill, restart, alive, exit, mode..."),
        "vehicle": _t(_INT, "the vehicle concerned"),
        "source": _t("string", "script, key, telemetry (absent: the runner's own event)"),
        "skipped": _t("boolean", "the injection did not fit and was not carried out"),
        "step": _t("integer", "mode, detection: the telemetry row's step"),
        "mode": _t("string", "mode: the new mode"),
        "previous": _t("string", "mode: the mode before"),
        "faulty_neighbours": {"type": "array", "items": {"type": "integer"}, "description": "V_F"},
        "lost_neighbours": {"type": "array", "items": {"type": "integer"}},
        "fast_ok": _t("boolean", "detection: own fast channel believed healthy"),
        "pid": _t(_INT, "exit: the process"),
        "returncode": _t(_INT, "exit: its return code (< 0: killed by a signal)"),
        "signal": _t(_INT, "exit: the signal that ended it"),
        "last_step": _t(_INT, "exit: the last step it reported"),
    },
    "required": ["t", "kind"],
}

UNDECODABLE: dict[str, Any] = {
    "title": "fleet.Undecodable",
    "description": "A sample on a recorded key that the codec refused (bus.codec.decode)",
    "type": "object",
    "properties": {
        "key": _t("string", "the Zenoh key it arrived on"),
        "bytes": _t("integer", "length of the raw payload"),
        "reason": _t("string", "bus.codec.RejectReason value"),
        "detail": _t("string", "the codec's message"),
    },
    "required": ["key", "bytes", "reason"],
}

SCHEMAS: dict[str, dict[str, Any]] = {
    s["title"]: s for s in (TELEMETRY, PLAN, CONTROL, EVENT, UNDECODABLE)
}
"""Schema name -> JSON schema."""


def schema_bytes(name: str) -> bytes:
    """The schema ``name`` of :data:`SCHEMAS` as the bytes of an MCAP schema record."""
    return json.dumps(SCHEMAS[name], sort_keys=True).encode("utf-8")
