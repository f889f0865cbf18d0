"""Tests for raw bus samples as recording entries (orchestrator/recording_bus.py)."""

from __future__ import annotations

import numpy as np

from bus.codec import encode
from bus.messages import Channel, FaultAction, FaultCmd, PlanMsg, StartMsg, VehicleMode
from orchestrator.recording_bus import control_entry, plan_entry
from orchestrator.recording_schemas import SCHEMAS
from tests.recording_support import schema_problems

KEY = "fleet/ns/v/2/slow"


def _plan(sender: int = 2) -> PlanMsg:
    states = np.arange(12, dtype=np.float64).reshape(3, 4)
    inputs = np.array([[0.5, -0.5], [1.0, -1.0]])
    return PlanMsg(sender, 77, 9, 8, 0.815, states, inputs, VehicleMode.NEIGHBOUR_FAULTY)


def test_a_plan_becomes_its_fields_and_the_arrays_as_named_points() -> None:
    payload = encode(_plan())
    entry = plan_entry(2, Channel.SLOW, KEY, payload, len(payload))
    assert (entry.topic, entry.schema) == ("/vehicle/2/plan/slow", "fleet.Plan")
    assert (entry.sent_at, entry.sequence) == (0.815, 9)
    msg = entry.message
    assert (msg["key"], msg["bytes"], msg["sender"], msg["boot"]) == (KEY, len(payload), 2, 77)
    assert (msg["seq"], msg["step"], msg["mode"]) == (9, 8, "neighbour_faulty")
    assert msg["states"][1] == {"px": 4.0, "py": 5.0, "vx": 6.0, "vy": 7.0}
    assert msg["inputs"] == [{"ux": 0.5, "uy": -0.5}, {"ux": 1.0, "uy": -1.0}]
    assert schema_problems(msg, SCHEMAS["fleet.Plan"]) == []


def test_the_key_names_the_topic_whatever_the_sender_claims() -> None:
    payload = encode(_plan(sender=3))
    entry = plan_entry(2, Channel.FAST, "fleet/ns/v/2/fast", payload, len(payload))
    assert entry.topic == "/vehicle/2/plan/fast" and entry.message["sender"] == 3


def test_what_the_codec_refuses_or_does_not_belong_goes_to_undecodable() -> None:
    garbage = plan_entry(2, Channel.SLOW, KEY, b"\xc1nonsense", 9)
    assert garbage.topic == "/bus/undecodable" and garbage.message["reason"] == "malformed"
    clipped = plan_entry(2, Channel.SLOW, KEY, b"\x00" * 10, 1 << 20)
    assert clipped.message["bytes"] == 1 << 20
    start = encode(StartMsg(1.7e9, "run"))
    wrong = plan_entry(2, Channel.SLOW, KEY, start, len(start))
    assert wrong.topic == "/bus/undecodable" and wrong.message["reason"] == "kind"
    plan = encode(_plan())
    assert control_entry("fleet/ns/ctl/start", plan, len(plan)).message["reason"] == "kind"
    for entry in (garbage, clipped, wrong):
        assert entry.schema == "fleet.Undecodable"
        assert schema_problems(entry.message, SCHEMAS["fleet.Undecodable"]) == []


def test_control_messages_carry_their_kind_and_fields() -> None:
    payload = encode(StartMsg(1.7e9, "run"))
    start = control_entry("fleet/ns/ctl/start", payload, len(payload))
    assert start.topic == "/control" and start.sent_at is None
    assert start.message == {
        "key": "fleet/ns/ctl/start", "bytes": len(payload), "kind": "start", "epoch": 1.7e9,
        "run_id": "run",
    }  # fmt: skip
    payload = encode(FaultCmd(2, Channel.FAST, FaultAction.FAIL, run_id="run"))
    fault = control_entry("fleet/ns/ctl/fault/2", payload, len(payload)).message
    assert (fault["kind"], fault["vehicle"], fault["channel"], fault["action"]) == (
        "fault", 2, "fast", "fail",
    )  # fmt: skip
    for msg in (start.message, fault):
        assert schema_problems(msg, SCHEMAS["fleet.Control"]) == []
