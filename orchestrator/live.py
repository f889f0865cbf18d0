"""``fleet live``: the fleet in real time, one OS process per vehicle, over Zenoh.

The orchestrator validates the scenario, hosts a Zenoh router on 127.0.0.1 (or joins a given
one), spawns the vehicles, waits until every vehicle announces itself, broadcasts the start
epoch, plays the fault script, gathers telemetry, draws the dashboard, and stops everyone: a
stop command first, then SIGTERM, then SIGKILL. It writes the same result files as
``fleet sim``, with ``mode`` "live". :class:`LiveRun` runs the phases, each a part of its own:

* security and the Zenoh session: :mod:`orchestrator.live_security` (secure by default: the
  hosted router authenticates every session and enforces the fleet's access-control list;
  ``secure=False`` is the unsafe ``--insecure``);
* spawn and ready: :mod:`orchestrator.live_spawn` (external vehicles, ``external``, are not
  spawned: their command lines are printed and written to ``external_vehicles.txt``
  (:mod:`orchestrator.live_external`), their liveliness tokens awaited like the others';
  process faults other than ``hang`` are skipped on them);
* the flight: :mod:`orchestrator.live_loop` (start broadcast and main loop), with the intake of
  telemetry and liveliness (:mod:`orchestrator.live_intake`) and the fault injection, scripted
  and from the dashboard's keys (:mod:`orchestrator.live_faults`);
* the end: :mod:`orchestrator.live_end` (exits during the run, the orderly stop);
* the record: :mod:`orchestrator.live_record`; with ``--record`` also ``recording.mcap``
  (:mod:`orchestrator.live_recording`).

Ground truth: the summary's distances come from the vehicles' telemetry, one row per vehicle
and step: the first one received on that vehicle's key with that vehicle as sender (the checks
of :mod:`orchestrator.recorder`, which streams every kept row to ``telemetry.jsonl`` as it
arrives, and :mod:`orchestrator.live_record`, which fills the steps a vehicle did not report).
"""

from __future__ import annotations

import secrets
import signal
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from types import FrameType

from agents.model_setup import SETUP_FILE, ModelSetup
from agents.scenario import ProcessFault, Scenario
from bus.keys import KeyBuilder
from bus.messages import Channel, TelemetryMsg
from bus.zenoh_transport import ZenohTransport
from orchestrator.fault_player import FaultPlayer
from orchestrator.fleet_state import FleetState
from orchestrator.live_context import (
    DEFAULT_STAGGER,
    LiveClock,
    LiveError,
    LiveEvents,
    LiveOptions,
    RunContext,
)
from orchestrator.live_end import LiveEnds
from orchestrator.live_external import EXTERNAL_FILE, ExternalVehicles
from orchestrator.live_faults import FaultInjector
from orchestrator.live_intake import LiveIntake
from orchestrator.live_loop import Flight
from orchestrator.live_record import live_record
from orchestrator.live_recording import LiveRecording
from orchestrator.live_security import check_join, open_connection
from orchestrator.live_spawn import VehicleLauncher
from orchestrator.recorder import EVENTS_FILE
from orchestrator.recording import RECORDING_FILE
from orchestrator.results import TELEMETRY_FILE
from orchestrator.run_record import RunRecord
from orchestrator.supervisor import Supervisor

__all__ = [
    "DEFAULT_STAGGER",
    "LiveError",
    "LiveOptions",
    "LiveRun",
    "install_signal_handlers",
]


class LiveRun:
    """One live run. ``run()`` returns the record; the UI hook ``on_tick`` is called every
    round of the main loop and of the wait for the vehicles (``epoch`` None until the start).
    ``out``: the folder where ``telemetry.jsonl`` and ``events.jsonl`` are streamed."""

    def __init__(
        self,
        scenario: Scenario,
        opts: LiveOptions,
        *,
        out: Path,
        fault_script: bool = True,
        on_tick: Callable[[LiveRun], None] | None = None,
    ) -> None:
        self.scenario = scenario
        self.opts = opts
        self.script = FaultPlayer.of(scenario if fault_script else scenario.without_faults())
        self.process_faults: list[ProcessFault] = (
            list(scenario.process_faults) if fault_script else []
        )
        self.on_tick = on_tick
        namespace = opts.credentials.namespace if opts.credentials is not None else None
        self.keys = KeyBuilder(namespace or opts.namespace or f"f{uuid.uuid4().hex[:10]}")
        # in every control message and on every vehicle's command line (agents/control_gate.py)
        self.run_id = secrets.token_hex(8)
        self.state = FleetState.from_scenario(scenario)
        self.stop_reason = ""  # why the run stops ("": it does not, yet); see request_stop
        self.stop_t: float | None = None  # s on the shared time axis when the stop was requested
        self.signalled = False  # the stop came from a signal (SIGINT / SIGTERM)
        self.failure = ""  # the exception that ended run(), if one did
        self.flown_until: float | None = None  # wall clock (s, epoch) when the flight ended
        out.mkdir(parents=True, exist_ok=True)
        self.ctx = RunContext(
            scenario,
            opts,
            self.keys,
            self.run_id,
            self.state,
            Supervisor(log_dir=opts.log_dir),
            LiveClock(opts.speed),
            LiveEvents(out / EVENTS_FILE),
            frozenset(opts.external),
            setup_file=out / SETUP_FILE,
        )
        ModelSetup.of(scenario).write(out / SETUP_FILE)  # read by every spawned vehicle
        self._intake = LiveIntake(self.ctx, out / TELEMETRY_FILE)
        self.recording: LiveRecording | None = None
        if opts.record:
            self.recording = LiveRecording(out / RECORDING_FILE, self.ctx)
            self._intake.recording = self.recording
            self.ctx.events.tap = self.recording.event
        self._ends = LiveEnds(self.ctx)
        self.external = ExternalVehicles(out / EXTERNAL_FILE)  # their commands, once announced
        self._transport: ZenohTransport | None = None
        self._faults: FaultInjector | None = None  # once the session is open

    # ------------------------------------------------------------------ state
    def now(self) -> float:
        """s on the shared time axis (negative before step 0)."""
        return self.ctx.now()

    @property
    def epoch(self) -> float | None:
        """Wall s of step 0, once the start is broadcast."""
        return self.ctx.clock.epoch

    @property
    def events(self) -> list[dict[str, object]]:
        """The event rows kept so far (at most MAX_EVENTS, also in ``events.jsonl``)."""
        return self.ctx.events.rows

    @property
    def exits(self) -> list[dict[str, object]]:
        """Vehicle exits during the run (not the normal ends)."""
        return self._ends.exits

    @property
    def ends(self) -> list[dict[str, object]]:
        """Normal ends: after the last step, or at the stop."""
        return self._ends.ends

    @property
    def telemetry(self) -> list[TelemetryMsg]:
        """The telemetry rows kept so far, in arrival order (also in ``telemetry.jsonl``)."""
        return self._intake.recorder.rows

    @property
    def intake(self) -> dict[str, int]:
        """Counters of what the orchestrator received (:meth:`LiveIntake.counters`)."""
        return self._intake.counters()

    @property
    def foreign(self) -> int:
        """Foreign keys, ids and tokens ignored so far."""
        return self._intake.foreign

    # ------------------------------------------------------------------ commands
    @property
    def stop_requested(self) -> bool:
        return bool(self.stop_reason)

    def request_stop(self, reason: str, *, signalled: bool = False) -> None:
        """Ask for an orderly stop (``reason`` not empty); the first reason is kept. Only the
        main thread calls it (the keys, and the signal handlers, which run there), so a plain
        attribute is enough: no lock that a signal arriving inside another request would find
        held by its own thread."""
        if not self.stop_reason:
            self.stop_reason = reason
            self.stop_t = self.now()
            self.signalled = signalled

    @property
    def interrupted(self) -> bool:
        """A signal stopped the run before step 0 (during start-up): nothing was flown."""
        return self.signalled and self.stop_t is not None and self.stop_t < 0.0

    @property
    def complete(self) -> bool:
        """The run flew to the end of the scenario (no stop request, no failure)."""
        return not self.stop_reason and not self.failure and self.epoch is not None

    def toggle_channel(self, vid: int, channel: Channel) -> None:
        """The dashboard key: fail ``channel`` of ``vid``, or restore it."""
        assert self._faults is not None
        self._faults.toggle_channel(vid, channel)

    def kill_or_restart(self, vid: int) -> None:
        """The dashboard key: kill vehicle ``vid`` when it runs, else restart it."""
        assert self._faults is not None
        self._faults.kill_or_restart(vid)

    # ------------------------------------------------------------------ main
    def run(self) -> RunRecord:
        check_join(self.opts)
        try:
            connection = open_connection(self.opts, self.keys, self.scenario)
            transport = self._transport = connection.transport
            transport.declare_liveliness(self.keys.alive_orchestrator())
            self._intake.subscribe(transport)
            if self.recording is not None:
                self.recording.subscribe(transport)
            launcher = VehicleLauncher(self.ctx, connection, self.external)
            self._faults = FaultInjector(self.ctx, transport, launcher, self._intake, self.script)
            launcher.spawn_fleet(lambda: self.stop_requested)
            launcher.wait_ready(self._intake, self._waiting)
            if not self.stop_requested:
                flight = Flight(self.ctx, transport, self._intake, self._faults, self._ends)
                flight.start()
                flight.fly(lambda: self.stop_requested, self._tick)
                self.flown_until = time.time()
        except BaseException as exc:
            self.failure = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            try:
                self._ends.shutdown(self._transport, self._stop_word, self._faults, self._intake)
                self._intake.take_telemetry()  # rows that arrived while the vehicles stopped
            finally:
                self._intake.close()
                self.ctx.events.close()
                if self.recording is not None:
                    self.recording.close()
        self.record = self.result()
        return self.record

    def _stop_word(self) -> str:
        """The reason the stop command carries."""
        return self.stop_reason or "end"

    def _tick(self) -> None:
        if self.on_tick is not None:
            self.on_tick(self)

    def _waiting(self) -> bool:
        """The start-up's poll: the UI's tick (its keys and redraw), then whether to stop."""
        self._tick()
        return self.stop_requested

    # ------------------------------------------------------------------ result
    def result(self) -> RunRecord:
        """The record built from the rows kept so far (also after a failure)."""
        exits = [{"kind": "exit", **e} for e in self.exits]
        record = live_record(self.scenario, self.telemetry, [*self.events, *exits])
        if self.epoch is not None:  # wall s flown, from step 0 to the end of the flight
            record.wall_s = max(0.0, (self.flown_until or time.time()) - self.epoch)
        return record


def install_signal_handlers(run: LiveRun) -> Callable[[], None]:
    """SIGINT/SIGTERM request an orderly stop; returns a function restoring the old handlers."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def handler(signum: int, _frame: FrameType | None) -> None:
        run.request_stop(signal.Signals(signum).name, signalled=True)

    for s in old:
        signal.signal(s, handler)

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return restore
