"""The vehicles of a simulated run (:func:`orchestrator.sim.run_sim`): their nodes, channels on
one in-memory bus and plants, and what the fault script does to their processes.

Process faults, from their first step on: ``kill`` -- the vehicle stops (no control, no plans,
no telemetry) and its plant coasts with zero input (a dead computer: motors off); ``restart``
-- a new node with a new boot (and fresh channels) starts from that coasted state; ``hang`` --
the node stops for good while its actuator runs (:class:`agents.actuator.Actuator`: the held
plan for one step, then braking), with a watchdog telemetry row per step; ``stop`` / ``cont``
-- the same as a hang for the interval (what the live actuator integrates on resume), then the
node runs again and its receive queue delivers what queued up meanwhile (the node's stall rule
handles it: failsafe first).
"""

from __future__ import annotations

from typing import Literal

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
from orchestrator.fault_player import ChannelChange, ProcessChange, channel_command

__all__ = ["ProcessState", "SimFleet"]

FloatArray = npt.NDArray[np.float64]
ProcessState = Literal["alive", "dead", "hung", "stopped"]


class SimFleet:
    """Every vehicle of ``scenario`` on simulated time: ``now`` is the clock their channels
    read (s), ``states[vid]`` the plant state ``[px, py, vx, vy]`` (m, m/s, world frame)."""

    def __init__(self, scenario: Scenario) -> None:
        self.ids = scenario.vehicle_ids
        self.now = 0.0
        self._keys = KeyBuilder(f"sim{scenario.seed}")
        self._bus = InMemoryBus()
        self._fast, self._slow = channel_params(scenario)
        self._root = np.random.default_rng(scenario.seed)
        rngs = self._root.spawn(len(self.ids))
        self.channels: dict[int, DualChannel] = {}
        self.nodes: dict[int, VehicleNode] = {}
        self.states: dict[int, FloatArray] = {}
        for n, vid in enumerate(self.ids):
            mission = mission_for(scenario, vid)
            self.channels[vid] = self._channel(vid, mission.neighbours, rngs[n])
            self.nodes[vid] = VehicleNode(mission, boot=1000 + vid)
            self.states[vid] = mission.initial_state()
        self.process: dict[int, ProcessState] = dict.fromkeys(self.ids, "alive")
        self.actuators = {vid: Actuator(self.nodes[vid].mission.model) for vid in self.ids}
        self.last_rows: dict[int, TelemetryMsg] = {}
        self.retired: list[tuple[DualChannel, VehicleNode]] = []  # ended by a restart
        self._before_stop: dict[int, ProcessState] = {}

    def _channel(
        self, vid: int, neighbours: tuple[int, ...], rng: np.random.Generator
    ) -> DualChannel:
        return DualChannel(
            self._bus.transport(),
            self._keys,
            vid,
            neighbours,
            self._fast,
            self._slow,
            lambda: self.now,
            rng,
        )

    # ---- the fault script ----------------------------------------------------------------

    def apply(self, action: ChannelChange | ProcessChange) -> None:
        """One action of the fault script, at ``now``."""
        vid = action.vehicle
        if isinstance(action, ChannelChange):
            self.channels[vid].apply(channel_command(action))
        elif action.action == ProcessAction.KILL:
            self.process[vid] = "dead"
            self.channels[vid].close()
            self._report_presence(vid, present=False)  # its token is withdrawn
        elif action.action == ProcessAction.STOP:
            self._before_stop[vid] = self.process[vid]
            self.process[vid] = "stopped"
        elif action.action == ProcessAction.CONT:
            self.process[vid] = self._before_stop.pop(vid, "alive")
        elif action.action == ProcessAction.HANG:
            self.process[vid] = "hung"
        elif action.action == ProcessAction.RESTART:
            self._restart(vid)

    def _restart(self, vid: int) -> None:
        self.retired.append((self.channels[vid], self.nodes[vid]))
        mission = self.nodes[vid].mission
        self.channels[vid] = self._channel(vid, mission.neighbours, self._root.spawn(1)[0])
        boot = 1000 * (len(self.retired) + 1) + vid
        self.nodes[vid] = VehicleNode(mission, boot=boot, start=self.now)
        self.actuators[vid] = Actuator(mission.model)
        self.last_rows.pop(vid, None)
        self.process[vid] = "alive"
        self._report_presence(vid, present=True)  # its new token appears

    def _report_presence(self, vid: int, *, present: bool) -> None:
        """What the live transport's liveliness tokens tell the other vehicles when the
        process of ``vid`` dies (withdrawn at once: its socket closes) or starts again."""
        for other, node in self.nodes.items():
            if other != vid:
                node.on_presence(vid, present, self.now)

    # ---- one step ------------------------------------------------------------------------

    def running(self) -> list[int]:
        """The vehicles whose control loop runs this step."""
        return [vid for vid in self.ids if self.process[vid] == "alive"]

    def receive(self, k: int) -> None:
        """Step ``k`` begins: every running node takes what its channels release by ``now``."""
        for vid in self.running():
            self.nodes[vid].begin_step(k, self.now)
            for rx in self.channels[vid].poll():
                self.nodes[vid].on_payload(rx.channel, rx.sender, rx.payload, rx.released_at)

    def control(self, k: int, running: list[int]) -> list[StepOutput]:
        """Every running node solves (none sees another's step-``k`` plan), then all plans are
        published and each plant integrates its applied input over ``[t_k, t_k+1)``."""
        outputs = [self.nodes[vid].control(k, self.now, self.states[vid]) for vid in running]
        for vid, out in zip(running, outputs, strict=True):
            self.channels[vid].send(encode(out.plan))
            self.actuators[vid].command(k, out.decision.inputs)
            self.states[vid] = self.nodes[vid].mission.model.step(
                self.states[vid], out.decision.applied
            )
            self.last_rows[vid] = out.telemetry
        return outputs

    def idle(self, k: int) -> list[TelemetryMsg]:
        """The plants of vehicles whose loop does not run: a dead one coasts (motors off), a
        hung or stopped one flies its actuator's input; returns their watchdog rows."""
        rows = []
        for vid in self.ids:
            model = self.nodes[vid].mission.model
            if self.process[vid] == "dead":
                self.states[vid] = model.A @ self.states[vid]
            elif self.process[vid] in ("hung", "stopped"):
                act = self.actuators[vid]
                u, source = act.input_for(k, self.states[vid])
                row = watchdog_row(
                    self.last_rows.get(vid),
                    vid=vid,
                    boot=self.nodes[vid].boot,
                    k=k,
                    t=self.now,
                    x=self.states[vid],
                    u=u,
                    source=source,
                    actuator=act,
                    deadline_misses=act.watchdog_steps,
                )
                self.last_rows[vid] = row
                rows.append(row)
                self.states[vid] = model.step(self.states[vid], u)
        return rows

    # ---- the end -------------------------------------------------------------------------

    def close(self) -> tuple[dict[str, int], dict[str, int]]:
        """Close every channel (retired incarnations included); returns the run's message
        counts (sent, received, rejected) and its rejects by reason."""
        sent = received = rejected = 0
        by_reason: dict[str, int] = {}
        for ch, node in [*self.retired, *((self.channels[v], self.nodes[v]) for v in self.ids)]:
            st = ch.stats()
            sent += st[Channel.FAST].sent + st[Channel.SLOW].sent
            received += node.received
            for reason, count in node.rejected.items():
                by_reason[reason] = by_reason.get(reason, 0) + count
                rejected += count
            ch.close()
        messages = {"sent": sent, "received": received, "rejected": rejected}
        return messages, dict(sorted(by_reason.items()))
