"""The tables of a scenario file, one frozen dataclass each: ``[timing]``, ``[vehicle]``,
``[weights]``, ``[safety]``, ``[reconfiguration]``, ``[channels]``, ``[target]``, an entry of
``[[vehicles]]``, ``[[links]]``, ``[[formations]]`` and ``[[faults]]``, and ``[campaign]``.
:class:`~agents.scenario.schema.Scenario` holds one of each; ``scenarios/README.md`` documents
every key.

Units: times in seconds, positions in metres, velocities in m/s, inputs (accelerations) in
m/s^2, all in the common world frame (x east, y north). Vectors are ``(x, y)`` tuples of floats.
Plain, immutable data: only the loader (:mod:`agents.scenario.loader`) validates.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING, Any

from bus.messages import Channel, FaultAction

if TYPE_CHECKING:  # the campaign's families are parsed (and imported) only with [campaign]
    from agents.scenario.family_spec import FamilySpec

__all__ = [
    "Campaign",
    "Channels",
    "FaultEvent",
    "Formation",
    "Link",
    "ProcessAction",
    "ProcessFault",
    "Reconfiguration",
    "Safety",
    "Target",
    "Timing",
    "Vec2",
    "VehicleInit",
    "VehicleParams",
    "Weights",
]

Vec2 = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Timing:
    """Discretisation and length of the run."""

    dt: float  # s, > 0: sampling period (one control step)
    horizon: int  # steps, 2..200: MPC prediction horizon H
    duration: float  # s, >= dt: length of the run


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Homogeneous fleet model: per axis ``p' = v``, ``v' = -damping * v + u``."""

    damping: float  # 1/s, >= 0: velocity damping
    u_max: float  # m/s^2, > 0: input bound per axis, |u_x|, |u_y| <= u_max
    v_max: float  # m/s, > 0: velocity bound per axis


@dataclass(frozen=True, slots=True)
class Weights:
    """MPC cost weights (dimensionless multipliers on squared errors in SI units)."""

    q_position: float  # >= 0: tracking weight on position error to own target
    q_velocity: float  # >= 0: tracking weight on velocity error to target velocity
    r: float  # > 0: input weight
    s_position: float  # >= 0: formation weight on relative position error (matrix S)
    s_velocity: float  # >= 0: formation weight on relative velocity error
    slack_linear: float  # >= 0: linear penalty on collision-constraint slack (far steps)
    slack_quadratic: float  # >= 0: quadratic penalty on collision-constraint slack


@dataclass(frozen=True, slots=True)
class Safety:
    d_min: float  # m, > 0: minimum allowed distance between any two vehicles


@dataclass(frozen=True, slots=True)
class Reconfiguration:
    """Parameters of the fault handling of Algorithm 2."""

    mu: float  # m/s^2 per replan per axis, > 0: input-rate bound (paper eq. 19f)
    recovery_hold: float  # s, >= 0: fast messages heard this long without gap -> recovered
    lost_after: float  # s, > channels.t_c: silent on both channels this long -> lost
    max_age: int  # steps, >= 1: plans older than this are never used
    tube: bool = True  # ablation switch: False drops the tube margin (rate limit and tails stay)
    planes: bool = False  # agreed separating planes for healthy pairs (agents.planes)


@dataclass(frozen=True, slots=True)
class Channels:
    """Nominal behaviour of the two channels (faults change it at run time)."""

    t_c: float  # s, > 0: fault detection timeout on the fast channel
    fast_latency: float  # s, 0 <= fast_latency < dt
    fast_jitter: float  # s, >= 0
    fast_loss: float  # probability in [0, 1)
    slow_latency: float  # s, >= 0
    slow_jitter: float  # s, >= 0
    slow_loss: float  # probability in [0, 1)


@dataclass(frozen=True, slots=True)
class Target:
    """Fleet reference point: ``position + velocity * t`` (m, m/s)."""

    position: Vec2  # m, at t = 0
    velocity: Vec2 = (0.0, 0.0)  # m/s

    def at(self, t: float) -> Vec2:
        """Reference point (m) at time ``t`` (s)."""
        return (self.position[0] + self.velocity[0] * t, self.position[1] + self.velocity[1] * t)


@dataclass(frozen=True, slots=True)
class VehicleInit:
    """One vehicle and its initial state."""

    id: int  # >= 1, unique
    position: Vec2  # m, at t = 0
    velocity: Vec2 = (0.0, 0.0)  # m/s, at t = 0


@dataclass(frozen=True, slots=True)
class Link:
    """An undirected edge of the interaction graph, normalised so that ``i < j``."""

    i: int
    j: int

    @property
    def between(self) -> tuple[int, int]:
        return (self.i, self.j)


@dataclass(frozen=True, slots=True)
class Formation:
    """Desired slot offsets (m) relative to the fleet reference point, in force from ``at`` (s)
    until the next formation. ``slots`` holds ``(vehicle id, offset)`` pairs sorted by id,
    exactly one per vehicle."""

    at: float
    slots: tuple[tuple[int, Vec2], ...]

    def offset(self, vid: int) -> Vec2:
        """Slot offset (m) of vehicle ``vid``; KeyError when it has none."""
        for slot_id, offset in self.slots:
            if slot_id == vid:
                return offset
        raise KeyError(f"vehicle {vid} has no slot in the formation at t = {self.at:g} s")

    def as_dict(self) -> dict[int, Vec2]:
        return dict(self.slots)


@dataclass(frozen=True, slots=True)
class FaultEvent:
    """One entry of the fault script: at time ``at`` (s) change ``vehicle``'s ``channel``."""

    at: float  # s, in [0, duration]
    vehicle: int
    channel: Channel
    action: FaultAction
    latency: float | None = None  # s, >= 0, only for DEGRADE
    loss: float | None = None  # probability in [0, 1), only for DEGRADE
    duplicate: float | None = None  # probability in [0, 1], only for DEGRADE
    reorder: float | None = None  # probability in [0, 1], only for DEGRADE


class ProcessAction(StrEnum):
    """Process faults of the fault script (``[[faults]]`` entries without a channel)."""

    KILL = "kill"  # SIGKILL the vehicle's process (sim: it stops, its plant coasts, no input)
    STOP = "stop"  # SIGSTOP it (sim: it is silent, its actuator's watchdog brakes)
    CONT = "cont"  # SIGCONT a stopped vehicle (it resumes: stall rule, failsafe first)
    HANG = "hang"  # its control loop blocks, process and session alive (watchdog brakes)
    RESTART = "restart"  # spawn a killed vehicle again, from its coasted state, new boot


@dataclass(frozen=True, slots=True)
class ProcessFault:
    """One process-fault entry of the fault script: at ``at`` (s) do ``action`` to ``vehicle``."""

    at: float  # s, in [0, duration]
    vehicle: int
    action: ProcessAction

    def to_dict(self) -> dict[str, Any]:
        return {"at": self.at, "vehicle": self.vehicle, "action": self.action.value}


@dataclass(frozen=True, slots=True)
class Campaign:
    """The optional ``[campaign]`` table: ranges of a Monte Carlo safety campaign
    (``fleet campaign``, :mod:`orchestrator.campaign`).

    Every range is a closed interval ``(low, high)`` with ``low <= high``; each run draws a value
    uniformly from it (integers uniformly among the integers in it). ``None`` means "not drawn":
    the scenario's own value is kept. Each run replaces the fault script with fast-channel
    failures of ``faulty_count`` distinct vehicles drawn from ``faulty``, each failing at its own
    time drawn from ``fault_time`` (never restored). When ``command_time`` is set, each run's
    formation schedule is ``formations[0]`` followed, from the drawn command time, by
    ``formations[0]`` scaled and rotated about its slots' centroid (later formations of the
    file are not flown).

    With ``families`` (the ``[campaign.families]`` table, :mod:`agents.scenario.family_spec`) every
    run builds a new fleet, formations and fault script instead (:mod:`orchestrator.families`);
    only ``fault_time``, ``delay_steps``, ``fast_loss`` and ``slow_loss`` are then read.
    """

    fault_time: tuple[float, float]  # s, within [0, timing.duration]
    faulty: tuple[int, ...]  # candidate vehicle ids, sorted, non-empty (file: "any" = all)
    faulty_count: tuple[int, int] = (1, 1)  # vehicles per run, 0 <= low <= high <= len(faulty)
    delay_steps: tuple[int, int] | None = None  # slow-channel delay d, steps, 1..max_age
    fast_loss: tuple[float, float] | None = None  # probability per message, [0, 1)
    slow_loss: tuple[float, float] | None = None  # probability per message, [0, 1)
    formation_scale: tuple[float, float] | None = None  # factor > 0 on formations[0]
    formation_rotation: tuple[float, float] | None = None  # degrees (counter-clockwise)
    command_time: tuple[float, float] | None = None  # s, (0, duration]; with scale/rotation
    families: FamilySpec | None = None  # [campaign.families]: draw scenario families

    OPTIONAL_RANGES = (
        "delay_steps",
        "fast_loss",
        "slow_loss",
        "formation_scale",
        "formation_rotation",
        "command_time",
    )

    def to_dict(self) -> dict[str, Any]:
        """The table in the file's layout (``faulty`` as the list of ids; unset ranges left
        out), so that parsing it gives this campaign back."""
        out: dict[str, Any] = {"fault_time": list(self.fault_time)}
        if self.families is None:  # a family campaign draws its own faulty vehicles
            out["faulty"] = list(self.faulty)
            out["faulty_count"] = list(self.faulty_count)
        for key in self.OPTIONAL_RANGES:
            value = getattr(self, key)
            if value is not None:
                out[key] = list(value)
        if self.families is not None:
            out["families"] = self.families.to_dict()
        return out
