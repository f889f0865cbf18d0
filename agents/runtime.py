"""The live vehicle process: one vehicle, its own Zenoh session, a real-time loop.

Only this module and ``agents/__main__.py`` touch processes, clocks and the network; the
decisions are :class:`agents.vehicle.VehicleNode`'s, exactly as in the simulated runner.

Time: the shared axis is ``t = (time.time() - epoch) * speed`` seconds, ``epoch`` broadcast by
the orchestrator; step ``k`` starts at ``t_k = k dt``. The loop stays on that grid: a step that
starts late is counted (``step_late_ms``); when the host stalls for more than a step, the skipped
steps are integrated with the held input (the plant does not stop) and counted as deadline
misses, so the vehicle never drifts off the fleet's grid.

The process exits cleanly on a stop command, SIGINT or SIGTERM, and by itself when the
orchestrator dies (parent-death signal, a changed parent pid, or the orchestrator's liveliness
token disappearing).
"""

from __future__ import annotations

import ctypes
import math
import os
import queue
import secrets
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from types import FrameType

import numpy as np
import numpy.typing as npt

from agents.mission import Mission, channel_params, mission_for
from agents.vehicle import VehicleNode
from bus.channel import DualChannel
from bus.codec import DecodeError, decode, encode
from bus.keys import KeyBuilder
from bus.messages import FaultCmd, StartMsg, StopMsg
from bus.zenoh_transport import ZenohLivelinessToken, ZenohTransport
from orchestrator.scenario import Scenario, load_scenario

FloatArray = npt.NDArray[np.float64]

EXIT_OK = 0
EXIT_ORPHANED = 3  # the orchestrator died
EXIT_NO_START = 4  # no start command arrived in time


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
    initial_state: tuple[float, float, float, float] | None = None  # restart: where it is now
    start_timeout: float = 60.0  # s of wall time to wait for the start command


def _set_parent_death_signal() -> None:
    """Ask Linux to send SIGTERM when the parent dies (no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


class _Stop:
    """Why the loop must end (set from signal handlers and Zenoh callbacks)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.reason = ""
        self.code = EXIT_OK

    def set(self, reason: str, code: int = EXIT_OK) -> None:
        if not self.event.is_set():
            self.reason, self.code = reason, code
            self.event.set()


def run_vehicle(opts: VehicleOptions) -> int:
    """Run one vehicle until the end of the scenario or a stop; returns the exit code."""
    _set_parent_death_signal()
    if opts.parent_pid is not None and os.getppid() != opts.parent_pid:
        return EXIT_ORPHANED  # the parent died before we could ask to be told
    stop = _Stop()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set(f"signal {signal.Signals(signum).name}")

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    scenario = load_scenario(opts.scenario)
    if opts.algorithm:
        scenario = scenario.with_algorithm(opts.algorithm)
    mission = mission_for(scenario, opts.vehicle)
    keys = KeyBuilder(opts.namespace)
    speed = opts.speed
    epoch = [time.time()]  # replaced by the start command

    def clock() -> float:
        return (time.time() - epoch[0]) * speed

    control: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    token: ZenohLivelinessToken | None = None
    transport = ZenohTransport.client(
        opts.connect, allow_remote=opts.allow_remote, blocking_keys=(keys.telemetry_all(),)
    )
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
        token = transport.declare_liveliness(keys.alive(opts.vehicle))
        start = _wait_for_start(control, stop, opts)
        if start is None:
            return stop.code if stop.event.is_set() else EXIT_NO_START
        epoch[0] = start.epoch
        return _loop(opts, scenario, mission, transport, channel, control, stop, keys, clock)
    finally:
        if token is not None:
            token.undeclare()
        transport.close()


def _wait_for_start(
    control: queue.SimpleQueue[bytes], stop: _Stop, opts: VehicleOptions
) -> StartMsg | None:
    deadline = time.monotonic() + opts.start_timeout
    while not stop.event.is_set() and time.monotonic() < deadline:
        if opts.parent_pid is not None and os.getppid() != opts.parent_pid:
            stop.set("parent died", EXIT_ORPHANED)
            return None
        try:
            payload = control.get(timeout=0.1)
        except queue.Empty:
            continue
        try:
            msg = decode(payload)
        except DecodeError:
            continue
        if isinstance(msg, StartMsg):
            return msg
        if isinstance(msg, StopMsg):
            stop.set(f"stop: {msg.reason}")
    return None


def _loop(
    opts: VehicleOptions,
    scenario: Scenario,
    mission: Mission,
    transport: ZenohTransport,
    channel: DualChannel,
    control: queue.SimpleQueue[bytes],
    stop: _Stop,
    keys: KeyBuilder,
    clock: Callable[[], float],
) -> int:
    dt, speed = scenario.timing.dt, opts.speed
    period = dt / speed  # s of wall time per step
    now_t = clock()
    k = max(0, math.ceil(now_t / dt - 1e-9))
    x: FloatArray = (
        np.asarray(opts.initial_state, dtype=np.float64)
        if opts.initial_state is not None
        else mission.initial_state()
    )
    boot = secrets.randbits(48)
    node = VehicleNode(mission, boot=boot, start=k * dt)
    telemetry_key = keys.telemetry(opts.vehicle)
    applied = np.zeros(2)
    epoch_wall = time.time() - now_t / speed
    while k < scenario.steps and not stop.event.is_set():
        target = epoch_wall + k * period
        wait = target - time.time()
        if wait > 0 and stop.event.wait(wait):
            break
        if opts.parent_pid is not None and os.getppid() != opts.parent_pid:
            stop.set("parent died", EXIT_ORPHANED)
            break
        late = time.time() - target
        if late >= period:
            # the host stalled past a whole step: the plant moved on with the held input
            skipped = int(late // period)
            for _ in range(skipped):
                x = mission.model.step(x, applied)
            k += skipped
            node.deadline_misses += skipped
            if k >= scenario.steps:
                break
            target = epoch_wall + k * period
            late = time.time() - target
        t_k = k * dt
        while True:
            try:
                payload = control.get_nowait()
            except queue.Empty:
                break
            _on_control(payload, opts.vehicle, channel, stop)
        for rx in channel.poll():
            node.on_payload(rx.channel, rx.sender, rx.payload, rx.released_at)
        out = node.control(k, t_k, x, step_late_ms=max(0.0, late) * 1e3)
        channel.send(encode(replace(out.plan, sent_at=clock())))  # stamped as it leaves
        transport.publish(telemetry_key, encode(out.telemetry))
        applied = out.decision.applied
        x = mission.model.step(x, applied)
        if time.time() > target + period:
            node.deadline_misses += 1
        k += 1
    channel.close()
    return stop.code


def _on_control(payload: bytes, me: int, channel: DualChannel, stop: _Stop) -> None:
    try:
        msg = decode(payload)
    except DecodeError:
        return
    if isinstance(msg, StopMsg):
        stop.set(f"stop: {msg.reason}")
    elif isinstance(msg, FaultCmd) and msg.vehicle == me:
        channel.apply(msg)
