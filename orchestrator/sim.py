"""The simulated-time runner: all vehicles in one process, in lockstep, deterministic.

Each step ``k`` at ``t_k = k dt``: the fault script's actions due at ``k``
(:class:`orchestrator.fault_player.FaultPlayer`) are applied to the channels and processes;
every vehicle takes the payloads its channels release by ``t_k``; then every vehicle solves
(none sees another's step-``k`` plan: the one-step delay of the paper's Remark 1); then all
plans are published and every plant integrates its applied input over ``[t_k, t_k+1)``.
The vehicle code is exactly the live code; only the transport (in-memory) and the clock
(simulated) differ.

Process faults of the script (``Scenario.process_faults``), from their first step on: ``kill``
-- the vehicle stops (no control, no plans, no telemetry) and its plant coasts with zero input
(a dead computer: motors off); ``restart`` -- a new node with a new boot (and fresh channels)
starts from that coasted state; ``hang`` -- the node stops for good while its actuator runs
(:class:`agents.actuator.Actuator`: the held plan for one step, then braking), with a watchdog
telemetry row per step; ``stop`` / ``cont`` -- the same as a hang for the interval (what the
live actuator integrates on resume), then the node runs again and its receive queue delivers
what queued up meanwhile (the node's stall rule handles it: failsafe first).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.actuator import Actuator, watchdog_row
from agents.mission import channel_params, mission_for
from agents.scenario import ProcessAction, Scenario
from agents.vehicle import StepOutput, VehicleNode
from bus.channel import DualChannel
from bus.codec import encode
from bus.keys import KeyBuilder
from bus.memory import InMemoryBus
from bus.messages import Channel, TelemetryMsg
from orchestrator.fault_player import ChannelChange, FaultPlayer, channel_command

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


def _report_presence(nodes: dict[int, VehicleNode], vid: int, *, present: bool, now: float) -> None:
    """What the live transport's liveliness tokens tell the other vehicles when the process
    of ``vid`` dies (withdrawn at once: its socket closes) or starts again."""
    for other, node in nodes.items():
        if other != vid:
            node.on_presence(vid, present, now)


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
    script = FaultPlayer.of(scenario)
    # process faults: what each vehicle's process is, its actuator, its last telemetry row
    process = dict.fromkeys(ids, "alive")  # alive | dead | hung | stopped
    actuators = {vid: Actuator(nodes[vid].mission.model) for vid in ids}
    last_rows: dict[int, TelemetryMsg] = {}
    retired: list[tuple[DualChannel, VehicleNode]] = []  # incarnations ended by a restart
    before_stop: dict[int, str] = {}
    for k in range(steps):
        now = k * dt
        for action in script.at_step(k):
            vid = action.vehicle
            record.events.append({"t": now, "kind": action.kind, "vehicle": vid})
            if isinstance(action, ChannelChange):
                channels[vid].apply(channel_command(action))
            elif action.action == ProcessAction.KILL:
                process[vid] = "dead"
                channels[vid].close()
                _report_presence(nodes, vid, present=False, now=now)  # its token is withdrawn
            elif action.action == ProcessAction.STOP:
                before_stop[vid] = process[vid]
                process[vid] = "stopped"
            elif action.action == ProcessAction.CONT:
                process[vid] = before_stop.pop(vid, "alive")
            elif action.action == ProcessAction.HANG:
                process[vid] = "hung"
            elif action.action == ProcessAction.RESTART:
                retired.append((channels[vid], nodes[vid]))
                mission = nodes[vid].mission
                channels[vid] = DualChannel(
                    bus.transport(),
                    keys,
                    vid,
                    mission.neighbours,
                    fast,
                    slow,
                    clock,
                    root.spawn(1)[0],
                )
                nodes[vid] = VehicleNode(mission, boot=1000 * (len(retired) + 1) + vid, start=now)
                actuators[vid] = Actuator(mission.model)
                last_rows.pop(vid, None)
                process[vid] = "alive"
                _report_presence(nodes, vid, present=True, now=now)  # its new token appears
        running = [vid for vid in ids if process[vid] == "alive"]
        for n, vid in enumerate(ids):
            positions[k, n] = states[vid][:2]
            if process[vid] == "alive":
                nodes[vid].begin_step(k, now)
                for rx in channels[vid].poll():
                    nodes[vid].on_payload(rx.channel, rx.sender, rx.payload, rx.released_at)
        outputs = [nodes[vid].control(k, now, states[vid]) for vid in running]
        for vid, out in zip(running, outputs, strict=True):
            channels[vid].send(encode(out.plan))
            model = nodes[vid].mission.model
            actuators[vid].command(k, out.decision.inputs)
            states[vid] = model.step(states[vid], out.decision.applied)
            record.telemetry.append(out.telemetry)
            record.problems.append(out.decision.problem.value)
            last_rows[vid] = out.telemetry
        for vid in ids:
            model = nodes[vid].mission.model
            if process[vid] == "dead":
                states[vid] = model.A @ states[vid]  # motors off: it coasts
            elif process[vid] in ("hung", "stopped"):
                act = actuators[vid]
                u, source = act.input_for(k, states[vid])
                row = watchdog_row(
                    last_rows.get(vid),
                    vid=vid,
                    boot=nodes[vid].boot,
                    k=k,
                    t=now,
                    x=states[vid],
                    u=u,
                    source=source,
                    actuator=act,
                    deadline_misses=act.watchdog_steps,
                )
                last_rows[vid] = row
                record.telemetry.append(row)
                record.problems.append(row.problem)
                states[vid] = model.step(states[vid], u)
        if on_step is not None:
            on_step(k, outputs)
    for n, vid in enumerate(ids):
        positions[steps, n] = states[vid][:2]

    sent = received = rejected = 0
    by_reason: dict[str, int] = {}
    for ch, node in [*retired, *((channels[vid], nodes[vid]) for vid in ids)]:
        st = ch.stats()
        sent += st[Channel.FAST].sent + st[Channel.SLOW].sent
        received += node.received
        for reason, count in node.rejected.items():
            by_reason[reason] = by_reason.get(reason, 0) + count
            rejected += count
        ch.close()
    record.messages = {"sent": sent, "received": received, "rejected": rejected}
    record.rejected_by_reason = dict(sorted(by_reason.items()))
    record.wall_s = time.perf_counter() - wall0
    return record
