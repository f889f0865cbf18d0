"""The scenario schema and its loader: the one description of a run that every part of the fleet
(simulator, live orchestrator, vehicles, result files) reads.

A scenario is a TOML file; ``scenarios/README.md`` (section "Scenario file reference") documents
every key. :func:`load_scenario` reads a file, :func:`parse_scenario` validates an already parsed
mapping (TOML or JSON), and both return a :class:`Scenario` or raise :class:`ScenarioError`
naming the dotted key path of the first problem found.

Units: times in seconds, steps are integers ``k`` with ``t_k = k * dt``, positions in metres,
velocities in m/s, inputs (accelerations) in m/s^2, all in the common world frame (x east,
y north). Vectors are ``(x, y)`` tuples of floats.

The dataclasses are plain, immutable data: only the loader validates, so a :class:`Scenario` built
by hand is not checked. The ``with_*`` / ``without_faults`` helpers keep a valid scenario valid.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

from agents.algorithm import Algorithm
from bus.messages import Channel, FaultAction
from orchestrator.family_spec import FamilySpec, FamilySpecError, parse_family_spec
from orchestrator.scenario_checks import (
    MAX_ACCEL,
    MAX_COLLISION_ROWS,
    MAX_COORD,
    MAX_D_MIN,
    MAX_DAMPING,
    MAX_DT,
    MAX_FAULTS,
    MAX_FILE_BYTES,
    MAX_FORMATIONS,
    MAX_SEED,
    MAX_STEPS,
    MAX_TIME,
    MAX_VEHICLE_ID,
    MAX_VEHICLE_STEPS,
    MAX_VEHICLES,
    MAX_VELOCITY,
    MAX_WEIGHT,
    MIN_ACCEL,
    MIN_D_MIN,
    MIN_DT,
    MIN_INPUT_WEIGHT,
    MIN_VELOCITY,
    Invalid,
    Table,
    as_table,
    describe,
    fail,
    fmt,
    join,
    key_name,
    read_enum,
    read_float,
    read_int,
    read_name,
    read_str,
    read_tables,
    read_vec2,
    shown,
    slot_key,
)

__all__ = [
    "SPACING_TOL",
    "TIME_EPS",
    "Algorithm",
    "Campaign",
    "Channel",
    "Channels",
    "FaultAction",
    "FaultEvent",
    "Formation",
    "Link",
    "ProcessAction",
    "ProcessFault",
    "Reconfiguration",
    "Safety",
    "Scenario",
    "ScenarioError",
    "Target",
    "Timing",
    "Vec2",
    "VehicleInit",
    "VehicleParams",
    "Weights",
    "load_scenario",
    "parse_scenario",
]

Vec2 = tuple[float, float]

TIME_EPS = 1e-9
"""s (or steps): tolerance for comparing times computed as ``k * dt`` in floating point."""

MIN_NEIGHBOURS = 2
"""Every vehicle needs at least this many neighbours so a fault can be isolated (paper III.A)."""

SPACING_TOL = 1e-6
"""m: tolerance of the checks that commanded slots keep ``safety.d_min`` (exactly ``d_min`` is
accepted; only rounding below it is forgiven: 1 um, the controller's row margin over ``d_min``,
so a campaign's most shrunk formation and every run it draws pass the same check)."""


class ScenarioError(Exception):
    """A scenario that cannot be read or is invalid.

    ``source`` is the file (or ``"<scenario>"``), ``path`` the dotted key path of the offending
    value (``timing.dt``, ``vehicles[2].id``, ``formations[1].slots.3``; ``<file>`` when the file
    cannot be read, ``<toml>`` when it is not valid TOML) and ``reason`` what is wrong.
    """

    def __init__(self, source: str, path: str, reason: str) -> None:
        super().__init__(f"{source}: {path}: {reason}")
        self.source = source
        self.path = path
        self.reason = reason

    def __reduce__(self) -> tuple[type[ScenarioError], tuple[str, str, str]]:
        return (type(self), (self.source, self.path, self.reason))


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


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

    With ``families`` (the ``[campaign.families]`` table, :mod:`orchestrator.family_spec`) every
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


@dataclass(frozen=True, slots=True)
class Scenario:
    """A complete, validated run description (see the module docstring for units).

    ``vehicles`` is sorted by id; ``links`` keeps the file order (each normalised ``i < j``);
    ``formations`` is strictly increasing in ``at`` with the first at 0; ``faults`` is sorted by
    ``at`` (stable, so events at the same time keep their file order). ``process_faults`` holds
    the ``[[faults]]`` entries with a process action (kill, stop, cont, hang, restart), sorted
    the same way.
    """

    name: str
    description: str
    seed: int
    algorithm: Algorithm
    timing: Timing
    vehicle: VehicleParams
    weights: Weights
    safety: Safety
    reconfiguration: Reconfiguration
    channels: Channels
    target: Target
    vehicles: tuple[VehicleInit, ...]
    links: tuple[Link, ...]
    formations: tuple[Formation, ...]
    faults: tuple[FaultEvent, ...] = ()
    campaign: Campaign | None = None  # the optional [campaign] table (fleet campaign only)
    process_faults: tuple[ProcessFault, ...] = ()  # [[faults]] with a process action, by at

    # ---- graph ------------------------------------------------------------------------------

    @property
    def vehicle_ids(self) -> tuple[int, ...]:
        """All vehicle ids, sorted."""
        return tuple(sorted(v.id for v in self.vehicles))

    def vehicle_init(self, vid: int) -> VehicleInit:
        """Initial state of vehicle ``vid``; KeyError when it is not defined."""
        for v in self.vehicles:
            if v.id == vid:
                return v
        raise KeyError(f"vehicle {vid} is not defined")

    def neighbours(self, vid: int) -> tuple[int, ...]:
        """Ids of ``vid``'s neighbours in the interaction graph, sorted; KeyError for an
        undefined vehicle."""
        if vid not in self.vehicle_ids:
            raise KeyError(f"vehicle {vid} is not defined")
        found = {link.j if link.i == vid else link.i for link in self.links if vid in link.between}
        return tuple(sorted(found))

    @property
    def edges(self) -> tuple[tuple[int, int], ...]:
        """All links as ``(i, j)`` with ``i < j``, sorted."""
        return tuple(sorted(link.between for link in self.links))

    # ---- formation and targets ----------------------------------------------------------------

    def formation_at(self, t: float) -> Formation:
        """The formation in force at time ``t`` (s): the last one with ``at <= t`` (within
        :data:`TIME_EPS`, so step times ``k * dt`` switch on the intended step). Times before 0
        get the first formation."""
        current = self.formations[0]
        for formation in self.formations[1:]:
            if formation.at > t + TIME_EPS:
                break
            current = formation
        return current

    def slot(self, vid: int, t: float) -> Vec2:
        """Vehicle ``vid``'s slot offset (m) relative to the reference point at time ``t`` (s)."""
        return self.formation_at(t).offset(vid)

    def desired_offset(self, i: int, j: int, t: float) -> Vec2:
        """Desired relative position ``r_ij = slot_i - slot_j`` (m) at time ``t`` (s)."""
        formation = self.formation_at(t)
        a = formation.offset(i)
        b = formation.offset(j)
        return (a[0] - b[0], a[1] - b[1])

    def target_position(self, vid: int, t: float) -> Vec2:
        """Vehicle ``vid``'s target (m) at time ``t`` (s):
        ``target.position + target.velocity * t + slot_vid(t)``."""
        ref = self.target.at(t)
        s = self.slot(vid, t)
        return (ref[0] + s[0], ref[1] + s[1])

    # ---- timing -------------------------------------------------------------------------------

    @property
    def steps(self) -> int:
        """Number of control steps in the run, ``round(duration / dt)``."""
        return round(self.timing.duration / self.timing.dt)

    @property
    def slow_delay_steps(self) -> int:
        """Nominal slow-channel delay ``d`` in steps: ``(d-1) dt < slow_latency <= d dt``."""
        return max(0, math.ceil(self.channels.slow_latency / self.timing.dt - TIME_EPS))

    def first_step_at(self, t: float) -> int:
        """The first step ``k`` with ``k * dt >= t`` (within :data:`TIME_EPS`), e.g. the step on
        which a fault scripted at ``t`` (s) takes effect."""
        return max(0, math.ceil(t / self.timing.dt - TIME_EPS))

    # ---- variants -----------------------------------------------------------------------------

    def with_algorithm(self, algorithm: Algorithm | str) -> Scenario:
        """The same scenario flown with another algorithm (ValueError for an unknown name)."""
        return replace(self, algorithm=Algorithm(algorithm))

    def without_faults(self) -> Scenario:
        """The same scenario with an empty fault script."""
        return replace(self, faults=(), process_faults=())

    def with_seed(self, seed: int) -> Scenario:
        """The same scenario with another random seed (an int >= 0)."""
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0 (got {seed!r})")
        return replace(self, seed=seed)

    # ---- serialisation ------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable plain dict in the scenario file's own layout, so that
        ``parse_scenario(scenario.to_dict()) == scenario``."""
        faults: list[dict[str, Any]] = []
        for event in self.faults:
            entry: dict[str, Any] = {
                "at": event.at,
                "vehicle": event.vehicle,
                "channel": event.channel.value,
                "action": event.action.value,
            }
            if event.latency is not None:
                entry["latency"] = event.latency
            if event.loss is not None:
                entry["loss"] = event.loss
            if event.duplicate is not None:
                entry["duplicate"] = event.duplicate
            if event.reorder is not None:
                entry["reorder"] = event.reorder
            faults.append(entry)
        if self.process_faults:  # one script in time order (stable: channel entries first)
            faults = sorted(
                [*faults, *(ev.to_dict() for ev in self.process_faults)], key=lambda e: e["at"]
            )
        return {
            "name": self.name,
            "description": self.description,
            "seed": self.seed,
            "algorithm": self.algorithm.value,
            "timing": asdict(self.timing),
            "vehicle": asdict(self.vehicle),
            "weights": asdict(self.weights),
            "safety": asdict(self.safety),
            "reconfiguration": asdict(self.reconfiguration),
            "channels": asdict(self.channels),
            "target": {
                "position": list(self.target.position),
                "velocity": list(self.target.velocity),
            },
            "vehicles": [
                {"id": v.id, "position": list(v.position), "velocity": list(v.velocity)}
                for v in self.vehicles
            ],
            "links": [{"between": [link.i, link.j]} for link in self.links],
            "formations": [
                {"at": f.at, "slots": {str(vid): list(offset) for vid, offset in f.slots}}
                for f in self.formations
            ],
            "faults": faults,
            **({} if self.campaign is None else {"campaign": self.campaign.to_dict()}),
        }


# --------------------------------------------------------------------------------------------
# Loader
# --------------------------------------------------------------------------------------------


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file (see ``scenarios/README.md``)."""
    source = str(path)
    try:
        with Path(path).open("rb") as file:
            raw = file.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(source, "<file>", f"cannot read file: {exc.strerror or exc}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(source, "<file>", f"larger than {MAX_FILE_BYTES} bytes")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, "<toml>", f"not valid UTF-8: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "<toml>", str(exc)) from None
    except RecursionError:
        raise ScenarioError(source, "<toml>", "arrays or tables nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise ScenarioError(source, "<toml>", str(exc)) from None
    return parse_scenario(data, source)


def parse_scenario(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate an already parsed scenario (TOML tables or the JSON of :meth:`Scenario.to_dict`)
    and build the :class:`Scenario`. Raises :class:`ScenarioError` for the first problem."""
    try:
        return _parse(data)
    except Invalid as exc:
        raise ScenarioError(source, exc.path, exc.reason) from None


def _parse(data: Mapping[str, Any]) -> Scenario:
    top = Table(
        data,
        "",
        required=(
            "name",
            "timing",
            "vehicle",
            "weights",
            "safety",
            "reconfiguration",
            "channels",
            "target",
            "vehicles",
            "links",
            "formations",
        ),
        optional=("description", "seed", "algorithm", "faults", "campaign"),
    )

    name = read_name(top["name"], "name")
    description = read_str(top["description"], "description") if top.has("description") else ""
    seed = read_int(top["seed"], "seed", ge=0, le=MAX_SEED) if top.has("seed") else 0
    algorithm = (
        read_enum(top["algorithm"], "algorithm", Algorithm)
        if top.has("algorithm")
        else Algorithm.RECONFIGURABLE
    )

    timing = _parse_timing(top["timing"])
    vehicle = _parse_vehicle_params(top["vehicle"])
    weights = _parse_weights(top["weights"])
    safety = _parse_safety(top["safety"])
    channels = _parse_channels(top["channels"], timing)
    reconfiguration = _parse_reconfiguration(top["reconfiguration"], channels)
    target = _parse_target(top["target"], vehicle)
    vehicles = _parse_vehicles(top["vehicles"], safety, vehicle, timing)
    ids = {v.id for v in vehicles}
    links = _parse_links(top["links"], ids, timing)
    formations = _parse_formations(top["formations"], ids)
    _check_linked_slots(formations, links, safety)
    faults = _parse_faults(top["faults"], ids, timing) if top.has("faults") else ()
    process_faults = _parse_process_faults(top["faults"], ids, timing) if top.has("faults") else ()
    campaign = (
        _parse_campaign(top["campaign"], ids, timing, vehicle, safety, reconfiguration, formations)
        if top.has("campaign")
        else None
    )

    return Scenario(
        name=name,
        description=description,
        seed=seed,
        algorithm=algorithm,
        timing=timing,
        vehicle=vehicle,
        weights=weights,
        safety=safety,
        reconfiguration=reconfiguration,
        channels=channels,
        target=target,
        vehicles=vehicles,
        links=links,
        formations=formations,
        faults=faults,
        campaign=campaign,
        process_faults=process_faults,
    )


def _parse_timing(raw: Any) -> Timing:
    t = Table(raw, "timing", ("dt", "horizon", "duration"))
    dt = read_float(t["dt"], t.p("dt"), ge=MIN_DT, le=MAX_DT)
    horizon = read_int(t["horizon"], t.p("horizon"), ge=2, le=200)
    duration = read_float(t["duration"], t.p("duration"), le=MAX_TIME)
    if duration < dt:
        fail(t.p("duration"), f"must be >= timing.dt = {fmt(dt)} (got {t['duration']!r})")
    steps = round(duration / dt)
    if steps > MAX_STEPS:
        fail(
            t.p("duration"),
            f"gives {steps} steps of timing.dt = {fmt(dt)} s, more than the limit of {MAX_STEPS}"
            f" steps (got {t['duration']!r})",
        )
    return Timing(dt=dt, horizon=horizon, duration=duration)


def _parse_vehicle_params(raw: Any) -> VehicleParams:
    t = Table(raw, "vehicle", ("damping", "u_max", "v_max"))
    return VehicleParams(
        damping=read_float(t["damping"], t.p("damping"), ge=0, le=MAX_DAMPING),
        u_max=read_float(t["u_max"], t.p("u_max"), ge=MIN_ACCEL, le=MAX_ACCEL),
        v_max=read_float(t["v_max"], t.p("v_max"), ge=MIN_VELOCITY, le=MAX_VELOCITY),
    )


def _parse_weights(raw: Any) -> Weights:
    keys = (
        "q_position",
        "q_velocity",
        "r",
        "s_position",
        "s_velocity",
        "slack_linear",
        "slack_quadratic",
    )
    t = Table(raw, "weights", keys)
    values = {
        key: read_float(t[key], t.p(key), ge=MIN_INPUT_WEIGHT if key == "r" else 0, le=MAX_WEIGHT)
        for key in keys
    }
    return Weights(**values)


def _parse_safety(raw: Any) -> Safety:
    t = Table(raw, "safety", ("d_min",))
    return Safety(d_min=read_float(t["d_min"], t.p("d_min"), ge=MIN_D_MIN, le=MAX_D_MIN))


def _parse_channels(raw: Any, timing: Timing) -> Channels:
    t = Table(
        raw,
        "channels",
        ("t_c", "fast_latency", "slow_latency"),
        ("fast_jitter", "fast_loss", "slow_jitter", "slow_loss"),
    )

    def zero_default(key: str, probability: bool = False) -> float:
        if not t.has(key):
            return 0.0
        if probability:
            return read_float(t[key], t.p(key), ge=0, lt=1)
        return read_float(t[key], t.p(key), ge=0, le=MAX_TIME)

    t_c = read_float(t["t_c"], t.p("t_c"), le=MAX_TIME)
    if t_c < timing.dt:
        fail(
            t.p("t_c"),
            f"must be >= timing.dt = {fmt(timing.dt)}: a fast channel is heard at most once a"
            f" step, so a shorter timeout fires between two messages (got {t['t_c']!r})",
        )
    fast_latency = read_float(t["fast_latency"], t.p("fast_latency"), ge=0)
    if fast_latency >= timing.dt:
        fail(
            t.p("fast_latency"),
            f"must be < timing.dt = {fmt(timing.dt)}: the fast channel's delay must be below"
            f" one step (got {t['fast_latency']!r})",
        )
    return Channels(
        t_c=t_c,
        fast_latency=fast_latency,
        fast_jitter=zero_default("fast_jitter"),
        fast_loss=zero_default("fast_loss", probability=True),
        slow_latency=read_float(t["slow_latency"], t.p("slow_latency"), ge=0, le=MAX_TIME),
        slow_jitter=zero_default("slow_jitter"),
        slow_loss=zero_default("slow_loss", probability=True),
    )


def _parse_reconfiguration(raw: Any, channels: Channels) -> Reconfiguration:
    t = Table(raw, "reconfiguration", ("mu", "recovery_hold", "lost_after", "max_age"), ("tube",))
    mu = read_float(t["mu"], t.p("mu"), ge=MIN_ACCEL, le=MAX_ACCEL)
    recovery_hold = read_float(t["recovery_hold"], t.p("recovery_hold"), ge=0, le=MAX_TIME)
    lost_after = read_float(t["lost_after"], t.p("lost_after"), le=MAX_TIME)
    if lost_after <= channels.t_c:
        fail(
            t.p("lost_after"),
            f"must be > channels.t_c = {fmt(channels.t_c)} (got {t['lost_after']!r})",
        )
    max_age = read_int(t["max_age"], t.p("max_age"), ge=1, le=MAX_STEPS)
    tube = True
    if t.has("tube"):
        if not isinstance(t["tube"], bool):
            fail(t.p("tube"), f"must be true or false (got {describe(t['tube'])})")
        tube = t["tube"]
    return Reconfiguration(
        mu=mu, recovery_hold=recovery_hold, lost_after=lost_after, max_age=max_age, tube=tube
    )


def _velocity(t: Table, vehicle: VehicleParams) -> Vec2:
    """The optional ``velocity`` of table ``t`` (m/s), each axis within ``vehicle.v_max``."""
    if not t.has("velocity"):
        return (0.0, 0.0)
    velocity = read_vec2(t["velocity"], t.p("velocity"), limit=math.inf)
    for axis, value in enumerate(velocity):
        if abs(value) > vehicle.v_max:
            fail(
                f"{t.p('velocity')}[{axis}]",
                f"must be in [-vehicle.v_max, vehicle.v_max] = [-{fmt(vehicle.v_max)},"
                f" {fmt(vehicle.v_max)}] m/s (got {t['velocity'][axis]!r})",
            )
    return velocity


def _parse_target(raw: Any, vehicle: VehicleParams) -> Target:
    t = Table(raw, "target", ("position",), ("velocity",))
    position = read_vec2(t["position"], t.p("position"), limit=MAX_COORD)
    return Target(position=position, velocity=_velocity(t, vehicle))


def _parse_vehicles(
    raw: Any, safety: Safety, vehicle: VehicleParams, timing: Timing
) -> tuple[VehicleInit, ...]:
    entries = read_tables(raw, "vehicles")
    if not entries:
        fail("vehicles", "must define at least one vehicle (got an empty list)")
    if len(entries) > MAX_VEHICLES:
        fail("vehicles", f"at most {MAX_VEHICLES} vehicles (got {len(entries)})")
    steps = round(timing.duration / timing.dt)
    if len(entries) * steps > MAX_VEHICLE_STEPS:
        fail(
            "vehicles",
            f"{len(entries)} vehicles for {steps} steps are {len(entries) * steps} vehicle-steps,"
            f" more than the limit of {MAX_VEHICLE_STEPS} (shorten timing.duration)",
        )
    seen: dict[int, int] = {}
    vehicles: list[VehicleInit] = []
    for index, entry in enumerate(entries):
        t = Table(entry, f"vehicles[{index}]", ("id", "position"), ("velocity",))
        vid = read_int(t["id"], t.p("id"), ge=1, le=MAX_VEHICLE_ID)
        if vid in seen:
            fail(t.p("id"), f"duplicate vehicle id {vid} (already used by vehicles[{seen[vid]}])")
        seen[vid] = index
        position = read_vec2(t["position"], t.p("position"), limit=MAX_COORD)
        velocity = _velocity(t, vehicle)
        vehicles.append(VehicleInit(id=vid, position=position, velocity=velocity))
    vehicles.sort(key=lambda v: v.id)
    for a_index, a in enumerate(vehicles):
        for b in vehicles[a_index + 1 :]:
            distance = math.hypot(a.position[0] - b.position[0], a.position[1] - b.position[1])
            if distance < safety.d_min:
                fail(
                    "vehicles",
                    f"vehicles {a.id} and {b.id} start {distance:.6g} m apart, closer than"
                    f" safety.d_min = {fmt(safety.d_min)} m",
                )
    return tuple(vehicles)


def _parse_links(raw: Any, ids: set[int], timing: Timing) -> tuple[Link, ...]:
    entries = read_tables(raw, "links")
    rows = 2 * len(entries) * timing.horizon
    if rows > MAX_COLLISION_ROWS:
        fail(
            "links",
            f"{len(entries)} links with timing.horizon = {timing.horizon} give {rows} collision"
            f" rows (2 x links x horizon), more than the limit of {MAX_COLLISION_ROWS}",
        )
    seen: dict[tuple[int, int], int] = {}
    links: list[Link] = []
    degree = dict.fromkeys(ids, 0)
    for index, entry in enumerate(entries):
        t = Table(entry, f"links[{index}]", ("between",))
        path = t.p("between")
        between = t["between"]
        if isinstance(between, str) or not isinstance(between, Sequence) or len(between) != 2:
            fail(path, f"must be a pair of vehicle ids [i, j] (got {describe(between)})")
        a = read_int(between[0], f"{path}[0]")
        b = read_int(between[1], f"{path}[1]")
        for vid in (a, b):
            if vid not in ids:
                fail(path, f"vehicle {shown(vid)} is not defined")
        if a == b:
            fail(path, f"a vehicle cannot be linked to itself (got [{a}, {b}])")
        key = (min(a, b), max(a, b))
        if key in seen:
            fail(
                path,
                f"duplicate link: vehicles {key[0]} and {key[1]} are already linked by"
                f" links[{seen[key]}]",
            )
        seen[key] = index
        links.append(Link(i=key[0], j=key[1]))
        degree[a] += 1
        degree[b] += 1
    for vid in sorted(ids):
        if degree[vid] < MIN_NEIGHBOURS:
            noun = "neighbour" if degree[vid] == 1 else "neighbours"
            fail(
                "links",
                f"vehicle {vid} has {degree[vid]} {noun}; fault isolation needs at least"
                f" {MIN_NEIGHBOURS} (paper III.A)",
            )
    return tuple(links)


def _parse_formations(raw: Any, ids: set[int]) -> tuple[Formation, ...]:
    entries = read_tables(raw, "formations")
    if not entries:
        fail("formations", "must define at least one formation (got an empty list)")
    if len(entries) > MAX_FORMATIONS:
        fail("formations", f"at most {MAX_FORMATIONS} formations (got {len(entries)})")
    formations: list[Formation] = []
    for index, entry in enumerate(entries):
        t = Table(entry, f"formations[{index}]", ("at", "slots"))
        at = read_float(t["at"], t.p("at"))
        if index == 0 and at != 0.0:
            fail(t.p("at"), f"the first formation must be at 0 (got {t['at']!r})")
        if formations and at <= formations[-1].at:
            fail(
                t.p("at"),
                f"must be > formations[{index - 1}].at = {fmt(formations[-1].at)}: formations"
                f" must be strictly increasing in time (got {t['at']!r})",
            )
        slots_path = t.p("slots")
        slots: dict[int, Vec2] = {}
        for key, value in as_table(t["slots"], slots_path).items():
            key_path = join(slots_path, key_name(key))
            vid = slot_key(key, key_path)
            if vid not in ids:
                fail(key_path, f"vehicle {vid} is not defined")
            if vid in slots:
                fail(key_path, f"duplicate slot for vehicle {vid}")
            slots[vid] = read_vec2(value, key_path, limit=MAX_COORD)
        missing = sorted(ids - slots.keys())
        if missing:
            noun = "vehicle" if len(missing) == 1 else "vehicles"
            fail(
                slots_path,
                f"missing {noun} {', '.join(map(str, missing))} (every vehicle needs exactly"
                " one slot)",
            )
        formations.append(Formation(at=at, slots=tuple(sorted(slots.items()))))
    return tuple(formations)


def _apart(distance: float, d_min: float) -> tuple[str, str]:
    """``distance`` and ``d_min`` (m) with 2 decimals, or as many more as it takes to tell them
    apart (a distance just below ``d_min`` must not print as ``d_min`` itself)."""
    for digits in range(2, 13):
        shown = (f"{distance:.{digits}f}", f"{d_min:.{digits}f}")
        if shown[0] != shown[1]:
            break
    return shown


def _check_linked_slots(
    formations: tuple[Formation, ...], links: tuple[Link, ...], safety: Safety
) -> None:
    """Every formation keeps the slots of each linked pair at least ``safety.d_min`` apart
    (within :data:`SPACING_TOL`): a formation that commands linked vehicles closer cannot be
    flown safely. The closest offending pair is reported (the first link on a tie). Unlinked
    pairs may be closer: the safety claim is about linked pairs."""
    for index, formation in enumerate(formations):
        slots = formation.as_dict()
        closest: tuple[float, Link] | None = None
        for link in links:
            (xi, yi), (xj, yj) = slots[link.i], slots[link.j]
            distance = math.hypot(xi - xj, yi - yj)
            if closest is None or distance < closest[0]:
                closest = (distance, link)
        if closest is not None and closest[0] < safety.d_min - SPACING_TOL:
            distance, link = closest
            shown, limit = _apart(distance, safety.d_min)
            fail(
                f"formations[{index}].slots",
                f"vehicles {link.i} and {link.j} are linked but their slots are {shown} m apart,"
                f" below safety.d_min = {limit} m",
            )


_DEGRADE_KEYS = ("latency", "loss", "duplicate", "reorder")
"""Keys of a ``[[faults]]`` entry that only a ``degrade`` action takes."""


def _fault_time_and_vehicle(t: Table, timing: Timing, ids: set[int]) -> tuple[float, int]:
    """A fault event's ``at`` (s, within the run) and ``vehicle`` (a defined id)."""
    at = read_float(t["at"], t.p("at"))
    if not 0.0 <= at <= timing.duration:
        fail(
            t.p("at"),
            f"must be in [0, timing.duration = {fmt(timing.duration)}] (got {t['at']!r})",
        )
    vid = read_int(t["vehicle"], t.p("vehicle"))
    if vid not in ids:
        fail(t.p("vehicle"), f"vehicle {shown(vid)} is not defined")
    return at, vid


def _parse_faults(raw: Any, ids: set[int], timing: Timing) -> tuple[FaultEvent, ...]:
    entries = read_tables(raw, "faults")
    if len(entries) > MAX_FAULTS:
        fail("faults", f"at most {MAX_FAULTS} fault events (got {len(entries)})")
    events: list[FaultEvent] = []
    for index, entry in enumerate(entries):
        if _process_action(entry, f"faults[{index}]") is not None:
            continue  # a process fault: _parse_process_faults
        t = Table(entry, f"faults[{index}]", ("at", "vehicle", "channel", "action"), _DEGRADE_KEYS)
        at, vid = _fault_time_and_vehicle(t, timing, ids)
        channel = read_enum(t["channel"], t.p("channel"), Channel)
        action = read_enum(t["action"], t.p("action"), FaultAction)
        if action is not FaultAction.DEGRADE:
            for key in _DEGRADE_KEYS:
                if t.has(key):
                    fail(t.p(key), f'only allowed with action = "degrade" (got action "{action}")')
        elif not any(t.has(key) for key in _DEGRADE_KEYS):
            fail(
                t.path,
                'action "degrade" needs at least one of latency, loss, duplicate, reorder'
                " (got none)",
            )
        latency = (
            read_float(t["latency"], t.p("latency"), ge=0, le=MAX_TIME)
            if t.has("latency")
            else None
        )
        loss = read_float(t["loss"], t.p("loss"), ge=0, lt=1) if t.has("loss") else None
        duplicate, reorder = (
            read_float(t[key], t.p(key), ge=0, le=1) if t.has(key) else None
            for key in ("duplicate", "reorder")
        )
        events.append(
            FaultEvent(
                at=at,
                vehicle=vid,
                channel=channel,
                action=action,
                latency=latency,
                loss=loss,
                duplicate=duplicate,
                reorder=reorder,
            )
        )
    events.sort(key=lambda e: e.at)
    return tuple(events)


def _process_action(entry: Mapping[Any, Any], path: str) -> ProcessAction | None:
    """The process action of a ``[[faults]]`` entry, None for a channel action (or a non-string
    one, which the channel parser reports); an unknown action string fails here, listing both
    kinds."""
    action = entry.get("action")
    if not isinstance(action, str) or action in FaultAction._value2member_map_:
        return None
    if action in ProcessAction._value2member_map_:
        return ProcessAction(action)
    choices = ", ".join(f'"{a.value}"' for a in (*FaultAction, *ProcessAction))
    fail(join(path, "action"), f"must be one of: {choices} (got {shown(action)})")


# What each process action needs the vehicle to be, and what it makes of it.
_PROCESS_RULES: dict[ProcessAction, tuple[frozenset[str], str]] = {
    ProcessAction.KILL: (frozenset({"alive", "stopped", "hung"}), "dead"),
    ProcessAction.STOP: (frozenset({"alive", "hung"}), "stopped"),
    ProcessAction.CONT: (frozenset({"stopped"}), "resumed"),
    ProcessAction.HANG: (frozenset({"alive"}), "hung"),
    ProcessAction.RESTART: (frozenset({"dead"}), "alive"),
}


def _parse_process_faults(raw: Any, ids: set[int], timing: Timing) -> tuple[ProcessFault, ...]:
    """The process-fault entries of ``[[faults]]`` (no ``channel``), sorted by ``at``, checked
    in time order against what each vehicle is then: ``kill`` a running, stopped or hung one,
    ``stop`` a running or hung one, ``cont`` a stopped one, ``hang`` a running one,
    ``restart`` a killed one."""
    found: list[tuple[int, ProcessFault]] = []
    for index, entry in enumerate(read_tables(raw, "faults")):
        path = f"faults[{index}]"
        action = _process_action(entry, path)
        if action is None:
            continue
        if "channel" in entry:
            fail(
                join(path, "channel"),
                f'not allowed with action = "{action}" (a process fault has no channel)',
            )
        t = Table(entry, path, ("at", "vehicle", "action"))
        at, vid = _fault_time_and_vehicle(t, timing, ids)
        found.append((index, ProcessFault(at=at, vehicle=vid, action=action)))
    found.sort(key=lambda item: item[1].at)
    state = dict.fromkeys(ids, "alive")
    before_stop: dict[int, str] = {}
    for index, ev in found:
        allowed, after = _PROCESS_RULES[ev.action]
        now = state[ev.vehicle]
        if now not in allowed:
            fail(
                f"faults[{index}].action",
                f'"{ev.action}" needs vehicle {ev.vehicle} {" or ".join(sorted(allowed))} at'
                f" t = {fmt(ev.at)} s, but it is {now} then",
            )
        if ev.action is ProcessAction.STOP:
            before_stop[ev.vehicle] = now
        state[ev.vehicle] = before_stop.pop(ev.vehicle) if after == "resumed" else after
    return tuple(ev for _, ev in found)


# ---- [campaign] -----------------------------------------------------------------------------


def _float_range(
    raw: Any,
    path: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> tuple[float, float]:
    if isinstance(raw, str) or not isinstance(raw, Sequence) or len(raw) != 2:
        fail(path, f"must be a range [low, high] of two numbers (got {describe(raw)})")
    low = read_float(raw[0], f"{path}[0]", gt=gt, ge=ge, lt=lt, le=le)
    high = read_float(raw[1], f"{path}[1]", gt=gt, ge=ge, lt=lt, le=le)
    if low > high:
        fail(path, f"low must be <= high (got {shown(list(raw))})")
    return (low, high)


def _int_range(
    raw: Any, path: str, *, ge: int | None = None, le: int | None = None
) -> tuple[int, int]:
    if isinstance(raw, str) or not isinstance(raw, Sequence) or len(raw) != 2:
        fail(path, f"must be a range [low, high] of two integers (got {describe(raw)})")
    low = read_int(raw[0], f"{path}[0]", ge=ge, le=le)
    high = read_int(raw[1], f"{path}[1]", ge=ge, le=le)
    if low > high:
        fail(path, f"low must be <= high (got {shown(list(raw))})")
    return (low, high)


def _check_scaled_slots(first: Formation, scale: float, path: str) -> None:
    """``first`` scaled by ``scale`` about its centroid, in any rotation, keeps every slot
    within :data:`MAX_COORD` (m)."""
    cx = sum(p[0] for _, p in first.slots) / len(first.slots)
    cy = sum(p[1] for _, p in first.slots) / len(first.slots)
    reach = max(math.hypot(x - cx, y - cy) for _, (x, y) in first.slots) * scale
    if max(abs(cx), abs(cy)) + reach > MAX_COORD:
        fail(
            path,
            f"scales formations[0] to slots up to {reach:.6g} m from its centroid"
            f" ({fmt(cx)}, {fmt(cy)}), beyond the coordinate limit of {fmt(MAX_COORD)} m",
        )


_TRIANGLE_ONLY = ("faulty", "faulty_count", "formation_scale", "formation_rotation", "command_time")
"""``[campaign]`` keys that a family campaign does not read (so they are rejected there)."""


def _parse_campaign(
    raw: Any,
    ids: set[int],
    timing: Timing,
    vehicle: VehicleParams,
    safety: Safety,
    reconfiguration: Reconfiguration,
    formations: tuple[Formation, ...],
) -> Campaign:
    t = Table(
        raw,
        "campaign",
        ("fault_time",),
        ("faulty", "faulty_count", *Campaign.OPTIONAL_RANGES, "families"),
    )
    families = None
    if t.has("families"):
        for key in _TRIANGLE_ONLY:
            if t.has(key):
                fail(t.p(key), "not used with [campaign.families] (each family draws its own)")
        try:
            families = parse_family_spec(
                t["families"],
                t.p("families"),
                duration=timing.duration,
                d_min=safety.d_min,
                v_max=vehicle.v_max,
            )
        except FamilySpecError as exc:
            fail(exc.path, exc.reason)
    fault_time = _float_range(t["fault_time"], t.p("fault_time"), ge=0, le=timing.duration)

    faulty: tuple[int, ...] = tuple(sorted(ids))
    if t.has("faulty"):
        value = t["faulty"]
        path = t.p("faulty")
        if isinstance(value, str):
            if value != "any":
                fail(path, f'must be "any" or a list of vehicle ids (got {shown(value)})')
        elif isinstance(value, Sequence) and value:
            chosen: list[int] = []
            for index, item in enumerate(value):
                vid = read_int(item, f"{path}[{index}]")
                if vid not in ids:
                    fail(f"{path}[{index}]", f"vehicle {shown(vid)} is not defined")
                if vid in chosen:
                    fail(f"{path}[{index}]", f"duplicate vehicle id {vid}")
                chosen.append(vid)
            faulty = tuple(sorted(chosen))
        else:
            fail(path, f'must be "any" or a non-empty list of vehicle ids (got {describe(value)})')

    faulty_count = (
        _int_range(t["faulty_count"], t.p("faulty_count"), ge=0, le=len(faulty))
        if t.has("faulty_count")
        else (1, 1)
    )

    delay_steps = None
    if t.has("delay_steps"):
        delay_steps = _int_range(t["delay_steps"], t.p("delay_steps"), ge=1)
        if delay_steps[1] > reconfiguration.max_age:
            fail(
                t.p("delay_steps") + "[1]",
                f"must be <= reconfiguration.max_age = {reconfiguration.max_age}: a plan older"
                " than max_age is never used, so the slow channel would carry nothing usable"
                f" (got {shown(delay_steps[1])})",
            )

    def probability(key: str) -> tuple[float, float] | None:
        return _float_range(t[key], t.p(key), ge=0, lt=1) if t.has(key) else None

    fast_loss = probability("fast_loss")
    slow_loss = probability("slow_loss")

    formation_scale = None
    if t.has("formation_scale"):
        formation_scale = _float_range(t["formation_scale"], t.p("formation_scale"), gt=0)
        _check_scaled_slots(formations[0], formation_scale[1], t.p("formation_scale") + "[1]")
        slots = formations[0].slots
        closest: tuple[float, int, int] | None = None
        for a_index, (a, pa) in enumerate(slots):
            for b, pb in slots[a_index + 1 :]:
                d = math.hypot(pa[0] - pb[0], pa[1] - pb[1])
                if closest is None or d < closest[0]:
                    closest = (d, a, b)
        if closest is not None:
            spacing = closest[0] * formation_scale[0]
            if spacing < safety.d_min - SPACING_TOL:
                fail(
                    t.p("formation_scale") + "[0]",
                    f"commands vehicles {closest[1]} and {closest[2]} to {spacing:.6g} m apart"
                    f" (formations[0] spacing {closest[0]:.6g} m times {fmt(formation_scale[0])}),"
                    f" closer than safety.d_min = {fmt(safety.d_min)} m: such a formation cannot"
                    " be flown safely",
                )
    formation_rotation = (
        _float_range(t["formation_rotation"], t.p("formation_rotation"), ge=-180, le=180)
        if t.has("formation_rotation")
        else None
    )
    command_time = (
        _float_range(t["command_time"], t.p("command_time"), gt=0, le=timing.duration)
        if t.has("command_time")
        else None
    )
    changes = formation_scale is not None or formation_rotation is not None
    if changes and command_time is None:
        fail(
            t.p("command_time"),
            "missing: formation_scale and formation_rotation need a command time",
        )
    if command_time is not None and not changes:
        fail(
            t.p("command_time"),
            "needs formation_scale and/or formation_rotation (the command would change nothing)",
        )
    return Campaign(
        fault_time=fault_time,
        faulty=faulty,
        faulty_count=faulty_count,
        delay_steps=delay_steps,
        fast_loss=fast_loss,
        slow_loss=slow_loss,
        formation_scale=formation_scale,
        formation_rotation=formation_rotation,
        command_time=command_time,
        families=families,
    )
