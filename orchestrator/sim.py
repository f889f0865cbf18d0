"""The simulated-time runner: all vehicles in one process, in lockstep, deterministic.

Each step ``k`` at ``t_k = k dt``: scripted faults due by ``t_k`` are applied to the channels;
every vehicle takes the payloads its channels release by ``t_k``; then every vehicle solves
(none sees another's step-``k`` plan: the one-step delay of the paper's Remark 1); then all
plans are published and every plant integrates its applied input over ``[t_k, t_k+1)``.
The vehicle code is exactly the live code; only the transport (in-memory) and the clock
(simulated) differ.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.mission import channel_params, mission_for
from agents.vehicle import StepOutput, VehicleNode
from bus.channel import DualChannel
from bus.codec import encode
from bus.keys import KeyBuilder
from bus.memory import InMemoryBus
from bus.messages import Channel, TelemetryMsg
from orchestrator.scenario import Scenario

FloatArray = npt.NDArray[np.float64]


@dataclass
class RunRecord:
    """Everything a run produced, for metrics and result files."""

    scenario: Scenario
    mode: str  # "sim" or "live"
    ids: tuple[int, ...]
    times: FloatArray  # (T,) s, step times plus the final time
    positions: FloatArray  # (T, N, 2) true positions, m
    telemetry: list[TelemetryMsg] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)  # per telemetry row: P1/P3/fallback/...
    messages: dict[str, int] = field(default_factory=dict)
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    events: list[dict[str, object]] = field(default_factory=list)


def run_sim(
    scenario: Scenario, on_step: Callable[[int, list[StepOutput]], None] | None = None
) -> RunRecord:
    """Run ``scenario`` on simulated time; deterministic for a given scenario (and its seed)."""
    wall0 = time.perf_counter()
    dt = scenario.timing.dt
    ids = scenario.vehicle_ids
    keys = KeyBuilder(f"sim{scenario.seed}")
    bus = InMemoryBus()
    now = 0.0

    def clock() -> float:
        return now

    fast, slow = channel_params(scenario)
    root = np.random.default_rng(scenario.seed)
    rngs = root.spawn(len(ids))
    channels: dict[int, DualChannel] = {}
    nodes: dict[int, VehicleNode] = {}
    states: dict[int, FloatArray] = {}
    for n, vid in enumerate(ids):
        mission = mission_for(scenario, vid)
        channels[vid] = DualChannel(
            bus.transport(), keys, vid, mission.neighbours, fast, slow, clock, rngs[n]
        )
        nodes[vid] = VehicleNode(mission, boot=1000 + vid)
        states[vid] = mission.initial_state()

    steps = scenario.steps
    positions = np.empty((steps + 1, len(ids), 2))
    times = np.arange(steps + 1, dtype=np.float64) * dt
    record = RunRecord(scenario, "sim", ids, times, positions)
    pending = list(scenario.faults)
    for k in range(steps):
        now = k * dt
        while pending and scenario.first_step_at(pending[0].at) <= k:
            ev = pending.pop(0)
            channels[ev.vehicle].apply(ev.to_command())
            record.events.append(
                {"t": now, "kind": f"{ev.action.value}_{ev.channel.value}", "vehicle": ev.vehicle}
            )
        for n, vid in enumerate(ids):
            positions[k, n] = states[vid][:2]
            for rx in channels[vid].poll():
                nodes[vid].on_payload(rx.channel, rx.sender, rx.payload, rx.released_at)
        outputs = [nodes[vid].control(k, now, states[vid]) for vid in ids]
        for vid, out in zip(ids, outputs, strict=True):
            channels[vid].send(encode(out.plan))
            model = nodes[vid].mission.model
            states[vid] = model.step(states[vid], out.decision.applied)
            record.telemetry.append(out.telemetry)
            record.problems.append(out.decision.problem.value)
        if on_step is not None:
            on_step(k, outputs)
    for n, vid in enumerate(ids):
        positions[steps, n] = states[vid][:2]

    sent = received = rejected = 0
    by_reason: dict[str, int] = {}
    for vid in ids:
        st = channels[vid].stats()
        sent += st[Channel.FAST].sent + st[Channel.SLOW].sent
        received += nodes[vid].received
        for reason, count in nodes[vid].rejected.items():
            by_reason[reason] = by_reason.get(reason, 0) + count
            rejected += count
        channels[vid].close()
    record.messages = {"sent": sent, "received": received, "rejected": rejected}
    record.rejected_by_reason = dict(sorted(by_reason.items()))
    record.wall_s = time.perf_counter() - wall0
    return record
