"""What a live run receives: the vehicles' telemetry and their liveliness tokens.

Untrusted input: every Zenoh handler hands over through a bounded queue
(:mod:`orchestrator.inbox`); telemetry or a liveliness token on a key of a vehicle the scenario
does not define is counted (:meth:`LiveIntake.counters`) and ignored, never looked up. The main
loop drains the queues: every telemetry row the checks of :mod:`orchestrator.recorder` keep is
on disk (``telemetry.jsonl``) when a drain returns and updates the fleet state; each liveliness
change updates ``RunContext.present``, the vehicle's process state and the event rows.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

from bus.zenoh_transport import ZenohTransport
from orchestrator.fleet_state import ProcessState
from orchestrator.inbox import BudgetQueue, Tally, TelemetryInbox
from orchestrator.live_context import RunContext
from orchestrator.recorder import REJECTS, TelemetryRecorder

if TYPE_CHECKING:
    from orchestrator.live_recording import LiveRecording

FUTURE_SLACK_WALL_S = 1.0  # wall s a telemetry row may lie ahead of our clock (host clock skew)
ALIVE_BUDGET = 64  # liveliness changes per vehicle waiting for the main loop
FOREIGN_NOTE_S = 1.0  # wall s between two dashboard events about foreign input

_COUNTERS = (
    "queued", "accepted", "rejected", *REJECTS, "foreign_key", "foreign_id",
    "foreign_tokens", "inbox_full", "alive_inbox_full", "clipped", "events_dropped",
)  # fmt: skip


class LiveIntake:
    """The telemetry and liveliness intake of one run (see the module docstring); the kept
    rows stream to ``telemetry_path``."""

    def __init__(self, ctx: RunContext, telemetry_path: Path) -> None:
        sc = ctx.scenario
        self.ctx = ctx
        self.tally = Tally()
        self._inbox = TelemetryInbox(ctx.keys, sc.vehicle_ids, self.tally)
        self._alive: BudgetQueue[bool] = BudgetQueue(sc.vehicle_ids, ALIVE_BUDGET)
        self.recorder = TelemetryRecorder(
            telemetry_path,
            sc.vehicle_ids,
            sc.steps,
            sc.timing.dt,
            self.tally,
            future_slack=FUTURE_SLACK_WALL_S * ctx.opts.speed,
        )
        self.last_state: dict[int, tuple[int, tuple[float, ...]]] = {}  # vid -> (step, x)
        self.recording: LiveRecording | None = None  # --record: gets every kept row
        self._foreign_noted = (0, 0.0)  # (foreign count, monotonic s) of the last note

    def subscribe(self, transport: ZenohTransport) -> None:
        """Subscribe the handlers to the fleet's telemetry and vehicle liveliness keys."""
        keys = self.ctx.keys
        transport.subscribe(keys.telemetry_all(), self._inbox.put)
        transport.subscribe_liveliness(keys.alive_vehicles(), self._on_alive)

    def _on_alive(self, key: str, alive: bool) -> None:
        """Liveliness handler (Zenoh's thread): queue a change of a scenario vehicle's token;
        count and ignore any other key."""
        vid = self.ctx.keys.parse_alive_key(key)
        if vid is None or vid not in self.ctx.state.vehicles:
            self.tally.add("foreign_tokens")
        elif not self._alive.put(vid, alive):
            self.tally.add("alive_inbox_full")

    def take_alive(self) -> list[tuple[int, bool]]:
        """The queued liveliness changes ``(vehicle, up)``, applied to ``RunContext.present``."""
        changes = self._alive.drain()
        for vid, alive in changes:
            if alive:
                self.ctx.present.add(vid)
            else:
                self.ctx.present.discard(vid)
        return changes

    def take_telemetry(self) -> None:
        """The queued telemetry payloads; the kept rows are on disk when this returns."""
        ctx = self.ctx
        now = ctx.now()
        for vid, payload, received_ns in self._inbox.drain_stamped():
            msg = self.recorder.take(vid, payload, now)
            if msg is None:
                continue
            if self.recording is not None:
                self.recording.telemetry(msg, received_ns)
            known = self.last_state.get(vid)
            if known is None or msg.step >= known[0]:  # a restart resumes at a later step
                self.last_state[vid] = (msg.step, tuple(float(v) for v in msg.state))
            ctx.state.on_telemetry(msg)
        self.recorder.flush()
        ctx.state.recorded = self.recorder.written

    def drain(self) -> None:
        """Take what the handlers queued: telemetry and liveliness changes."""
        ctx = self.ctx
        self.take_telemetry()
        for vid, alive in self.take_alive():
            t = ctx.now()
            if alive:
                ctx.state.set_process(vid, ProcessState.RUNNING, t)
            else:
                ctx.state.log(t, "process", f"vehicle {vid} liveliness token gone")
            ctx.events.add({"t": round(t, 6), "kind": "alive" if alive else "gone", "vehicle": vid})
        self.note_foreign()

    @property
    def foreign(self) -> int:
        """Foreign keys, ids and tokens ignored so far."""
        return self.tally.total(("foreign_key", "foreign_id", "foreign_tokens"))

    def note_foreign(self) -> None:
        """A dashboard event when foreign input was ignored (at most one per FOREIGN_NOTE_S)."""
        count, at = self._foreign_noted
        now = time.monotonic()
        total = self.foreign
        if total > count and now - at >= FOREIGN_NOTE_S:
            self._foreign_noted = (total, now)
            self.ctx.state.log(
                self.ctx.now(),
                "info",
                f"ignored {total - count} foreign telemetry / liveliness keys ({total} in all)",
            )

    def counters(self) -> dict[str, int]:
        """Counters of what the orchestrator received: ``accepted`` rows, ``rejected`` ones
        (the total of :data:`orchestrator.recorder.REJECTS`, each also counted by name),
        ``foreign_key`` / ``foreign_id`` telemetry and ``foreign_tokens`` (ignored),
        ``inbox_full`` / ``alive_inbox_full`` (dropped on arrival), ``clipped`` payloads,
        ``events_dropped``; 0 when nothing happened."""
        counts = self.tally.snapshot()
        counts["rejected"] = sum(counts.get(name, 0) for name in REJECTS)
        counts["events_dropped"] = self.ctx.events.dropped
        return {name: counts.get(name, 0) for name in _COUNTERS}

    def close(self) -> None:
        """Flush, sync and close ``telemetry.jsonl``."""
        self.recorder.close()
