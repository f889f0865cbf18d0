"""``fleet live``: the fleet in real time, one OS process per vehicle, over Zenoh.

The orchestrator validates the scenario, hosts a Zenoh router on 127.0.0.1 (or joins a given
one), spawns the vehicles (exec, never fork after the session exists), waits until every
vehicle announces itself, broadcasts the start epoch, plays the fault script, gathers telemetry,
draws the dashboard, and stops everyone: a stop command first, then SIGTERM, then SIGKILL.
It writes the same result files as ``fleet sim``, with ``mode`` "live".

Process faults of the script (and the dashboard's ``k`` key): ``kill`` SIGKILLs the vehicle's
process group through the supervisor, ``stop`` / ``cont`` send SIGSTOP / SIGCONT, ``hang`` sends
the vehicle a :class:`bus.messages.HangCmd` (its control loop blocks; process, session and
actuator stay alive), ``restart`` spawns a killed vehicle again with ``--initial-state`` /
``--initial-step`` from its last telemetry (it coasts from there: the same zero-input drift the
ground truth gives a dead vehicle). Every exit of a vehicle process during the run is logged at
once and recorded (time, pid, return code, signal, last step) apart from the normal ends.

Ground truth: the summary's distances come from the vehicles' telemetry, one row per vehicle
and step (the newest boot wins). A step a vehicle did not report -- it is dead, or not yet
restarted -- continues its last reported state with zero input (damped drift: a dead computer,
motors off), never a frozen position.

``FLEET_TEST_IGNORE_SIGTERM`` (tests of the shutdown escalation only): a comma-separated list of
vehicle ids spawned with ``--ignore-sigterm``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import queue
import signal
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

import numpy as np

from agents.dynamics import discretize
from bus.codec import DecodeError, decode, encode
from bus.keys import KeyBuilder
from bus.messages import (
    Channel,
    FaultAction,
    FaultCmd,
    HangCmd,
    StartMsg,
    StopMsg,
    TelemetryMsg,
)
from bus.zenoh_config import FleetSecrets, write_fleet_secrets
from bus.zenoh_transport import ZenohTransport
from orchestrator.fleet_state import FleetState, ProcessState
from orchestrator.scenario import FaultEvent, ProcessAction, ProcessFault, Scenario
from orchestrator.sim import RunRecord
from orchestrator.supervisor import ProcessSpec, Supervisor

START_LEAD_S = 1.0  # wall s between the start broadcast and step 0
READY_TIMEOUT_S = 60.0
STUBBORN_ENV = "FLEET_TEST_IGNORE_SIGTERM"  # tests only: vehicle ids spawned --ignore-sigterm
DEFAULT_STAGGER = 0.5  # fraction of dt (agents.runtime.control_phase)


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
    secure: bool = False  # Zenoh user/password auth + per-vehicle ACL (needs a hosted router)
    secrets_dir: Path | None = None  # where --secure writes the credentials (default: a temp dir)


class LiveError(RuntimeError):
    """The live run could not start (router, spawn or readiness failure)."""


@dataclass
class _Inbox:
    """What Zenoh callbacks hand to the main loop (they never block, never call Zenoh)."""

    telemetry: queue.SimpleQueue[bytes] = field(default_factory=queue.SimpleQueue)
    alive: queue.SimpleQueue[tuple[int, bool]] = field(default_factory=queue.SimpleQueue)


class LiveRun:
    """One live run. ``run()`` returns the record; the UI hooks are injected."""

    def __init__(
        self,
        scenario: Scenario,
        opts: LiveOptions,
        *,
        fault_script: bool = True,
        on_tick: Callable[[LiveRun], None] | None = None,
    ) -> None:
        self.scenario = scenario
        self.opts = opts
        self.faults: list[FaultEvent] = list(scenario.faults) if fault_script else []
        self.process_faults: list[ProcessFault] = (
            list(scenario.process_faults) if fault_script else []
        )
        self.on_tick = on_tick
        self.keys = KeyBuilder(opts.namespace or f"f{uuid.uuid4().hex[:10]}")
        self.state = FleetState.from_scenario(scenario)
        self.stop_reason = ""  # why the run stops ("": it does not, yet); see request_stop
        self.telemetry: list[TelemetryMsg] = []
        self.exits: list[dict[str, object]] = []  # vehicle exits during the run (not normal)
        self.ends: list[dict[str, object]] = []  # normal ends: after the last step, or stopped
        self.events: list[dict[str, object]] = []
        self.epoch: float | None = None
        self.rejected_telemetry = 0
        self._inbox = _Inbox()
        self._boots: dict[int, int] = {}
        self._supervisor = Supervisor(log_dir=opts.log_dir)
        self._transport: ZenohTransport | None = None
        self._secrets: FleetSecrets | None = None
        self._endpoints: tuple[str, ...] = ()
        self._channel_down: dict[tuple[int, Channel], bool] = {}
        self._last_state: dict[int, tuple[int, tuple[float, ...]]] = {}  # vid -> (step, x)
        self._stopped: set[int] = set()  # SIGSTOPped and not yet SIGCONTed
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

    def request_stop(self, reason: str) -> None:
        """Ask for an orderly stop (``reason`` not empty); the first reason is kept. Only the
        main thread calls it (the keys, and the signal handlers, which run there), so a plain
        attribute is enough: no lock that a signal arriving inside another request would find
        held by its own thread."""
        if not self.stop_reason:
            self.stop_reason = reason

    def set_channel(self, vid: int, channel: Channel, failed: bool, source: str) -> None:
        assert self._transport is not None
        action = FaultAction.FAIL if failed else FaultAction.RESTORE
        self._transport.publish(self.keys.fault(vid), encode(FaultCmd(vid, channel, action)))
        self._channel_down[(vid, channel)] = failed
        t = self.now()
        self.state.set_channel(vid, channel, failed, t)  # logs the injection
        self.events.append(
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
        running = vid in self._supervisor.running()
        self.process_fault(vid, ProcessAction.KILL if running else ProcessAction.RESTART, "key")

    def process_fault(self, vid: int, action: ProcessAction, source: str) -> None:
        """Carry out a process fault on vehicle ``vid`` now (``source``: "script" or "key")."""
        assert self._transport is not None
        t = self.now()
        running = vid in self._supervisor.running()
        what = {
            ProcessAction.KILL: "killed (SIGKILL)",
            ProcessAction.STOP: "stopped (SIGSTOP)",
            ProcessAction.CONT: "resumed (SIGCONT)",
            ProcessAction.HANG: "control loop hung",
            ProcessAction.RESTART: "restarted",
        }[action]
        done = True
        if action == ProcessAction.RESTART:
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
            self._transport.publish(self.keys.fault(vid), encode(HangCmd(vid)))
        if done:
            self.state.log(t, "inject", f"{source}: vehicle {vid} {what}")
        else:
            state = "running" if running else "not running"
            self.state.log(t, "inject", f"{source}: vehicle {vid} {state}: {action.value} skipped")
        event: dict[str, object] = {
            "t": round(t, 6),
            "kind": action.value,
            "vehicle": vid,
            "source": source,
        }
        if not done:
            event["skipped"] = True
        self.events.append(event)

    def _spawn(self, vid: int, restart: bool = False) -> None:
        argv = [
            sys.executable,
            "-m",
            "agents",
            str(self.opts.scenario_path),
            "--vehicle",
            str(vid),
            "--namespace",
            self.keys.namespace,
            "--algorithm",
            self.scenario.algorithm.value,
            "--speed",
            repr(self.opts.speed),
            "--stagger",
            repr(self.opts.stagger),
            "--parent-pid",
            str(os.getpid()),
        ]
        for ep in self._endpoints:
            argv += ["--connect", ep]
        if self._secrets is not None:
            argv += ["--credentials", str(self._secrets.vehicle_files[vid])]
        if self.opts.allow_remote:
            argv.append("--allow-remote")
        if restart and vid in self._last_state:
            step, x = self._last_state[vid]
            argv += ["--initial-state", *(repr(v) for v in x), "--initial-step", str(step)]
        if vid in self._stubborn:
            argv.append("--ignore-sigterm")
        self._supervisor.spawn(vid, ProcessSpec(f"vehicle-{vid}", argv))
        if self.opts.pid_file is not None:
            pids = {"orchestrator": os.getpid(), "vehicles": self._supervisor.running()}
            tmp = self.opts.pid_file.with_suffix(".tmp")
            tmp.write_text(json.dumps(pids, sort_keys=True) + "\n")
            os.replace(tmp, self.opts.pid_file)  # readers never see a half-written file

    def _security(self) -> dict[str, object] | None:
        """--secure: fresh credentials for the router and every vehicle, and the fleet's ACL
        (``bus.zenoh_config.write_fleet_secrets``); None otherwise."""
        if not self.opts.secure:
            return None
        folder = self.opts.secrets_dir
        if folder is None:
            folder = Path(tempfile.mkdtemp(prefix="fleet-secrets-"))
        neighbours = {vid: self.scenario.neighbours(vid) for vid in self.scenario.vehicle_ids}
        self._secrets = write_fleet_secrets(folder, self.keys.namespace, neighbours)
        return {
            "auth": self._secrets.router,
            "dictionary_file": self._secrets.dictionary_file,
            "access_control": self._secrets.access_control,
        }

    # ------------------------------------------------------------------ main
    def run(self) -> RunRecord:
        sc = self.scenario
        if self.opts.secure and self.opts.connect:
            raise LiveError("--secure needs the orchestrator to host the router (not --connect)")
        if self.opts.connect:
            transport = ZenohTransport.client(
                self.opts.connect,
                allow_remote=self.opts.allow_remote,
                blocking_keys=(self.keys.ctl_all(),),
            )
            self._endpoints = self.opts.connect
        else:
            transport = ZenohTransport.router(
                self.opts.listen or None,
                allow_remote=self.opts.allow_remote,
                blocking_keys=(self.keys.ctl_all(),),
                security=self._security(),
            )
            self._endpoints = transport.listen_endpoints
        self._transport = transport
        try:
            transport.declare_liveliness(self.keys.alive_orchestrator())
            transport.subscribe(
                self.keys.telemetry_all(), lambda _k, payload: self._inbox.telemetry.put(payload)
            )

            def on_alive(key: str, alive: bool) -> None:
                vid = self.keys.parse_alive_key(key)
                if vid is not None:
                    self._inbox.alive.put((vid, alive))

            transport.subscribe_liveliness(self.keys.alive_vehicles(), on_alive)
            for vid in sc.vehicle_ids:
                self._spawn(vid)
                self.state.set_process(vid, ProcessState.STARTING, -1.0)
            self._wait_ready()
            if not self.stop_requested:
                self._start()
                self._main_loop()
        finally:
            self._shutdown()
        self.record = self._record()
        return self.record

    def _wait_ready(self) -> None:
        ready: set[int] = set()
        deadline = time.monotonic() + READY_TIMEOUT_S
        want = set(self.scenario.vehicle_ids)
        while ready != want:
            if self.stop_requested:
                return
            if time.monotonic() > deadline:
                raise LiveError(
                    f"vehicles not ready after {READY_TIMEOUT_S:g} s: {sorted(want - ready)}"
                )
            for ev in self._supervisor.poll():
                raise LiveError(
                    f"vehicle {ev.key} exited during start-up with code "
                    f"{ev.returncode}; log: {self._supervisor.log_path(ev.key)}"
                )
            try:
                vid, alive = self._inbox.alive.get(timeout=0.05)
            except queue.Empty:
                continue
            if alive:
                ready.add(vid)
                self.state.set_process(vid, ProcessState.RUNNING, -1.0)

    def _start(self) -> None:
        assert self._transport is not None
        self.epoch = time.time() + START_LEAD_S
        self._start_msg = encode(StartMsg(self.epoch, self.keys.namespace))
        self._transport.publish(self.keys.ctl("start"), self._start_msg)
        self._last_start_pub = time.monotonic()
        self.state.log(
            0.0, "start", f"start epoch broadcast to {len(self.scenario.vehicle_ids)} vehicles"
        )

    def _main_loop(self) -> None:
        assert self._transport is not None
        sc = self.scenario
        pending = sorted(self.faults, key=lambda ev: ev.at)
        pending_process = sorted(self.process_faults, key=lambda ev: ev.at)
        last_step = sc.steps - 1
        done_at: float | None = None
        while not self.stop_requested:
            t = self.now()
            self._drain()
            # late joiners (restarted vehicles) and lost start messages: repeat the start
            if time.monotonic() - self._last_start_pub > 0.5:
                self._transport.publish(self.keys.ctl("start"), self._start_msg)
                self._last_start_pub = time.monotonic()
            while pending and pending[0].at <= t + 1e-9:
                ev = pending.pop(0)
                if ev.action == FaultAction.DEGRADE:
                    self._transport.publish(self.keys.fault(ev.vehicle), encode(ev.to_command()))
                    self.state.log(
                        t, "inject", f"script: vehicle {ev.vehicle} {ev.channel.value} degraded"
                    )
                    self.events.append(
                        {
                            "t": round(t, 6),
                            "kind": f"degrade_{ev.channel.value}",
                            "vehicle": ev.vehicle,
                            "source": "script",
                        }
                    )
                else:
                    self.set_channel(
                        ev.vehicle, ev.channel, ev.action == FaultAction.FAIL, "script"
                    )
            while pending_process and pending_process[0].at <= t + 1e-9:
                pev = pending_process.pop(0)
                self.process_fault(pev.vehicle, pev.action, "script")
            for ex in self._supervisor.poll():
                self._on_exit(ex.key, ex.returncode, self.now(), ex.pid)
            if self.on_tick is not None:
                self.on_tick(self)
            finished = all(
                self._last_step(v) >= last_step or v not in self._supervisor.running()
                for v in sc.vehicle_ids
            )
            if t > sc.timing.duration and (finished or done_at is not None):
                done_at = done_at or time.monotonic()
                if finished or time.monotonic() - done_at > 2.0:
                    break
            if t > sc.timing.duration + 5.0 * max(1.0, 1.0 / self.opts.speed):
                break  # never hang on a vehicle that stopped reporting
            time.sleep(0.02)

    def _last_step(self, vid: int) -> int:
        step = self.state.vehicles[vid].last_step
        return -1 if step is None else step

    def _drain(self) -> None:
        while True:
            try:
                payload = self._inbox.telemetry.get_nowait()
            except queue.Empty:
                break
            try:
                msg = decode(payload)
            except DecodeError:
                self.rejected_telemetry += 1
                continue
            if not isinstance(msg, TelemetryMsg) or msg.sender not in self.scenario.vehicle_ids:
                self.rejected_telemetry += 1
                continue
            self.telemetry.append(msg)
            known = self._last_state.get(msg.sender)
            if known is None or msg.step >= known[0]:  # a restart resumes at a later step
                self._last_state[msg.sender] = (msg.step, tuple(float(v) for v in msg.state))
            self.state.on_telemetry(msg)
        while True:
            try:
                vid, alive = self._inbox.alive.get_nowait()
            except queue.Empty:
                break
            t = self.now()
            if alive:
                self.state.set_process(vid, ProcessState.RUNNING, t)
            else:
                self.state.log(t, "process", f"vehicle {vid} liveliness token gone")
            self.events.append(
                {"t": round(t, 6), "kind": "alive" if alive else "gone", "vehicle": vid}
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

    def _shutdown(self) -> None:
        transport = self._transport

        def before_term() -> None:
            if transport is not None and not transport.closed:
                transport.publish(self.keys.ctl("stop"), encode(StopMsg(self.stop_reason or "end")))

        for vid in sorted(self._stopped):  # a stopped process could not obey the stop command
            self._supervisor.signal(vid, signal.SIGCONT)
        self._stopped.clear()
        report = self._supervisor.stop_all(
            grace=self.opts.grace, term_grace=2.0, before_term=before_term
        )
        self.stop_report = report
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
        if transport is not None:
            transport.close()

    # ------------------------------------------------------------------ result
    def _scenario_as_flown(self) -> Scenario:
        """The scenario plus the channel faults injected from the keyboard."""
        extra = _key_faults(self.events)
        if not extra:
            return self.scenario
        faults = tuple(sorted((*self.scenario.faults, *extra), key=lambda ev: ev.at))
        return dataclasses.replace(self.scenario, faults=faults)

    def _record(self) -> RunRecord:
        sc = self.scenario
        ids = sc.vehicle_ids
        steps = sc.steps
        rows = sorted(
            (m for m in self.telemetry if 0 <= m.step < steps), key=lambda m: (m.step, m.sender)
        )
        # one row per (vehicle, step): the newest boot wins
        latest: dict[tuple[int, int], TelemetryMsg] = {}
        for m in rows:
            latest[(m.sender, m.step)] = m
        model = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
        reported = {(vid, step): m.state for (vid, step), m in latest.items()}
        # the run ends with the last step anyone reported (a stopped run ends early)
        steps = 1 + max((step for _, step in reported), default=0)
        positions = ground_truth(ids, steps, reported, model.A)
        telemetry = [latest[key] for key in sorted(latest, key=lambda kv: (kv[1], kv[0]))]
        record = RunRecord(
            self._scenario_as_flown(),
            "live",
            ids,
            np.arange(steps, dtype=np.float64) * sc.timing.dt,
            positions,
            telemetry=telemetry,
            problems=[m.problem for m in telemetry],
        )
        last: dict[int, TelemetryMsg] = {}
        for m in telemetry:
            last[m.sender] = m
        record.messages = {
            "sent": sum(m.counters.get("sent", 0) for m in last.values()),
            "received": sum(m.counters.get("received", 0) for m in last.values()),
            "rejected": sum(m.counters.get("rejected", 0) for m in last.values()),
        }
        by_reason: dict[str, int] = {}
        for m in last.values():
            for name, n in m.counters.items():
                if name.startswith("rejected_"):
                    reason = name.removeprefix("rejected_")
                    by_reason[reason] = by_reason.get(reason, 0) + n
        record.rejected_by_reason = dict(sorted(by_reason.items()))
        record.events = [*self.events, *({"kind": "exit", **e} for e in self.exits)]
        return record


def _key_faults(events: list[dict[str, object]]) -> list[FaultEvent]:
    """Channel faults injected from the keyboard, as fault-script entries (so that the run's
    detections are measured for them exactly as for scripted ones)."""
    out = []
    for ev in events:
        kind = str(ev.get("kind", ""))
        if ev.get("source") != "key" or "_" not in kind:
            continue
        action, _, channel = kind.partition("_")
        if action in ("fail", "restore") and channel in ("fast", "slow"):
            t, vid = ev["t"], ev["vehicle"]
            assert isinstance(t, int | float) and isinstance(vid, int)
            out.append(FaultEvent(float(t), vid, Channel(channel), FaultAction(action)))
    return out


def ground_truth(
    ids: tuple[int, ...],
    steps: int,
    reported: Mapping[tuple[int, int], np.ndarray],
    A: np.ndarray,
) -> np.ndarray:
    """Positions ``(steps, N, 2)`` from the reported states ``(vid, step) -> x (4,)``. A step a
    vehicle did not report after one it did (it is dead, or not restarted yet) continues the
    previous state with zero input, ``x+ = A x`` (damped drift: motors off); steps before its
    first report hold that first state; a vehicle that never reported is NaN."""
    out = np.full((steps, len(ids), 2), np.nan)
    for n, vid in enumerate(ids):
        first = next((k for k in range(steps) if (vid, k) in reported), None)
        if first is None:
            continue
        x = np.asarray(reported[(vid, first)], dtype=np.float64)
        out[:first, n] = x[:2]
        for k in range(first, steps):
            got = reported.get((vid, k))
            x = np.asarray(got, dtype=np.float64) if got is not None else A @ x
            out[k, n] = x[:2]
    return out


def install_signal_handlers(run: LiveRun) -> Callable[[], None]:
    """SIGINT/SIGTERM request an orderly stop; returns a function restoring the old handlers."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def handler(signum: int, _frame: FrameType | None) -> None:
        run.request_stop(signal.Signals(signum).name)

    for s in old:
        signal.signal(s, handler)

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return restore
