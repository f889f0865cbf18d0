"""The live vehicle process: one vehicle, its own Zenoh session, a real-time loop.

Time: ``t = (time.time() - epoch) * speed`` s on the shared axis, step ``k`` at ``k dt``. Two
threads: the actuator integrates the plant at every tick (its watchdog holds, then brakes) and
the control loop solves and posts the command, published only if its step has not ended. Why,
and how the process ends: ``docs/vehicle_process.md``. One module of ~500 lines: the loop and
its two threads share one state under one condition variable and are read together.
"""

from __future__ import annotations

import math
import queue
import secrets
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from agents.actuator import Actuator, watchdog_row
from agents.control_gate import ControlGate
from agents.dynamics import DiscreteModel
from agents.lifeline import EXIT_OK, EXIT_ORPHANED, Lifeline
from agents.mission import Mission, channel_params, mission_for
from agents.model_setup import setup_from
from agents.profiling import from_env
from agents.scenario import Scenario, load_scenario
from agents.vehicle import VehicleNode
from bus.channel import DualChannel
from bus.codec import DecodeError, decode, encode
from bus.credentials import Credentials
from bus.keys import KeyBuilder
from bus.messages import FaultCmd, HangCmd, StartMsg, StopMsg, TelemetryMsg
from bus.zenoh_config import TlsFiles
from bus.zenoh_transport import ZenohError, ZenohLivelinessToken, ZenohTransport

FloatArray = npt.NDArray[np.float64]

EXIT_NO_START = 4  # no start command arrived in time
EXIT_NO_ROUTER = 5  # no router accepted the session (unreachable, or credentials refused)

_WAIT_SLICE = 0.1  # s of wall time between two checks of the stop flag while waiting


@dataclass(frozen=True, slots=True)
class VehicleOptions:
    scenario: Path
    vehicle: int
    connect: tuple[str, ...]
    namespace: str
    algorithm: str | None = None
    speed: float = 1.0  # simulated seconds per wall-clock second
    parent_pid: int | None = None
    allow_remote: bool = False
    initial_state: tuple[float, float, float, float] | None = None  # restart: where it was
    initial_step: int | None = None  # the step at which initial_state held (coasts from there)
    start_timeout: float = 60.0  # s of wall time to wait for the start command
    ignore_sigterm: bool = False  # tests of the shutdown escalation: ignore SIGTERM and stop
    credentials: Path | None = None  # Zenoh user/password file (a secure fleet, the default)
    tls_ca: Path | None = None  # CA certificate of a tls/ router
    stagger: float = 0.0  # fraction of the step over which the fleet spreads its computations
    run_id: str = ""  # the orchestrator's run: control of any other run id is ignored
    epoch: float | None = None  # restart: the run's start epoch (wall s), no start awaited
    setup: Path | None = None  # the model's set-up matrices (agents/model_setup.py)


MAX_STAGGER = 0.8
"""Largest ``stagger``: the last vehicle still has a fifth of the step to compute and publish."""


def control_phase(scenario: Scenario, vehicle: int, stagger: float) -> float:
    """When in its step (fraction of ``dt``, in ``[0, stagger)``) ``vehicle`` starts computing.

    Vehicle ``n`` of ``N`` (in the scenario's order) starts ``n / N * stagger`` of a step after
    the tick, so that the fleet's solves and publications do not all hit the two cores and the
    router at the same instant. The physics does not move: the actuator samples the state at
    the tick and applies the step's input from the tick on (zero-order hold), whenever in the
    step it arrives; a plan of step ``k`` is used by the neighbours at step ``k + 1`` as in the
    lockstep runner, so a phase below one step changes no result, only when things happen."""
    ids = scenario.vehicle_ids
    return ids.index(vehicle) / len(ids) * stagger


class _Stop:
    """Why the loop must end (set from the lifeline, Zenoh callbacks, the actuator and the
    control loop). The first reason is the one kept, and the one written to stderr (the
    vehicle's log), so that a log says why its vehicle stopped."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.event = threading.Event()
        self.reason = ""
        self.code = EXIT_OK
        self._lock = threading.Lock()

    def set(self, reason: str, code: int = EXIT_OK) -> None:
        with self._lock:
            if self.event.is_set():
                return
            self.reason, self.code = reason, code
            self.event.set()
        print(f"{self.name}: stopping: {reason} (exit code {code})", file=sys.stderr, flush=True)


def initial_state_at(
    model: DiscreteModel, x: FloatArray, from_step: int | None, to_step: int
) -> FloatArray:
    """``x`` (held at ``from_step``) coasted with zero input to ``to_step``: where a vehicle whose
    computer was dead (motors off) is when it starts again. The orchestrator's ground truth
    propagates a dead vehicle the same way."""
    out = np.asarray(x, dtype=np.float64).copy()
    if from_step is not None:
        for _ in range(max(0, to_step - from_step)):
            out = model.A @ out
    return out


def run_vehicle(opts: VehicleOptions) -> int:
    """Run one vehicle until the end of the scenario or a stop; returns the exit code. With
    ``FLEET_PROFILE_DIR`` set, under a CPU profile of every thread (:mod:`agents.profiling`)."""
    profiling = from_env()
    try:
        return _run_vehicle(opts)
    finally:
        if profiling is not None:
            profiles, directory = profiling
            profiles.dump(directory, opts.vehicle)


def _run_vehicle(opts: VehicleOptions) -> int:
    stop = _Stop(f"vehicle {opts.vehicle}")
    lifeline = Lifeline(stop.set, opts.parent_pid, ignore_sigterm=opts.ignore_sigterm)
    if not lifeline.start():
        return EXIT_ORPHANED  # the parent died before we could ask to be told
    try:
        return _fly(opts, stop)
    finally:
        lifeline.close()


def _fly(opts: VehicleOptions, stop: _Stop) -> int:
    scenario = load_scenario(opts.scenario)
    if opts.algorithm:
        scenario = scenario.with_algorithm(opts.algorithm)
    mission = mission_for(scenario, opts.vehicle, setup_from(opts.setup))
    keys = KeyBuilder(opts.namespace)
    speed = opts.speed
    epoch = [time.time()]  # replaced by the start command

    def clock() -> float:
        return (time.time() - epoch[0]) * speed

    control: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    gate = ControlGate(opts.run_id, scenario.timing.dt / speed)
    token: ZenohLivelinessToken | None = None
    try:
        transport = ZenohTransport.client(
            opts.connect,
            allow_remote=opts.allow_remote,
            blocking_keys=(keys.telemetry_all(),),
            auth=Credentials.read(opts.credentials) if opts.credentials is not None else None,
            tls=TlsFiles(ca=opts.tls_ca) if opts.tls_ca is not None else None,
        )
    except ZenohError as exc:
        why = " ".join(str(exc).split(" at ")[0].split())
        who = "with" if opts.credentials is not None else "without"
        stop.set(
            f"no router at {', '.join(opts.connect)} accepted this session ({who} credentials):"
            f" {why}",
            EXIT_NO_ROUTER,
        )
        return EXIT_NO_ROUTER
    try:
        fast, slow = channel_params(scenario)
        rng = np.random.default_rng([scenario.seed, opts.vehicle, secrets.randbits(32)])
        channel = DualChannel(
            transport, keys, opts.vehicle, mission.neighbours, fast, slow, clock, rng
        )
        transport.subscribe(keys.ctl_all(), lambda _key, payload: control.put(payload))
        seen_orchestrator = threading.Event()

        def on_orchestrator(_key: str, alive: bool) -> None:
            if alive:
                seen_orchestrator.set()
            elif seen_orchestrator.is_set():
                stop.set("orchestrator gone", EXIT_ORPHANED)

        transport.subscribe_liveliness(keys.alive_orchestrator(), on_orchestrator)
        presence: queue.SimpleQueue[tuple[str, bool, float]] = queue.SimpleQueue()
        transport.subscribe_liveliness(
            keys.alive_vehicles(), lambda key, alive: presence.put((key, alive, clock()))
        )
        token = transport.declare_liveliness(keys.alive(opts.vehicle))
        start = opts.epoch if opts.epoch is not None else _wait_for_start(control, stop, opts, gate)
        if start is None:
            return stop.code if stop.event.is_set() else EXIT_NO_START
        epoch[0] = start
        vehicle = _Vehicle(
            opts, scenario, mission, transport, channel, control, stop, keys, presence, gate
        )
        vehicle.epoch = start
        vehicle.clock = clock
        return vehicle.run()
    finally:
        if token is not None:
            token.undeclare()
        transport.close()


def _wait_for_start(
    control: queue.SimpleQueue[bytes], stop: _Stop, opts: VehicleOptions, gate: ControlGate
) -> float | None:
    """The epoch (wall s) of this run's first plausible start (see :mod:`agents.control_gate`),
    or None on a stop or after ``opts.start_timeout``."""
    deadline = time.monotonic() + opts.start_timeout
    while not stop.event.is_set() and time.monotonic() < deadline:
        try:
            payload = control.get(timeout=0.1)
        except queue.Empty:
            continue
        try:
            msg = decode(payload)
        except DecodeError:
            continue
        if isinstance(msg, StartMsg):
            if gate.admit_start(msg, time.time()):
                return msg.epoch
            continue
        # a fault or hang before the start is dropped (nothing flies yet): only counted if foreign
        admitted = isinstance(msg, StopMsg | FaultCmd | HangCmd) and gate.admit(msg)
        if admitted and isinstance(msg, StopMsg) and not opts.ignore_sigterm:
            stop.set(f"stop: {msg.reason}")
    return None


@dataclass
class _Vehicle:
    """The running vehicle: the actuator thread and the control loop (see the module doc)."""

    opts: VehicleOptions
    scenario: Scenario
    mission: Mission
    transport: ZenohTransport
    channel: DualChannel
    control: queue.SimpleQueue[bytes]
    stop: _Stop
    keys: KeyBuilder
    presence: queue.SimpleQueue[tuple[str, bool, float]]  # (alive key, present, clock time s)
    gate: ControlGate
    epoch: float = 0.0  # wall-clock time of step 0
    clock: Callable[[], float] = time.time
    # shared between the two threads, under `cond`
    cond: threading.Condition = field(default_factory=threading.Condition)
    k: int | None = None  # the step whose measurement `x` is current (its input not yet applied)
    x: FloatArray = field(default_factory=lambda: np.zeros(4))
    done: bool = False  # the actuator ran the last step (or stopped)
    awaiting: bool = False  # the control loop waits for a measurement (wake it at the tick)
    last_row: TelemetryMsg | None = None  # the latest telemetry row published
    hang: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self.actuator = Actuator(self.mission.model)
        self.telemetry_key = self.keys.telemetry(self.opts.vehicle)
        self.boot = secrets.randbits(48)
        self.period = self.scenario.timing.dt / self.opts.speed  # s of wall time per step
        # wall s after each tick at which this vehicle starts computing (control_phase)
        self.phase = (
            control_phase(self.scenario, self.opts.vehicle, self.opts.stagger) * self.period
        )

    # ------------------------------------------------------------------ both threads

    def run(self) -> int:
        dt = self.scenario.timing.dt
        k0 = max(0, math.ceil(self.clock() / dt - 1e-9))
        x0 = (
            initial_state_at(
                self.mission.model, np.asarray(self.opts.initial_state), self.opts.initial_step, k0
            )
            if self.opts.initial_state is not None
            else self.mission.initial_state()
        )
        node = VehicleNode(self.mission, boot=self.boot, start=k0 * dt)
        plant = threading.Thread(
            target=self._actuate, args=(k0, x0, node), name="actuator", daemon=True
        )
        plant.start()
        try:
            self._control_loop(node)
        finally:
            # no-op when already set (keeps the first reason)
            self.stop.set("scenario over" if self.done else "control loop ended")
            with self.cond:
                self.cond.notify_all()
            plant.join(timeout=5.0)
            self.channel.close()
        return self.stop.code

    def _publish_row(self, row: TelemetryMsg) -> None:
        """Publish a telemetry row (caller holds `cond`, so rows leave in step order)."""
        self.transport.publish(self.telemetry_key, encode(row))
        self.last_row = row

    # ------------------------------------------------------------------ actuator thread

    def _wait_until(self, wall: float, *, drain: bool = False) -> bool:
        """Sleep until wall-clock time ``wall``; False when told to stop first. ``drain``
        (actuator thread only): take the control commands meanwhile (a stop before step 0)."""
        while True:
            if drain:
                self._drain_control()
            left = wall - time.time()
            if left <= 0:
                return True
            if self.stop.event.wait(min(left, _WAIT_SLICE)):
                return False

    def _actuate(self, k0: int, x0: FloatArray, node: VehicleNode) -> None:
        try:
            self._actuate_steps(k0, x0, node)
        finally:
            with self.cond:
                self.done = True
                self.cond.notify_all()

    def _actuate_steps(self, k: int, x: FloatArray, node: VehicleNode) -> None:
        steps, model, dt = self.scenario.steps, self.mission.model, self.scenario.timing.dt
        if k >= steps or not self._wait_until(self.epoch + k * self.period, drain=True):
            return
        with self.cond:
            self.k, self.x = k, x.copy()
            self.cond.notify_all()
        while True:
            if not self._wait_until(self.epoch + (k + 1) * self.period):
                return
            self._drain_control()
            # every boundary passed since the last one (more than one after a stall)
            elapsed = int((time.time() - self.epoch) / self.period + 1e-9)
            end = min(steps, max(k + 1, elapsed))
            with self.cond:
                for j in range(k, end):
                    u, source = self.actuator.input_for(j, x)
                    if source != "command":
                        self._publish_row(
                            watchdog_row(
                                self.last_row,
                                vid=self.opts.vehicle,
                                boot=self.boot,
                                k=j,
                                t=j * dt,
                                x=x,
                                u=u,
                                source=source,
                                actuator=self.actuator,
                                deadline_misses=self.actuator.watchdog_steps,
                            )
                        )
                    x = model.step(x, u)
                k = end
                self.k, self.x = k, x.copy()
                if self.awaiting:  # else it sleeps until its phase, and reads k then
                    self.cond.notify_all()
            if k >= steps or self.stop.event.is_set():
                return

    def _drain_control(self) -> None:
        """Obey the control commands of this run (:mod:`agents.control_gate`), count others."""
        me, gate = self.opts.vehicle, self.gate
        while not self.control.empty():  # (an empty queue is the usual case: no raise then)
            try:
                payload = self.control.get_nowait()
            except queue.Empty:
                return
            try:
                msg = decode(payload)
            except DecodeError:
                continue
            if not isinstance(msg, StartMsg | StopMsg | FaultCmd | HangCmd) or not gate.admit(msg):
                continue
            if isinstance(msg, StopMsg) and not self.opts.ignore_sigterm:
                self.stop.set(f"stop: {msg.reason}")
            elif isinstance(msg, FaultCmd) and msg.vehicle == me:
                self.channel.apply(msg)
            elif isinstance(msg, HangCmd) and msg.vehicle == me:
                self.hang.set()

    def _with_runtime_counters(self, row: TelemetryMsg) -> TelemetryMsg:
        """``row`` plus the counters only the runtime knows, each only once it is not zero (in
        one copy of the row, or none): the actuator's ``watchdog_steps`` (and
        ``watchdog_brake_from``); the copies the channels' duplication and reordering models
        injected (``rx_duplicated``, ``rx_reordered``: cumulative, both channels, so that a
        live run can check that every injected duplicate was counted); what the flood cap
        (bus/rx_cap.py) dropped (``rx_overflow``) and clipped (``rx_truncated``); the control
        commands refused (``ctl_foreign``, ``ctl_implausible_start``: agents/control_gate.py)."""
        extra: dict[str, int] = self.gate.counters()
        if self.actuator.watchdog_steps:
            extra["watchdog_steps"] = self.actuator.watchdog_steps
            if self.actuator.brake_from is not None:
                extra["watchdog_brake_from"] = self.actuator.brake_from
        duplicated, reordered = self.channel.injected()
        if duplicated or reordered:
            extra["rx_duplicated"] = duplicated
            extra["rx_reordered"] = reordered
        budget = self.channel.rx_budget
        if any(budget.overflow.values()) or any(budget.truncated.values()):
            extra["rx_overflow"] = sum(budget.overflow.values())
            extra["rx_truncated"] = sum(budget.truncated.values())
        if not extra:
            return row
        return replace(row, counters={**row.counters, **extra})

    def _drain_presence(self, node: VehicleNode) -> None:
        """Hand the liveliness changes of the other vehicles to the node (tokens withdrawn
        when a process dies: its neighbours declare it lost at once, see
        :meth:`VehicleNode.on_presence`)."""
        while not self.presence.empty():
            try:
                key, alive, at = self.presence.get_nowait()
            except queue.Empty:
                return
            vid = self.keys.parse_alive_key(key)
            if vid is not None and vid != self.opts.vehicle:
                node.on_presence(vid, alive, at)

    # ------------------------------------------------------------------ control loop

    def _next_measurement(self, after: int | None) -> tuple[int, FloatArray] | None:
        """The newest measurement of a step after ``after``; None once the run is over."""
        with self.cond:
            while True:
                if self.stop.event.is_set() or self.done:
                    return None
                if self.k is not None and (after is None or self.k > after):
                    return self.k, self.x.copy()
                self.awaiting = True
                try:
                    self.cond.wait(_WAIT_SLICE)
                finally:
                    self.awaiting = False

    def _sleep_until_phase(self, wall: float) -> None:
        """Sleep until wall-clock time ``wall`` (the next step's phase), or until the run is
        over. Only the end of the run (or a stop) wakes it, not the measurement of the tick:
        the measurement is read once awake, so a vehicle with a phase wakes once per step."""
        with self.cond:
            while not (self.stop.event.is_set() or self.done):
                left = wall - time.time()
                if left <= 0:
                    return
                self.cond.wait(min(left, _WAIT_SLICE))

    def _control_loop(self, node: VehicleNode) -> None:
        dt = self.scenario.timing.dt
        last: int | None = None
        while True:
            if self.phase > 0.0 and last is not None:
                self._sleep_until_phase(self.epoch + (last + 1) * self.period + self.phase)
            got = self._next_measurement(last)
            if got is None:
                return
            if self.hang.is_set():
                # a hung control loop (test fault): no more plans, the actuator brakes; blocked
                # until the process is told to stop or the actuator has run the last step
                while not self.stop.event.wait(_WAIT_SLICE) and not self.done:
                    pass
                return
            k, x = got
            last = k
            t_k = k * dt
            if self.phase > 0.0 and not self._wait_until(self.epoch + k * self.period + self.phase):
                return
            late = time.time() - (self.epoch + k * self.period + self.phase)
            node.begin_step(k, t_k)
            self._drain_presence(node)
            for rx in self.channel.poll():
                node.on_payload(rx.channel, rx.sender, rx.payload, rx.released_at)
            node.deadline_misses = self.actuator.watchdog_steps
            out = node.control(k, t_k, x, step_late_ms=max(0.0, late) * 1e3)
            row = self._with_runtime_counters(out.telemetry)
            with self.cond:
                accepted = self.k == k and not self.done
                if accepted:
                    self.actuator.command(k, out.decision.inputs)
                    self._publish_row(row)
            if accepted:
                self.channel.send(encode(replace(out.plan, sent_at=self.clock())))
