"""Raw bus samples as recording entries: a plan or a control message decoded to JSON.

Pure: a sample (its key, payload and length on arrival) goes through :func:`bus.codec.decode`
(which trusts nothing) and becomes one :class:`Entry` on the topic of its key
(:mod:`orchestrator.recording_schemas`): a plan on ``/vehicle/<id>/plan/<channel>`` (the id of
the key, whatever the message's sender says), a control message on ``/control``, anything the
codec refuses or of another kind on ``/bus/undecodable``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum
from typing import Any

from bus.codec import DecodeError, decode
from bus.messages import Channel, FaultCmd, HangCmd, PlanMsg, StartMsg, StopMsg
from orchestrator.recording_schemas import CONTROL_TOPIC, UNDECODABLE_TOPIC, plan_topic

__all__ = ["Entry", "control_entry", "plan_entry"]

_CONTROL_KINDS: dict[type, str] = {
    StartMsg: "start",
    StopMsg: "stop",
    FaultCmd: "fault",
    HangCmd: "hang",
}


@dataclass(frozen=True, slots=True)
class Entry:
    """One message of the recording: where, under which schema, and the sender's stamp
    (``sent_at``, s on the shared time axis; None when the message has none)."""

    topic: str
    schema: str
    message: dict[str, Any]
    sent_at: float | None = None
    sequence: int | None = None


def _undecodable(key: str, size: int, reason: str, detail: str) -> Entry:
    message = {"key": key, "bytes": size, "reason": reason, "detail": detail}
    return Entry(UNDECODABLE_TOPIC, "fleet.Undecodable", message)


def _decoded(key: str, payload: bytes, size: int) -> object | Entry:
    try:
        return decode(payload)
    except DecodeError as exc:
        return _undecodable(key, size, exc.reason.value, exc.detail)


def plan_entry(vehicle: int, channel: Channel, key: str, payload: bytes, size: int) -> Entry:
    """The entry of a sample on vehicle ``vehicle``'s plan key of ``channel``; ``size`` is
    the payload's length on arrival (``payload`` may be its clipped head)."""
    msg = _decoded(key, payload, size)
    if isinstance(msg, Entry):
        return msg
    if not isinstance(msg, PlanMsg):
        return _undecodable(key, size, "kind", f"{type(msg).__name__} on a plan key")
    states = [dict(zip(("px", "py", "vx", "vy"), row, strict=True)) for row in msg.states.tolist()]
    inputs = [dict(zip(("ux", "uy"), row, strict=True)) for row in msg.inputs.tolist()]
    message = {
        "key": key,
        "bytes": size,
        "sender": msg.sender,
        "boot": msg.boot,
        "seq": msg.seq,
        "step": msg.step,
        "sent_at": msg.sent_at,
        "mode": msg.mode.value,
        "rate_limited": msg.rate_limited,
        "degraded": msg.degraded,
        "states": states,
        "inputs": inputs,
    }
    return Entry(plan_topic(vehicle, channel), "fleet.Plan", message, msg.sent_at, msg.seq)


def control_entry(key: str, payload: bytes, size: int) -> Entry:
    """The entry of a sample on a control key (``ctl/**``)."""
    msg = _decoded(key, payload, size)
    if isinstance(msg, Entry):
        return msg
    kind = _CONTROL_KINDS.get(type(msg))
    if kind is None or not dataclasses.is_dataclass(msg):
        return _undecodable(key, size, "kind", f"{type(msg).__name__} on a control key")
    message: dict[str, Any] = {"key": key, "bytes": size, "kind": kind}
    for f in dataclasses.fields(msg):
        value = getattr(msg, f.name)
        message[f.name] = value.value if isinstance(value, Enum) else value
    return Entry(CONTROL_TOPIC, "fleet.Control", message)
