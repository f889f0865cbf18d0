"""Fault injection into a live fleet: the fault script's actions as they fall due on the
shared time axis (:class:`orchestrator.fault_player.FaultPlayer`) and the dashboard's keys.

Channel actions go to the vehicle as :class:`bus.messages.FaultCmd` on its fault key. Process
actions: ``kill`` SIGKILLs the vehicle's process group through the supervisor, ``stop`` /
``cont`` send SIGSTOP / SIGCONT, ``hang`` sends the vehicle a :class:`bus.messages.HangCmd`
(its control loop blocks; process, session and actuator stay alive), ``restart`` spawns a
killed vehicle again from its last telemetry (it coasts from there: the same zero-input drift
the ground truth gives a dead vehicle). An action that does not fit (a process fault on an
external vehicle, other than ``hang``; a kill of a vehicle not running, a restart of one
running) is skipped, logged and recorded with ``skipped``.
"""

from __future__ import annotations

import signal

from agents.scenario import ProcessAction
from bus.codec import encode
from bus.messages import Channel, FaultAction
from bus.zenoh_transport import ZenohTransport
from orchestrator.fault_player import (
    ChannelChange,
    FaultPlayer,
    FaultStep,
    ProcessChange,
    channel_command,
    hang_command,
)
from orchestrator.fleet_state import ProcessState
from orchestrator.live_context import RunContext
from orchestrator.live_intake import LiveIntake
from orchestrator.live_spawn import VehicleLauncher

_DONE = {
    ProcessAction.KILL: "killed (SIGKILL)",
    ProcessAction.STOP: "stopped (SIGSTOP)",
    ProcessAction.CONT: "resumed (SIGCONT)",
    ProcessAction.HANG: "control loop hung",
    ProcessAction.RESTART: "restarted",
}


class FaultInjector:
    """Carries out the faults of one run (see the module docstring). ``stopped`` holds the
    vehicles SIGSTOPped and not yet SIGCONTed."""

    def __init__(
        self,
        ctx: RunContext,
        transport: ZenohTransport,
        launcher: VehicleLauncher,
        intake: LiveIntake,
        script: FaultPlayer,
    ) -> None:
        self.ctx = ctx
        self.transport = transport
        self.launcher = launcher
        self.intake = intake
        self.script = script
        self.stopped: set[int] = set()
        self._channel_down: dict[tuple[int, Channel], bool] = {}

    def play_due(self, t: float) -> None:
        """Carry out the script's actions due at ``t`` (s on the shared time axis)."""
        for action in self.script.at_time(t):
            self._play(action, t)

    def _play(self, action: FaultStep, t: float) -> None:
        if isinstance(action, ProcessChange):
            self.process_fault(action.vehicle, action.action, "script")
        elif action.action != FaultAction.DEGRADE:
            failed = action.action == FaultAction.FAIL
            self.set_channel(action.vehicle, action.channel, failed, "script")
        else:
            command = channel_command(action, self.ctx.run_id)
            self.transport.publish(self.ctx.keys.fault(action.vehicle), encode(command))
            what = f"vehicle {action.vehicle} {action.channel.value} degraded"
            self.ctx.state.log(t, "inject", f"script: {what}")
            self.ctx.events.add(
                {
                    "t": round(t, 6),
                    "kind": action.kind,
                    "vehicle": action.vehicle,
                    "source": "script",
                }
            )

    def set_channel(self, vid: int, channel: Channel, failed: bool, source: str) -> None:
        """Fail (``failed``) or restore ``channel`` of vehicle ``vid`` now."""
        ctx = self.ctx
        action = FaultAction.FAIL if failed else FaultAction.RESTORE
        t = ctx.now()
        change = ChannelChange(t, vid, channel, action)
        self.transport.publish(ctx.keys.fault(vid), encode(channel_command(change, ctx.run_id)))
        self._channel_down[(vid, channel)] = failed
        ctx.state.set_channel(vid, channel, failed, t)  # logs the injection
        ctx.events.add({"t": round(t, 6), "kind": change.kind, "vehicle": vid, "source": source})

    def toggle_channel(self, vid: int, channel: Channel) -> None:
        """The dashboard key: fail ``channel`` of ``vid``, or restore it when it is failed."""
        self.set_channel(vid, channel, not self._channel_down.get((vid, channel), False), "key")

    def kill_or_restart(self, vid: int) -> None:
        """The dashboard key: kill vehicle ``vid`` when it runs, else restart it."""
        running = self.ctx.running(vid)
        self.process_fault(vid, ProcessAction.KILL if running else ProcessAction.RESTART, "key")

    def process_fault(self, vid: int, action: ProcessAction, source: str) -> None:
        """Carry out a process fault on vehicle ``vid`` now (``source``: "script" or "key")."""
        ctx = self.ctx
        t = ctx.now()
        running = ctx.running(vid)
        done = True
        if vid in ctx.external and action != ProcessAction.HANG:
            done = False  # not our process: only the bus reaches it
        elif action == ProcessAction.RESTART:
            if running:
                done = False
            else:
                self.stopped.discard(vid)
                resume = self.intake.last_state.get(vid)
                self.launcher.spawn(vid, epoch=ctx.clock.epoch, resume=resume)
                ctx.state.set_process(vid, ProcessState.RESTARTING, t)
        elif not running:
            done = False
        elif action == ProcessAction.KILL:
            ctx.supervisor.kill(vid, signal.SIGKILL)
            self.stopped.discard(vid)
        elif action == ProcessAction.STOP:
            ctx.supervisor.signal(vid, signal.SIGSTOP)
            self.stopped.add(vid)
        elif action == ProcessAction.CONT:
            ctx.supervisor.signal(vid, signal.SIGCONT)
            self.stopped.discard(vid)
        else:
            self.transport.publish(ctx.keys.fault(vid), encode(hang_command(vid, ctx.run_id)))
        if done:
            ctx.state.log(t, "inject", f"{source}: vehicle {vid} {_DONE[action]}")
        else:
            state = "running" if running else "not running"
            if vid in ctx.external:
                state = "external (not our process)"
            ctx.state.log(t, "inject", f"{source}: vehicle {vid} {state}: {action.value} skipped")
        event: dict[str, object] = {
            "t": round(t, 6),
            "kind": action.value,
            "vehicle": vid,
            "source": source,
        }
        if not done:
            event["skipped"] = True
        ctx.events.add(event)

    def resume_stopped(self) -> None:
        """SIGCONT every stopped vehicle (a stopped process cannot obey the stop command)."""
        for vid in sorted(self.stopped):
            self.ctx.supervisor.signal(vid, signal.SIGCONT)
        self.stopped.clear()
