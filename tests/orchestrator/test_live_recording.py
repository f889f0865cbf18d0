"""Tests for the live recording's producers and writer thread (orchestrator/live_recording.py),
fed by hand: what the Zenoh callbacks and the main loop hand over ends up in recording.mcap,
stamped, on its topics, and a spent budget drops and counts instead of blocking."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from agents.scenario import load_scenario
from bus.codec import encode
from bus.keys import KeyBuilder
from bus.messages import Channel, PlanMsg, StartMsg, TelemetryMsg, VehicleMode
from orchestrator.fleet_state import FleetState
from orchestrator.inbox import DEFAULT_MAX_COUNT
from orchestrator.live_context import LiveClock, LiveEvents, LiveOptions, RunContext
from orchestrator.live_recording import LiveRecording
from orchestrator.recording import read_messages, seconds_ns
from orchestrator.supervisor import Supervisor
from tests.helpers import wait_until
from tests.recording_support import read_recording

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"
KEYS = KeyBuilder("rec")
EPOCH = 1_700_000_000.25  # wall s of step 0


@pytest.fixture
def ctx(tmp_path: Path) -> RunContext:
    scenario = load_scenario(PAPER)
    clock = LiveClock(speed=2.0)
    clock.epoch = EPOCH
    return RunContext(
        scenario,
        dataclasses.replace(LiveOptions(PAPER), speed=2.0, record=True),
        KEYS,
        "run-1",
        FleetState.from_scenario(scenario),
        Supervisor(),
        clock,
        LiveEvents(tmp_path / "events.jsonl"),
        frozenset(),
    )


class FakeTransport:
    """What LiveRecording.subscribe needs of a transport: the handlers by key expression."""

    def __init__(self) -> None:
        self.handlers: dict[str, Callable[[str, bytes], None]] = {}

    def subscribe(self, key_expr: str, handler: Callable[[str, bytes], None]) -> None:
        self.handlers[key_expr] = handler


def _plan(sender: int, seq: int) -> bytes:
    states = np.zeros((21, 4))
    states[:, 0] = sender
    msg = PlanMsg(sender, 5, seq, seq - 1, 0.5 * seq, states, np.zeros((20, 2)))
    return encode(msg)


def _row(sender: int, step: int, mode: VehicleMode = VehicleMode.NORMAL) -> TelemetryMsg:
    return TelemetryMsg(
        sender, 5, step, step * 0.1, np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.5, 0.25]), mode,
        (2,) if mode != VehicleMode.NORMAL else (), (), {2: 1}, 3.5, "solved", True, True, 0, 0,
        counters={"sent": step + 1, "received": step},
    )  # fmt: skip


def test_samples_rows_and_events_reach_their_topics_stamped(
    ctx: RunContext, tmp_path: Path
) -> None:
    path = tmp_path / "recording.mcap"
    rec = LiveRecording(path, ctx)
    bus = FakeTransport()
    rec.subscribe(bus)  # type: ignore[arg-type]
    assert set(bus.handlers) == {
        KEYS.plans(Channel.FAST), KEYS.plans(Channel.SLOW), KEYS.ctl_all(),
    }  # fmt: skip
    fast, slow = bus.handlers[KEYS.plans(Channel.FAST)], bus.handlers[KEYS.plans(Channel.SLOW)]
    control = bus.handlers[KEYS.ctl_all()]
    fast(KEYS.plan(1, Channel.FAST), _plan(1, 1))
    slow(KEYS.plan(1, Channel.SLOW), _plan(1, 1))
    slow(KEYS.plan(3, Channel.SLOW), b"garbage")
    fast(KEYS.plan(99, Channel.FAST), _plan(99, 1))  # no such vehicle
    control(KEYS.ctl("start"), encode(StartMsg(EPOCH, "run-1")))
    # the writer thread flushes by itself: the file is readable before close()
    wait_until(lambda: len(read_messages(path)[0]) == 4, timeout=10.0, interval=0.05)
    rec.telemetry(_row(2, 0), received_ns=seconds_ns(EPOCH) + 7)
    rec.telemetry(_row(2, 1, VehicleMode.NEIGHBOUR_FAULTY), received_ns=seconds_ns(EPOCH) + 9)
    ctx.events.tap = rec.event
    ctx.events.add({"t": 0.5, "kind": "fail_fast", "vehicle": 2, "source": "key"})
    rec.close()
    ctx.events.close()

    got = read_recording(path)
    assert got.counts() == {
        "/vehicle/1/plan/fast": 1, "/vehicle/1/plan/slow": 1, "/bus/undecodable": 1,
        "/control": 1, "/vehicle/2/telemetry": 2, "/events": 3,
    }  # fmt: skip
    # a plan's publish time is its sender's stamp: sent_at (s of the shared axis) / speed
    assert got.publish_times["/vehicle/1/plan/fast"] == [seconds_ns(EPOCH + 0.5 / 2.0)]
    assert got.sequences["/vehicle/1/plan/slow"] == [1]
    assert got.messages["/bus/undecodable"][0]["key"] == KEYS.plan(3, Channel.SLOW)
    assert got.messages["/control"][0]["epoch"] == EPOCH
    # a telemetry row: received when the inbox stamped it, sent at its step's time
    assert got.log_times["/vehicle/2/telemetry"] == [seconds_ns(EPOCH) + 7, seconds_ns(EPOCH) + 9]
    assert got.publish_times["/vehicle/2/telemetry"][1] == seconds_ns(EPOCH + 0.1 / 2.0)
    assert got.messages["/vehicle/2/telemetry"][1]["plans_sent"] == 2
    kinds = [(e["kind"], e.get("source")) for e in got.messages["/events"]]
    assert sorted(kinds) == [
        ("detection", "telemetry"),
        ("fail_fast", "key"),
        ("mode", "telemetry"),
    ]
    stats = rec.stats()
    assert stats["foreign"] == 1 and stats["dropped"] == 0 and stats["failure"] is None
    assert stats["messages"] == dict(sorted(got.counts().items()))
    assert got.metadata["run_end"]["epoch_ns"] == str(seconds_ns(EPOCH))
    assert got.metadata["run"]["clock"].startswith("wall clock: ns since the Unix epoch")


def test_a_flood_on_one_key_is_dropped_and_counted_never_queued(
    ctx: RunContext, tmp_path: Path
) -> None:
    rec = LiveRecording(tmp_path / "recording.mcap", ctx)  # writer thread not started
    payload = _plan(1, 1)
    for _ in range(DEFAULT_MAX_COUNT + 10):
        rec._on_plan(KEYS.plan(1, Channel.FAST), payload)
    rec._on_plan(KEYS.plan(3, Channel.FAST), _plan(3, 1))  # another vehicle's budget: kept
    rec.close()
    got = read_recording(tmp_path / "recording.mcap")
    assert got.counts() == {"/vehicle/1/plan/fast": DEFAULT_MAX_COUNT, "/vehicle/3/plan/fast": 1}
    assert rec.stats()["dropped"] == 10
