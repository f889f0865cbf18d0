"""Message types exchanged on the bus.

All times are seconds on the fleet's shared time axis (``t = 0`` at the start epoch); steps are
integers ``k`` with ``t_k = k * dt``. Positions are metres and velocities m/s in the common world
frame (x east, y north); inputs are accelerations in m/s^2 in the same frame.

These are plain data: the wire format lives in :mod:`bus.codec`, and nothing here validates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class Channel(StrEnum):
    """The two communication channels every vehicle has."""

    FAST = "fast"  # high-performance channel: latency below one step
    SLOW = "slow"  # low-performance backup: latency of several steps


class VehicleMode(StrEnum):
    """What a vehicle's controller is doing, as reported in plans and telemetry."""

    NORMAL = "normal"  # Problem 1, no fault known
    FAULTY = "faulty"  # my own fast channel failed (V_F = all neighbours)
    NEIGHBOUR_FAULTY = "neighbour_faulty"  # some neighbours' fast channels failed
    LOST_NEIGHBOUR = "lost_neighbour"  # a neighbour is silent on both channels
    FAILSAFE = "failsafe"  # braking to a stop, latched


@dataclass(frozen=True, slots=True)
class PlanMsg:
    """A vehicle's plan made at step ``step``: ``states[t]`` is the predicted state at step
    ``step + t`` (``t = 0..H``, ``states[0]`` the measured state) and ``inputs[t]`` the
    acceleration applied over ``[t_{step+t}, t_{step+t+1})`` (``t = 0..H-1``)."""

    sender: int
    boot: int  # random per process start: tells a restarted vehicle from its old self
    seq: int  # per-boot sequence number, +1 per published plan (same on both channels)
    step: int
    sent_at: float  # s, sender's clock on the shared time axis
    states: FloatArray  # shape (H+1, 4): px, py, vx, vy
    inputs: FloatArray  # shape (H, 2): ax, ay
    mode: VehicleMode = VehicleMode.NORMAL
    rate_limited: bool = False  # True when the plan obeys the input-rate bound (19f)
    degraded: bool = False  # True when no solve produced this plan this step: the shifted last
    # solved plan (the QP failed or overran), or braking; what the sender really flies, but not
    # a fresh solution of its problem
    acks: dict[int, tuple[int, ...]] | None = None  # neighbour id -> steps of the separating
    # planes the sender holds with it (agents.planes; None: the option is off, not on the wire)

    @property
    def horizon(self) -> int:
        return int(self.inputs.shape[0])


@dataclass(frozen=True, slots=True)
class TelemetryMsg:
    """Ground truth and controller health of one vehicle at one step (never faulted)."""

    sender: int
    boot: int
    step: int
    t: float  # s, shared time axis
    state: FloatArray  # shape (4,): true state at t_step
    applied: FloatArray  # shape (2,): input applied over [t_step, t_step+1)
    mode: VehicleMode
    faulty_neighbours: tuple[int, ...]  # V_F
    lost_neighbours: tuple[int, ...]
    info_age: dict[int, int]  # neighbour id -> age in steps of the plan used (k - m)
    solve_ms: float  # wall time of build + solve this step
    qp_status: str  # "solved", or why the plan was not applied
    fast_ok: bool  # my fast channel believed healthy (not own fault)
    slow_ok: bool
    deadline_misses: int  # cumulative
    qp_failures: int  # cumulative
    step_late_ms: float = 0.0  # how late the step started against the epoch grid
    counters: dict[str, int] = field(default_factory=dict)  # messages sent/received/rejected...
    problem: str = "P1"  # what the controller solved: P1, P3, fallback or failsafe
    fast_latency_ms: tuple[float, ...] = ()  # one-way latency of each fast plan taken this step


@dataclass(frozen=True, slots=True)
class StartMsg:
    """Orchestrator -> all: the run starts at wall-clock ``epoch`` (seconds, time.time()).

    ``run_id`` (here and in every control message) names the orchestrator's run: a vehicle
    obeys control only from the run id it was given on its command line."""

    epoch: float
    run_id: str


@dataclass(frozen=True, slots=True)
class StopMsg:
    """Orchestrator -> all: stop now and exit cleanly."""

    reason: str = ""
    run_id: str = ""


class FaultAction(StrEnum):
    FAIL = "fail"
    RESTORE = "restore"
    DEGRADE = "degrade"


@dataclass(frozen=True, slots=True)
class FaultCmd:
    """Orchestrator -> one vehicle: change the state of one of its channels."""

    vehicle: int
    channel: Channel
    action: FaultAction
    latency: float | None = None  # s, for DEGRADE
    loss: float | None = None  # probability in [0, 1], for DEGRADE
    duplicate: float | None = None  # probability in [0, 1] that a message is delivered twice
    reorder: float | None = None  # probability in [0, 1] that a copy is postponed (reordered)
    run_id: str = ""


@dataclass(frozen=True, slots=True)
class HangCmd:
    """Orchestrator -> one vehicle: a process fault for tests (scenario action ``hang``). The
    vehicle's control loop blocks (no more plans) until the process is told to stop, while its
    process, Zenoh session and actuator keep running (the actuator's watchdog brakes)."""

    vehicle: int
    run_id: str = ""


Message = PlanMsg | TelemetryMsg | StartMsg | StopMsg | FaultCmd | HangCmd
