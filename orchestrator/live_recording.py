"""``recording.mcap`` of a live run (``fleet live --record``), written by a thread of its own.

What is recorded: every vehicle's plans on both channels and the control messages, as the
orchestrator's Zenoh session receives them (raw bus traffic, decoded: :mod:`orchestrator.recording_bus`);
the telemetry rows the orchestrator keeps (:mod:`orchestrator.recorder`), flat; the rows of
``events.jsonl`` and the telemetry's mode and detection changes. Nothing on the orchestrator's
loop or on a Zenoh callback thread decodes or writes: they stamp the arrival (``time.time_ns``)
and queue the item in a :class:`orchestrator.inbox.BudgetQueue` (bounded per vehicle, never
blocking; an item beyond the budget is dropped and counted). The writer thread drains the queue
every :data:`POLL_S`, writes, and flushes every :data:`FLUSH_S` (a crash loses at most that
much). Times: Unix wall-clock ns (``docs/recording.md``, "Time").
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bus.codec import DEFAULT_LIMITS
from bus.messages import Channel, TelemetryMsg
from bus.zenoh_transport import ZenohTransport
from orchestrator.flat_telemetry import flat_row
from orchestrator.inbox import BudgetQueue, Tally
from orchestrator.live_context import RunContext
from orchestrator.recording import RECORDING_FILE, McapFile, Transitions, seconds_ns
from orchestrator.recording_bus import Entry, control_entry, plan_entry
from orchestrator.recording_schemas import EVENTS_TOPIC, telemetry_topic
from orchestrator.results import telemetry_row

__all__ = ["CONTROL_OWNER", "EVENTS_OWNER", "FLUSH_S", "POLL_S", "LiveRecording"]

CONTROL_OWNER = -1  # the budget of the control messages (vehicle ids are >= 0)
EVENTS_OWNER = -2  # the budget of the event rows
POLL_S = 0.05  # wall s between two drains of the writer thread
FLUSH_S = 1.0  # wall s between two flushes (a chunk each)
ITEM_BYTES = 1024  # budget charge of a telemetry row or an event row
JOIN_S = 10.0  # wall s close() waits for the writer thread


@dataclass(frozen=True, slots=True)
class _Sample:
    """A raw sample: its key, payload (the head of an oversized one), length and arrival."""

    key: str
    payload: bytes
    size: int
    received_ns: int
    plan: tuple[int, Channel] | None  # (vehicle, channel) of a plan key; None: control


@dataclass(frozen=True, slots=True)
class _Row:
    msg: TelemetryMsg
    received_ns: int


@dataclass(frozen=True, slots=True)
class _EventRow:
    row: dict[str, Any]
    received_ns: int


_Item = _Sample | _Row | _EventRow


class LiveRecording:
    """The recording of one live run (see the module docstring). Counts into :attr:`tally`:
    ``queued``, ``dropped`` (budget spent), ``foreign`` (a plan key of no scenario vehicle),
    ``clipped`` (payloads longer than the codec's cap)."""

    def __init__(self, path: Path, ctx: RunContext) -> None:
        self.ctx = ctx
        self.ids = ctx.scenario.vehicle_ids
        self.tally = Tally()
        self.failure = ""  # the error that stopped the writer, if one did
        self._file = McapFile(path)
        self._queue: BudgetQueue[_Item] = BudgetQueue((*self.ids, CONTROL_OWNER, EVENTS_OWNER))
        self._transitions = Transitions()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mcap-recording", daemon=True)
        sc = ctx.scenario
        self._file.metadata(
            "run",
            {
                "scenario": sc.name,
                "mode": "live",
                "algorithm": sc.algorithm.value,
                "dt": sc.timing.dt,
                "steps": sc.steps,
                "vehicles": ",".join(str(v) for v in self.ids),
                "speed": ctx.opts.speed,
                "namespace": ctx.keys.namespace,
                "run_id": ctx.run_id,
                "clock": "wall clock: ns since the Unix epoch (time.time_ns, CLOCK_REALTIME)",
            },
        )

    # ------------------------------------------------------------------ producers
    def subscribe(self, transport: ZenohTransport) -> None:
        """Subscribe to every vehicle's plans on both channels and to the control keys, and
        start the writer thread."""
        keys = self.ctx.keys
        if not self._thread.is_alive():
            self._thread.start()
        for channel in Channel:
            transport.subscribe(keys.plans(channel), self._on_plan)
        transport.subscribe(keys.ctl_all(), self._on_control)

    def _put(self, owner: int, item: _Item, size: int) -> None:
        self.tally.add("queued" if self._queue.put(owner, item, size) else "dropped")

    def _sample(self, key: str, payload: bytes, plan: tuple[int, Channel] | None) -> _Sample:
        size = len(payload)
        if size > DEFAULT_LIMITS.max_bytes:
            payload = payload[: DEFAULT_LIMITS.max_bytes + 1]  # still refused as oversize
            self.tally.add("clipped")
        return _Sample(key, payload, size, time.time_ns(), plan)

    def _on_plan(self, key: str, payload: bytes) -> None:
        """Zenoh's thread: queue a sample of a scenario vehicle's plan key; never blocks."""
        plan = self.ctx.keys.parse_plan_key(key)
        if plan is None or plan[0] not in self.ids:
            self.tally.add("foreign")
            return
        sample = self._sample(key, payload, plan)
        self._put(plan[0], sample, len(sample.payload))

    def _on_control(self, key: str, payload: bytes) -> None:
        """Zenoh's thread: queue a control sample; never blocks."""
        sample = self._sample(key, payload, None)
        self._put(CONTROL_OWNER, sample, len(sample.payload))

    def telemetry(self, msg: TelemetryMsg, received_ns: int) -> None:
        """A telemetry row the orchestrator kept (the main loop), received at ``received_ns``."""
        self._put(msg.sender, _Row(msg, received_ns), ITEM_BYTES)

    def event(self, row: dict[str, Any]) -> None:
        """An event row as written to ``events.jsonl`` (the main loop)."""
        self._put(EVENTS_OWNER, _EventRow(dict(row), time.time_ns()), ITEM_BYTES)

    # ------------------------------------------------------------------ the writer thread
    def _run(self) -> None:
        last_flush = time.monotonic()
        while not self._stop.wait(POLL_S):
            self._write_all()
            if time.monotonic() - last_flush >= FLUSH_S:
                last_flush = time.monotonic()
                self._guarded(self._file.flush)
        self._write_all()

    def _guarded(self, action: Any, *args: Any) -> bool:
        """Run ``action(*args)`` unless the writer failed; a failure stops the writing."""
        if self.failure:
            return False
        try:
            action(*args)
        except Exception as exc:  # a full disk, a bug: the run goes on without recording
            self.failure = f"{type(exc).__name__}: {exc}"
            return False
        return True

    def _write_all(self) -> None:
        for _, item in self._queue.drain():
            if not self._guarded(self._write, item):
                self.tally.add("dropped")

    def _publish_ns(self, t: float | None, fallback: int) -> int:
        """Wall ns of ``t`` (s on the shared time axis), ``fallback`` before the epoch."""
        epoch = self.ctx.clock.epoch
        if t is None or epoch is None:
            return fallback
        return seconds_ns(epoch + t / self.ctx.opts.speed)

    def _write(self, item: _Item) -> None:
        if isinstance(item, _Sample):
            if item.plan is not None:
                vid, channel = item.plan
                entry = plan_entry(vid, channel, item.key, item.payload, item.size)
            else:
                entry = control_entry(item.key, item.payload, item.size)
            self._entry(entry, item.received_ns)
        elif isinstance(item, _Row):
            msg = item.msg
            data = telemetry_row(msg, msg.problem)
            flat = flat_row(data, msg.counters, self.ids)
            sent = self._publish_ns(msg.t, item.received_ns)
            self._file.write(
                telemetry_topic(msg.sender), "fleet.Telemetry", flat, item.received_ns, sent
            )
            for event in self._transitions.events(data):
                self._file.write(EVENTS_TOPIC, "fleet.Event", event, item.received_ns, sent)
        else:
            self._file.write(EVENTS_TOPIC, "fleet.Event", item.row, item.received_ns)

    def _entry(self, entry: Entry, received_ns: int) -> None:
        sent = self._publish_ns(entry.sent_at, received_ns)
        self._file.write(
            entry.topic, entry.schema, entry.message, received_ns, sent, entry.sequence
        )

    # ------------------------------------------------------------------ end
    def close(self) -> None:
        """Write what is queued, the epoch and the counters, and finish the file (call it once
        nothing subscribed delivers any more)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(JOIN_S)
        if self._thread.is_alive():
            self.failure = self.failure or f"the writer did not finish within {JOIN_S:g} s"
            return  # the thread still owns the file: what it flushed stays readable
        self._write_all()
        epoch = self.ctx.clock.epoch
        end = {"epoch_ns": "" if epoch is None else seconds_ns(epoch), **self.tally.snapshot()}
        self._guarded(self._file.metadata, "run_end", end)
        try:
            self._file.close()
        except Exception as exc:
            self.failure = self.failure or f"{type(exc).__name__}: {exc}"

    def stats(self) -> dict[str, Any]:
        """The ``recording`` section of the summary: file, messages per topic, counters."""
        counts = self.tally.snapshot()
        return {
            "file": RECORDING_FILE,
            "messages": dict(sorted(self._file.counts.items())),
            "dropped": counts.get("dropped", 0),
            "foreign": counts.get("foreign", 0),
            "clipped": counts.get("clipped", 0),
            "failure": self.failure or None,
        }
