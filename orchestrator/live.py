"""``fleet live``: the fleet in real time, one OS process per vehicle, over Zenoh.

The orchestrator validates the scenario, hosts a Zenoh router on 127.0.0.1 (or joins a given
one), spawns the vehicles (exec, never fork after the session exists), waits until every
vehicle announces itself, broadcasts the start epoch, plays the fault script, gathers telemetry,
draws the dashboard, and stops everyone: a stop command first, then SIGTERM, then SIGKILL.
It writes the same result files as ``fleet sim``, with ``mode`` "live".

Secure by default (:mod:`bus.credentials`): the hosted router requires user/password
authentication and enforces the fleet's access-control list, with fresh credentials per run in
``secrets_dir`` (or those of a credentials folder); joining a router (``connect``), the
orchestrator authenticates with the folder's orchestrator credentials. ``secure=False`` is the
unsafe ``--insecure``: whoever reaches the router can read and steer the fleet.

External vehicles (``external``): not spawned; the orchestrator prints the command line that
starts each (on another machine, say) and waits for their liveliness tokens like for the
others. Process faults need a process of its own: on an external vehicle they are skipped (the
``hang`` command, a bus message, still works).

Process faults of the script (and the dashboard's ``k`` key): ``kill`` SIGKILLs the vehicle's
process group through the supervisor, ``stop`` / ``cont`` send SIGSTOP / SIGCONT, ``hang`` sends
the vehicle a :class:`bus.messages.HangCmd` (its control loop blocks; process, session and
actuator stay alive), ``restart`` spawns a killed vehicle again with ``--initial-state`` /
``--initial-step`` from its last telemetry (it coasts from there: the same zero-input drift the
ground truth gives a dead vehicle). Every exit of a vehicle process during the run is logged at
once and recorded (time, pid, return code, signal, last step) apart from the normal ends.

Ground truth: the summary's distances come from the vehicles' telemetry, one row per vehicle
and step: the first one received on that vehicle's key with that vehicle as sender (the checks
of :mod:`orchestrator.recorder`, which streams every kept row to ``telemetry.jsonl`` as it
arrives, and :mod:`orchestrator.live_record`, which fills the steps a vehicle did not report).

Untrusted input: every Zenoh handler hands over through a bounded queue
(:mod:`orchestrator.inbox`); telemetry or a liveliness token on a key of a vehicle the scenario
does not define is counted (:attr:`LiveRun.intake`) and ignored, never looked up.

``FLEET_TEST_IGNORE_SIGTERM`` (tests of the shutdown escalation only): a comma-separated list of
vehicle ids spawned with ``--ignore-sigterm``.
"""

from __future__ import annotations

import json
import os
import secrets
import shlex
import signal
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from bus.codec import encode
from bus.credentials import FleetSecrets, vehicle_file, write_fleet_secrets
from bus.keys import KeyBuilder
from bus.messages import Channel, FaultAction, StartMsg, StopMsg, TelemetryMsg
from bus.zenoh_config import TlsFiles, tcp_answers
from bus.zenoh_transport import ZenohError, ZenohTransport
from orchestrator.fault_player import (
    ChannelChange,
    FaultPlayer,
    FaultStep,
    ProcessChange,
    channel_command,
    hang_command,
)
from orchestrator.fleet_state import FleetState, ProcessState
from orchestrator.inbox import BudgetQueue, Tally, TelemetryInbox
from orchestrator.live_record import live_record
from orchestrator.recorder import EVENTS_FILE, MAX_EVENTS, REJECTS, JsonlWriter, TelemetryRecorder
from orchestrator.results import TELEMETRY_FILE
from orchestrator.scenario import ProcessAction, ProcessFault, Scenario
from orchestrator.sim import RunRecord
from orchestrator.supervisor import ProcessSpec, Supervisor

START_LEAD_S = 1.0  # wall s between the start broadcast and step 0
READY_TIMEOUT_S = 60.0
STUBBORN_ENV = "FLEET_TEST_IGNORE_SIGTERM"  # tests only: vehicle ids spawned --ignore-sigterm
DEFAULT_STAGGER = 0.5  # fraction of dt (agents.runtime.control_phase)
FUTURE_SLACK_WALL_S = 1.0  # wall s a telemetry row may lie ahead of our clock (host clock skew)
ALIVE_BUDGET = 64  # liveliness changes per vehicle waiting for the main loop
FOREIGN_NOTE_S = 1.0  # wall s between two dashboard events about foreign input


@dataclass(frozen=True, slots=True)
class LiveOptions:
    scenario_path: Path
    headless: bool = False
    speed: float = 1.0
    stagger: float = DEFAULT_STAGGER  # vehicles spread their computations over this much of dt
    listen: tuple[str, ...] = ()  # router endpoints to host (default: a free loopback port)
    connect: tuple[str, ...] = ()  # join this router instead of hosting one
    allow_remote: bool = False
    namespace: str | None = None
    grace: float = 3.0  # s for vehicles to stop by themselves before SIGTERM
    log_dir: Path | None = None
    pid_file: Path | None = None  # kept up to date: {"orchestrator": pid, "vehicles": {id: pid}}
    secure: bool = True  # Zenoh user/password auth + per-vehicle ACL; False: --insecure (unsafe)
    secrets_dir: Path | None = None  # fresh credentials of a hosted run (default: a temp dir)
    credentials: FleetSecrets | None = None  # a credentials folder: its namespace and secrets
    tls: TlsFiles | None = None  # PEM files of tls/ endpoints (the CA goes to the vehicles too)
    external: tuple[int, ...] = ()  # vehicles started by hand, not spawned: waited for


class LiveError(RuntimeError):
    """The live run could not start (router, spawn or readiness failure)."""


class LiveRun:
    """One live run. ``run()`` returns the record; the UI hooks are injected. ``out``: the
    folder where ``telemetry.jsonl`` and ``events.jsonl`` are streamed during the run."""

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
        self.stop_t: float | None = None  # s on the shared axis when the stop was requested
        self.signalled = False  # the stop came from a signal (SIGINT / SIGTERM)
        self.failure = ""  # the exception that ended run(), if one did
        self.exits: list[dict[str, object]] = []  # vehicle exits during the run (not normal)
        self.ends: list[dict[str, object]] = []  # normal ends: after the last step, or stopped
        self.events: list[dict[str, object]] = []  # at most MAX_EVENTS, also in events.jsonl
        self.epoch: float | None = None
        self.tally = Tally()
        self._inbox = TelemetryInbox(self.keys, scenario.vehicle_ids, self.tally)
        self._alive: BudgetQueue[bool] = BudgetQueue(scenario.vehicle_ids, ALIVE_BUDGET)
        out.mkdir(parents=True, exist_ok=True)
        self.recorder = TelemetryRecorder(
            out / TELEMETRY_FILE,
            scenario.vehicle_ids,
            scenario.steps,
            scenario.timing.dt,
            self.tally,
            future_slack=FUTURE_SLACK_WALL_S * opts.speed,
        )
        self._event_log = JsonlWriter(out / EVENTS_FILE, max_lines=MAX_EVENTS)
        self._foreign_noted = (0, 0.0)  # (foreign count, monotonic s) of the last note
        self._supervisor = Supervisor(log_dir=opts.log_dir)
        self._transport: ZenohTransport | None = None
        self._secrets: FleetSecrets | None = None
        self._endpoints: tuple[str, ...] = ()
        self._channel_down: dict[tuple[int, Channel], bool] = {}
        self._last_state: dict[int, tuple[int, tuple[float, ...]]] = {}  # vid -> (step, x)
        self._stopped: set[int] = set()  # SIGSTOPped and not yet SIGCONTed
        self._external = frozenset(opts.external)
        self._present: set[int] = set()  # vehicles whose liveliness token is up
        self._stubborn = {
            int(v) for v in os.environ.get(STUBBORN_ENV, "").split(",") if v.strip().isdigit()
        }

    # ------------------------------------------------------------------ time
    def now(self) -> float:
        """s on the shared time axis (negative before step 0)."""
        if self.epoch is None:
            return -1.0
        return (time.time() - self.epoch) * self.opts.speed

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

    @property
    def telemetry(self) -> list[TelemetryMsg]:
        """The telemetry rows kept so far, in arrival order (also in ``telemetry.jsonl``)."""
        return self.recorder.rows

    @property
    def intake(self) -> dict[str, int]:
        """Counters of what the orchestrator received: ``accepted`` rows, ``rejected`` ones
        (the total of :data:`orchestrator.recorder.REJECTS`, each also counted by name),
        ``foreign_key`` / ``foreign_id`` telemetry and ``foreign_tokens`` (ignored),
        ``inbox_full`` / ``alive_inbox_full`` (dropped on arrival), ``clipped`` payloads,
        ``events_dropped``; 0 when nothing happened."""
        counts = self.tally.snapshot()
        counts["rejected"] = sum(counts.get(name, 0) for name in REJECTS)
        counts["events_dropped"] = self._event_log.dropped
        names = (
            "queued", "accepted", "rejected", *REJECTS, "foreign_key", "foreign_id",
            "foreign_tokens", "inbox_full", "alive_inbox_full", "clipped", "events_dropped",
        )  # fmt: skip
        return {name: counts.get(name, 0) for name in names}

    @property
    def foreign(self) -> int:
        """Foreign keys, ids and tokens ignored so far."""
        return self.tally.total(("foreign_key", "foreign_id", "foreign_tokens"))

    def _event(self, event: dict[str, object]) -> None:
        """Keep an event row (and stream it to ``events.jsonl``), up to MAX_EVENTS."""
        if self._event_log.add(event):
            self.events.append(event)
            self._event_log.flush()

    def set_channel(self, vid: int, channel: Channel, failed: bool, source: str) -> None:
        assert self._transport is not None
        action = FaultAction.FAIL if failed else FaultAction.RESTORE
        t = self.now()
        change = ChannelChange(t, vid, channel, action)
        self._transport.publish(self.keys.fault(vid), encode(channel_command(change, self.run_id)))
        self._channel_down[(vid, channel)] = failed
        self.state.set_channel(vid, channel, failed, t)  # logs the injection
        self._event(
            {
                "t": round(t, 6),
                "kind": f"{action.value}_{channel.value}",
                "vehicle": vid,
                "source": source,
            }
        )

    def toggle_channel(self, vid: int, channel: Channel) -> None:
        self.set_channel(vid, channel, not self._channel_down.get((vid, channel), False), "key")

    def kill_or_restart(self, vid: int) -> None:
        running = self._running(vid)
        self.process_fault(vid, ProcessAction.KILL if running else ProcessAction.RESTART, "key")

    def _running(self, vid: int) -> bool:
        """Whether vehicle ``vid`` runs: its process (spawned), or its liveliness token
        (external: its process is not ours)."""
        if vid in self._external:
            return vid in self._present
        return vid in self._supervisor.running()

    def process_fault(self, vid: int, action: ProcessAction, source: str) -> None:
        """Carry out a process fault on vehicle ``vid`` now (``source``: "script" or "key")."""
        assert self._transport is not None
        t = self.now()
        running = self._running(vid)
        what = {
            ProcessAction.KILL: "killed (SIGKILL)",
            ProcessAction.STOP: "stopped (SIGSTOP)",
            ProcessAction.CONT: "resumed (SIGCONT)",
            ProcessAction.HANG: "control loop hung",
            ProcessAction.RESTART: "restarted",
        }[action]
        done = True
        if vid in self._external and action != ProcessAction.HANG:
            done = False  # not our process: only the bus reaches it
        elif action == ProcessAction.RESTART:
            if running:
                done = False
            else:
                self._stopped.discard(vid)
                self._spawn(vid, restart=True)
                self.state.set_process(vid, ProcessState.RESTARTING, t)
        elif not running:
            done = False
        elif action == ProcessAction.KILL:
            self._supervisor.kill(vid, signal.SIGKILL)
            self._stopped.discard(vid)
        elif action == ProcessAction.STOP:
            self._supervisor.signal(vid, signal.SIGSTOP)
            self._stopped.add(vid)
        elif action == ProcessAction.CONT:
            self._supervisor.signal(vid, signal.SIGCONT)
            self._stopped.discard(vid)
        else:
            self._transport.publish(self.keys.fault(vid), encode(hang_command(vid, self.run_id)))
        if done:
            self.state.log(t, "inject", f"{source}: vehicle {vid} {what}")
        else:
            state = "running" if running else "not running"
            if vid in self._external:
                state = "external (not our process)"
            self.state.log(t, "inject", f"{source}: vehicle {vid} {state}: {action.value} skipped")
        event: dict[str, object] = {
            "t": round(t, 6),
            "kind": action.value,
            "vehicle": vid,
            "source": source,
        }
        if not done:
            event["skipped"] = True
        self._event(event)

    def _vehicle_argv(self, vid: int, restart: bool = False) -> list[str]:
        """The command line of vehicle ``vid`` (spawned: with ``--parent-pid``)."""
        argv = [
            sys.executable,
            "-m",
            "agents",
            str(self.opts.scenario_path),
            "--vehicle",
            str(vid),
            "--namespace",
            self.keys.namespace,
            "--run-id",
            self.run_id,
            "--algorithm",
            self.scenario.algorithm.value,
            "--speed",
            repr(self.opts.speed),
            "--stagger",
            repr(self.opts.stagger),
        ]
        if vid not in self._external:
            argv += ["--parent-pid", str(os.getpid())]
        for ep in self._endpoints:
            argv += ["--connect", ep]
        if self._secrets is not None:  # (an external vehicle's file may be on its machine only)
            path = self._secrets.vehicle_files.get(vid, self._secrets.folder / vehicle_file(vid))
            argv += ["--credentials", str(path)]
        if self.opts.tls is not None and self.opts.tls.ca is not None:
            argv += ["--tls-ca", str(self.opts.tls.ca)]
        if self.opts.allow_remote:
            argv.append("--allow-remote")
        if restart and self.epoch is not None:
            argv += ["--epoch", repr(self.epoch)]  # a start long past: not awaited, not judged
        if restart and vid in self._last_state:
            step, x = self._last_state[vid]
            argv += ["--initial-state", *(repr(v) for v in x), "--initial-step", str(step)]
        if vid in self._stubborn:
            argv.append("--ignore-sigterm")
        return argv

    def _spawn(self, vid: int, restart: bool = False) -> None:
        argv = self._vehicle_argv(vid, restart)
        self._supervisor.spawn(vid, ProcessSpec(f"vehicle-{vid}", argv))
        if self.opts.pid_file is not None:
            pids = {"orchestrator": os.getpid(), "vehicles": self._supervisor.running()}
            tmp = self.opts.pid_file.with_suffix(".tmp")
            tmp.write_text(json.dumps(pids, sort_keys=True) + "\n")
            os.replace(tmp, self.opts.pid_file)  # readers never see a half-written file

    def _announce_external(self) -> None:
        """Print the command line of each external vehicle (to be run by hand, elsewhere)."""
        for vid in sorted(self._external):
            self.state.log(-1.0, "process", f"vehicle {vid}: external, waiting for it")
            print(f"external vehicle {vid}: {shlex.join(self._vehicle_argv(vid))}", flush=True)

    def _security(self) -> dict[str, object] | None:
        """The hosted router's authentication and ACL (keyword arguments of
        ``bus.zenoh_config.router_config``): the credentials folder's, or fresh credentials for
        the router and every vehicle (``bus.credentials.write_fleet_secrets``); None when
        insecure."""
        if not self.opts.secure:
            return None
        if self.opts.credentials is not None:
            self._secrets = self.opts.credentials
            if self._secrets.dictionary_file is None:
                raise LiveError(f"{self._secrets.folder}: no router dictionary to host with")
        else:
            folder = self.opts.secrets_dir
            if folder is None:
                folder = Path(tempfile.mkdtemp(prefix="fleet-secrets-"))
            neighbours = {vid: self.scenario.neighbours(vid) for vid in self.scenario.vehicle_ids}
            self._secrets = write_fleet_secrets(folder, self.keys.namespace, neighbours)
        return {
            "auth": self._secrets.orchestrator,
            "dictionary_file": self._secrets.dictionary_file,
            "access_control": self._secrets.access_control,
        }

    # ------------------------------------------------------------------ main
    def run(self) -> RunRecord:
        sc = self.scenario
        if self.opts.secure and self.opts.connect and self.opts.credentials is None:
            raise LiveError("joining a router securely needs a credentials folder")
        try:
            transport = self._open_transport()
            transport.declare_liveliness(self.keys.alive_orchestrator())
            transport.subscribe(self.keys.telemetry_all(), self._inbox.put)
            transport.subscribe_liveliness(self.keys.alive_vehicles(), self._on_alive)
            for vid in sc.vehicle_ids:
                if self.stop_requested:
                    break
                if vid not in self._external:
                    self._spawn(vid)
                self.state.set_process(vid, ProcessState.STARTING, -1.0)
            if not self.stop_requested:
                self._announce_external()
            self._wait_ready()
            if not self.stop_requested:
                self._start()
                self._main_loop()
        except BaseException as exc:
            self.failure = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            try:
                self._shutdown()
                self._take_telemetry()  # rows that arrived while the vehicles stopped
            finally:
                self.recorder.close()
                self._event_log.close()
        self.record = self.result()
        return self.record

    def _open_transport(self) -> ZenohTransport:
        if self.opts.connect:
            secrets = self.opts.credentials if self.opts.secure else None
            try:
                transport = ZenohTransport.client(
                    self.opts.connect,
                    allow_remote=self.opts.allow_remote,
                    blocking_keys=(self.keys.ctl_all(),),
                    auth=secrets.orchestrator if secrets is not None else None,
                    tls=self.opts.tls,
                )
            except ZenohError:
                raise LiveError(refusal(self.opts.connect, secure=secrets is not None)) from None
            self._secrets = secrets
            self._endpoints = self.opts.connect
        else:
            transport = ZenohTransport.router(
                self.opts.listen or None,
                allow_remote=self.opts.allow_remote,
                blocking_keys=(self.keys.ctl_all(),),
                security=self._security(),
                tls=self.opts.tls,
            )
            self._endpoints = transport.listen_endpoints
        self._transport = transport
        return transport

    def _on_alive(self, key: str, alive: bool) -> None:
        """Liveliness handler (Zenoh's thread): queue a change of a scenario vehicle's token;
        count and ignore any other key."""
        vid = self.keys.parse_alive_key(key)
        if vid is None or vid not in self.state.vehicles:
            self.tally.add("foreign_tokens")
        elif not self._alive.put(vid, alive):
            self.tally.add("alive_inbox_full")

    def _wait_ready(self) -> None:
        ready: set[int] = set()
        deadline = time.monotonic() + READY_TIMEOUT_S
        want = set(self.scenario.vehicle_ids)
        while ready != want:
            if self.stop_requested:
                return
            if time.monotonic() > deadline:
                late = sorted(want - ready)
                hand = sorted(self._external.intersection(late))
                note = f" (started by hand: {hand})" if hand else ""
                raise LiveError(f"vehicles not ready after {READY_TIMEOUT_S:g} s: {late}{note}")
            for ev in self._supervisor.poll():
                raise LiveError(
                    f"vehicle {ev.key} exited during start-up with code "
                    f"{ev.returncode}; log: {self._supervisor.log_path(ev.key)}"
                )
            changes = self._alive.drain()
            if not changes:
                time.sleep(0.05)
            for vid, alive in changes:
                self._mark_present(vid, alive)
                if alive and vid in want:
                    ready.add(vid)
                    self.state.set_process(vid, ProcessState.RUNNING, -1.0)
            self._note_foreign()

    def _start(self) -> None:
        assert self._transport is not None
        self.epoch = time.time() + START_LEAD_S
        self._start_msg = encode(StartMsg(self.epoch, self.run_id))
        self._transport.publish(self.keys.ctl("start"), self._start_msg)
        self._last_start_pub = time.monotonic()
        self.state.log(
            0.0, "start", f"start epoch broadcast to {len(self.scenario.vehicle_ids)} vehicles"
        )

    def _main_loop(self) -> None:
        assert self._transport is not None
        sc = self.scenario
        last_step = sc.steps - 1
        done_at: float | None = None
        while not self.stop_requested:
            t = self.now()
            self._drain()
            # late joiners (restarted vehicles) and lost start messages: repeat the start
            if time.monotonic() - self._last_start_pub > 0.5:
                self._transport.publish(self.keys.ctl("start"), self._start_msg)
                self._last_start_pub = time.monotonic()
            for action in self.script.at_time(t):
                self._play(action, t)
            for ex in self._supervisor.poll():
                self._on_exit(ex.key, ex.returncode, self.now(), ex.pid)
            if self.on_tick is not None:
                self.on_tick(self)
            finished = all(
                self._last_step(v) >= last_step or not self._running(v) for v in sc.vehicle_ids
            )
            if t > sc.timing.duration and (finished or done_at is not None):
                done_at = done_at or time.monotonic()
                if finished or time.monotonic() - done_at > 2.0:
                    break
            if t > sc.timing.duration + 5.0 * max(1.0, 1.0 / self.opts.speed):
                break  # never hang on a vehicle that stopped reporting
            time.sleep(0.02)

    def _play(self, action: FaultStep, t: float) -> None:
        """Carry out an action of the fault script due at ``t`` (s)."""
        assert self._transport is not None
        if isinstance(action, ProcessChange):
            self.process_fault(action.vehicle, action.action, "script")
        elif action.action != FaultAction.DEGRADE:
            failed = action.action == FaultAction.FAIL
            self.set_channel(action.vehicle, action.channel, failed, "script")
        else:
            command = channel_command(action, self.run_id)
            self._transport.publish(self.keys.fault(action.vehicle), encode(command))
            what = f"vehicle {action.vehicle} {action.channel.value} degraded"
            self.state.log(t, "inject", f"script: {what}")
            self._event(
                {
                    "t": round(t, 6),
                    "kind": action.kind,
                    "vehicle": action.vehicle,
                    "source": "script",
                }
            )

    def _last_step(self, vid: int) -> int:
        step = self.state.vehicles[vid].last_step
        return -1 if step is None else step

    def _drain(self) -> None:
        """Take what the handlers queued: telemetry and liveliness changes."""
        self._take_telemetry()
        for vid, alive in self._alive.drain():
            self._mark_present(vid, alive)
            t = self.now()
            if alive:
                self.state.set_process(vid, ProcessState.RUNNING, t)
            else:
                self.state.log(t, "process", f"vehicle {vid} liveliness token gone")
            self._event({"t": round(t, 6), "kind": "alive" if alive else "gone", "vehicle": vid})
        self._note_foreign()

    def _take_telemetry(self) -> None:
        """The queued telemetry payloads; the kept rows are on disk when this returns."""
        now = self.now()
        for vid, payload in self._inbox.drain():
            msg = self.recorder.take(vid, payload, now)
            if msg is None:
                continue
            known = self._last_state.get(vid)
            if known is None or msg.step >= known[0]:  # a restart resumes at a later step
                self._last_state[vid] = (msg.step, tuple(float(v) for v in msg.state))
            self.state.on_telemetry(msg)
        self.recorder.flush()
        self.state.recorded = self.recorder.written

    def _mark_present(self, vid: int, alive: bool) -> None:
        if alive:
            self._present.add(vid)
        else:
            self._present.discard(vid)

    def _note_foreign(self) -> None:
        """A dashboard event when foreign input was ignored (at most one per FOREIGN_NOTE_S)."""
        count, at = self._foreign_noted
        now = time.monotonic()
        total = self.foreign
        if total > count and now - at >= FOREIGN_NOTE_S:
            self._foreign_noted = (total, now)
            self.state.log(
                self.now(),
                "info",
                f"ignored {total - count} foreign telemetry / liveliness keys ({total} in all)",
            )

    def _on_exit(self, vid: int, code: int | None, t: float, pid: int | None = None) -> None:
        killed = code is not None and code < 0
        state = ProcessState.KILLED if killed else ProcessState.EXITED
        detail = f"signal {-code}" if killed and code is not None else f"code {code}"
        self.state.set_process(vid, state, t, detail)
        self.state.log(t, "process", f"vehicle {vid} process ended ({detail})")
        last = self._last_step(vid)
        entry: dict[str, object] = {
            "t": round(t, 6),
            "vehicle": vid,
            "pid": pid,
            "returncode": code,
            "signal": -code if killed and code is not None else None,
            "last_step": last,
        }
        if code == 0 and last >= self.scenario.steps - 1:
            self.ends.append({**entry, "ending": "finished"})  # flew to the end and left
        else:
            self.exits.append(entry)
            self._event_log.add({"kind": "exit", **entry})
            self._event_log.flush()

    def _shutdown(self) -> None:
        transport = self._transport

        def before_term() -> None:
            if transport is not None and not transport.closed:
                transport.publish(
                    self.keys.ctl("stop"), encode(StopMsg(self.stop_reason or "end", self.run_id))
                )

        for vid in sorted(self._stopped):  # a stopped process could not obey the stop command
            self._supervisor.signal(vid, signal.SIGCONT)
        self._stopped.clear()
        report = self._supervisor.stop_all(
            grace=self.opts.grace, term_grace=2.0, before_term=before_term
        )
        self.stop_report = report
        external = self._external_endings(time.monotonic() + self.opts.grace)
        t_end = self.now()
        for key, outcome in report.outcomes.items():
            self.ends.append(
                {
                    "t": round(t_end, 6),
                    "vehicle": key,
                    "pid": outcome.pid,
                    "returncode": outcome.returncode,
                    "ending": outcome.ending.value,
                }
            )
        for vid, ending in external.items():
            self.ends.append({"t": round(t_end, 6), "vehicle": vid, "pid": None, "ending": ending})
        if transport is not None:
            transport.close()

    def _external_endings(self, deadline: float) -> dict[int, str]:
        """Wait until ``deadline`` (monotonic s) for the external vehicles, told to stop, to
        withdraw their tokens; per vehicle "left" (gone) or "still announced"."""
        while self._external & self._present and time.monotonic() < deadline:
            for vid, alive in self._alive.drain():
                self._mark_present(vid, alive)
            time.sleep(0.02)
        return {
            vid: "still announced" if vid in self._present else "left"
            for vid in sorted(self._external)
        }

    # ------------------------------------------------------------------ result
    def result(self) -> RunRecord:
        """The record built from the rows kept so far (also after a failure)."""
        exits = [{"kind": "exit", **e} for e in self.exits]
        return live_record(self.scenario, self.recorder.rows, [*self.events, *exits])


def refusal(endpoints: tuple[str, ...], *, secure: bool) -> str:
    """Why joining the router at ``endpoints`` failed, as far as can be told from here."""
    where = ", ".join(endpoints)
    if any(tcp_answers(ep) for ep in endpoints):
        why = (
            "wrong or missing credentials, or a TLS certificate that does not verify"
            if secure
            else "it requires credentials (pass --credentials DIR), or TLS settings differ"
        )
        return f"the router at {where} accepts connections but refused this session: {why}"
    return f"no router answers at {where}"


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
