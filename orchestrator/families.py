"""Draws of a campaign over scenario families: ``(campaign file, seed, index) -> Scenario``.

Pure: no I/O, no clock. Draw ``index`` comes from ``default_rng(SeedSequence([seed, index]))``,
the fleet, the commands and the fault script each from a child generator of it, every quantity
in a fixed order whatever the family. Units: m, s, degrees. What is drawn and how:
``scenarios/README.md``, "[campaign.families]".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.scenario import Campaign, Scenario, ScenarioError, parse_scenario
from agents.scenario.family_spec import FamilySpec, grid_fits
from orchestrator.family_geometry import (
    Edge,
    Slots,
    closest_linked,
    complete_edges,
    grid_edges,
    grid_slots,
    keep_margin,
    polygon_slots,
    ring_chord_candidates,
    ring_edges,
    transform,
)

__all__ = [
    "Command",
    "FamilyDraw",
    "ScriptedFault",
    "closest_linked_slots",
    "draw_family",
    "family_scenario",
    "family_spec_of",
]

DECIMALS = 6
"""Drawn real values are rounded to this many decimals (and kept inside their range)."""

STEP_APART = 1e-6
"""s: least time between two formations (a gap that rounds to 0 would repeat a time)."""


@dataclass(frozen=True, slots=True)
class Command:
    """One formation command: from ``at`` (s), the previous formation with the slots of ``swap``
    exchanged, scaled by ``scale`` and turned by ``rotation`` (degrees) about its centroid, then
    stretched by ``stretch`` (>= 1) to keep the margin."""

    at: float
    scale: float
    rotation: float
    swap: Edge | None
    stretch: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "at": self.at,
            "scale": self.scale,
            "rotation_deg": self.rotation,
            "swap": None if self.swap is None else list(self.swap),
            "stretch": round(self.stretch, DECIMALS),
        }


@dataclass(frozen=True, slots=True)
class ScriptedFault:
    """One ``[[faults]]`` entry: ``channel`` is ``"fast"`` / ``"slow"`` for ``fail`` and
    ``restore``, ``None`` for a process action (``kill``, ``restart``, ``stop``, ``cont``)."""

    at: float  # s
    vehicle: int
    action: str
    channel: str | None = None

    def to_dict(self) -> dict[str, Any]:
        entry: dict[str, Any] = {"at": self.at, "vehicle": self.vehicle, "action": self.action}
        if self.channel is not None:
            entry["channel"] = self.channel
        return entry


@dataclass(frozen=True, slots=True)
class FamilyDraw:
    """Everything draw ``index`` flies. ``formations`` are ``(at, slots)``: the initial one at 0,
    then one per command within the run; ``to_dict`` records the parameters (not the slots)."""

    index: int
    seed: int  # the run's scenario seed (channel loss and jitter streams)
    family: str
    vehicles: int
    topology: str  # "ring-chords", "complete" or "grid-2xC"
    edges: tuple[Edge, ...]
    spacing: float  # m, nearest slots of the drawn initial shape
    heading: float  # degrees, turn of the initial shape
    speed: float  # m/s
    course: float  # degrees, direction of the cruise velocity
    margin: float  # m, linked slots >= d_min + margin in every formation
    delay_steps: int
    fast_loss: float
    slow_loss: float
    commands: tuple[Command, ...]
    faults: tuple[ScriptedFault, ...]
    formations: tuple[tuple[float, tuple[tuple[int, tuple[float, float]], ...]], ...]

    @property
    def velocity(self) -> tuple[float, float]:
        """Common cruise velocity (m/s) of the vehicles and the reference point."""
        angle = math.radians(self.course)
        return (self.speed * math.cos(angle) + 0.0, self.speed * math.sin(angle) + 0.0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "seed": self.seed,
            "family": self.family,
            "vehicles": self.vehicles,
            "topology": self.topology,
            "edges": [list(e) for e in self.edges],
            "spacing": self.spacing,
            "heading_deg": self.heading,
            "speed": self.speed,
            "course_deg": self.course,
            "margin": self.margin,
            "delay_steps": self.delay_steps,
            "fast_loss": self.fast_loss,
            "slow_loss": self.slow_loss,
            "commands": [c.to_dict() for c in self.commands],
            "faults": [f.to_dict() for f in self.faults],
        }


def family_spec_of(scenario: Scenario, source: str = "<scenario>") -> tuple[Campaign, FamilySpec]:
    """The scenario's ``[campaign]`` table and its ``families`` spec; :class:`ScenarioError`
    when it has no ``[campaign.families]`` table."""
    c = scenario.campaign
    if c is None or c.families is None:
        raise ScenarioError(source, "campaign.families", "missing: not a family campaign")
    return c, c.families


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    low, high = bounds
    return min(max(round(float(rng.uniform(low, high)), DECIMALS), low), high)


def _integer(rng: np.random.Generator, bounds: tuple[int, int]) -> int:
    return int(rng.integers(bounds[0], bounds[1], endpoint=True))


def _t(x: float) -> float:
    return round(x, DECIMALS) + 0.0


def _pick_family(rng: np.random.Generator, spec: FamilySpec) -> str:
    weighted = [(f, w) for f, w in spec.weights if w > 0]
    total = sum(w for _, w in weighted)
    u = float(rng.random()) * total
    for family, weight in weighted:
        u -= weight
        if u < 0:
            return family
    return weighted[-1][0]


def _fleet(
    rng: np.random.Generator, spec: FamilySpec
) -> tuple[int, str, list[Edge], Slots, float, float]:
    """``(n, topology label, edges, initial shape (unturned), spacing, heading)``."""
    n = _integer(rng, spec.vehicles)
    candidates = [t for t in spec.topologies if t != "grid" or grid_fits(n)]
    topology = candidates[int(rng.integers(len(candidates)))]
    chords = _integer(rng, spec.chords)
    chord_pairs = ring_chord_candidates(n)
    order = rng.permutation(len(chord_pairs))
    spacing = _uniform(rng, spec.spacing)
    heading = _uniform(rng, (0.0, 360.0))
    if topology == "grid":
        cols = n // 2
        return n, f"grid-2x{cols}", grid_edges(cols), grid_slots(cols, spacing), spacing, heading
    shape = polygon_slots(n, spacing)
    if topology == "complete":
        return n, topology, complete_edges(n), shape, spacing, heading
    extra = [chord_pairs[k] for k in order[: min(chords, len(chord_pairs))]]
    return n, topology, sorted(ring_edges(n) + extra), shape, spacing, heading


def _commands(
    rng: np.random.Generator,
    spec: FamilySpec,
    n: int,
    edges: list[Edge],
    first: Slots,
    floor: float,
    duration: float,
) -> tuple[list[Command], list[tuple[float, Slots]]]:
    """The commands within the run and the formations they give (the initial one first)."""
    count = _integer(rng, spec.commands)
    formations: list[tuple[float, Slots]] = [(0.0, first)]
    commands: list[Command] = []
    at = _uniform(rng, spec.command_time)
    for k in range(count):
        gap = _uniform(rng, spec.command_gap)
        scale = _uniform(rng, spec.scale)
        rotation = _uniform(rng, spec.rotation)
        permute = float(rng.random()) < spec.permute
        a, b = (int(v) + 1 for v in rng.choice(n, size=2, replace=False))
        if k > 0:
            at = _t(at + gap)
        at = max(at, _t(formations[-1][0] + STEP_APART))
        if at > duration:
            continue  # past the end: drawn (so the streams stay aligned), not flown
        swap = (min(a, b), max(a, b)) if permute else None
        slots, stretch = keep_margin(
            transform(formations[-1][1], scale, rotation, swap), edges, floor
        )
        commands.append(Command(at=at, scale=scale, rotation=rotation, swap=swap, stretch=stretch))
        formations.append((at, slots))
    return commands, formations


def _faults(
    rng: np.random.Generator,
    spec: FamilySpec,
    family: str,
    n: int,
    fault_time: tuple[float, float],
    commands: list[Command],
    duration: float,
) -> list[ScriptedFault]:
    """The family's fault script, sorted by time; events past ``duration`` are dropped."""
    onset = _uniform(rng, fault_time)
    onset_2 = _uniform(rng, fault_time)
    victim, other = (int(v) + 1 for v in rng.choice(n, size=2, replace=False))
    lasting = _uniform(rng, spec.fault_duration)
    after_command = _uniform(rng, spec.restore_after_command)
    flaps = [
        (_uniform(rng, spec.flap_down), _uniform(rng, spec.flap_up))
        for _ in range(_integer(rng, spec.flaps))
    ]
    script: list[ScriptedFault] = []

    def add(at: float, vehicle: int, action: str, channel: str | None = None) -> None:
        script.append(ScriptedFault(_t(at), vehicle, action, channel))

    if family == "fast":
        add(onset, victim, "fail", "fast")
    elif family == "slow":
        add(onset, victim, "fail", "slow")
    elif family == "lost-and-back":
        for channel in ("fast", "slow"):
            add(onset, victim, "fail", channel)
        for channel in ("fast", "slow"):
            add(onset + lasting, victim, "restore", channel)
    elif family == "recovery-mid-manoeuvre":
        add(onset, victim, "fail", "fast")
        later = [c.at for c in commands if c.at >= onset]
        before = [c.at for c in commands if c.at < onset]
        anchor = later[0] if later else before[-1] if before else None
        restore = onset + lasting if anchor is None else max(anchor, onset) + after_command
        add(restore, victim, "restore", "fast")
    elif family == "flapping":
        t = onset
        for down, up in flaps:
            add(t, victim, "fail", "fast")
            add(t + down, victim, "restore", "fast")
            t += down + up
    elif family == "two-faulty":
        add(onset, victim, "fail", "fast")
        add(onset_2, other, "fail", "fast")
    elif family == "process-kill":
        add(onset, victim, "kill")
        add(onset + lasting, victim, "restart")
    elif family == "process-stop":
        add(onset, victim, "stop")
        add(onset + lasting, victim, "cont")
    return sorted((f for f in script if f.at <= duration), key=lambda f: f.at)


def draw_family(scenario: Scenario, seed: int, index: int) -> FamilyDraw:
    """Draw ``index`` of the family campaign with ``seed``: a pure function of the scenario's
    ``[campaign]`` table (with ``families``), its safety and timing, ``seed`` and ``index``."""
    if seed < 0 or index < 0:
        raise ValueError(f"seed and index must be >= 0 (got {seed}, {index})")
    campaign, spec = family_spec_of(scenario)
    root = np.random.default_rng(np.random.SeedSequence([seed, index]))
    fleet_rng, manoeuvre_rng, fault_rng = root.spawn(3)
    run_seed = int(root.integers(0, 2**31 - 1))
    family = _pick_family(root, spec)
    delay = _integer(root, campaign.delay_steps or (1, 1))
    fast_loss = _uniform(root, campaign.fast_loss or (0.0, 0.0))
    slow_loss = _uniform(root, campaign.slow_loss or (0.0, 0.0))

    n, topology, edges, shape, spacing, heading = _fleet(fleet_rng, spec)
    speed = _uniform(fleet_rng, spec.speed)
    course = _uniform(fleet_rng, (0.0, 360.0))
    margin = _uniform(fleet_rng, spec.margin)
    floor = scenario.safety.d_min + margin
    first, _ = keep_margin(transform(shape, rotation_deg=heading), edges, floor)
    duration = scenario.timing.duration
    commands, formations = _commands(manoeuvre_rng, spec, n, edges, first, floor, duration)
    faults = _faults(fault_rng, spec, family, n, campaign.fault_time, commands, duration)
    return FamilyDraw(
        index=index,
        seed=run_seed,
        family=family,
        vehicles=n,
        topology=topology,
        edges=tuple(edges),
        spacing=spacing,
        heading=heading,
        speed=speed,
        course=course,
        margin=margin,
        delay_steps=delay if campaign.delay_steps is not None else scenario.slow_delay_steps,
        fast_loss=fast_loss if campaign.fast_loss is not None else scenario.channels.fast_loss,
        slow_loss=slow_loss if campaign.slow_loss is not None else scenario.channels.slow_loss,
        commands=tuple(commands),
        faults=tuple(faults),
        formations=tuple((at, tuple(sorted(slots.items()))) for at, slots in formations),
    )


def family_scenario(scenario: Scenario, draw: FamilyDraw) -> Scenario:
    """The scenario draw ``draw`` flies: ``scenario``'s timing, vehicle model, weights, safety,
    reconfiguration and channel timing with the draw's fleet, links, formations, fault script,
    slow-channel delay (``(d - 0.5) * dt``, exactly ``d`` steps) and losses; validated by
    :func:`parse_scenario` (no ``[campaign]`` table)."""
    campaign, _ = family_spec_of(scenario)
    data = scenario.to_dict()
    del data["campaign"]
    data["seed"] = draw.seed
    channels = dict(data["channels"], fast_loss=draw.fast_loss, slow_loss=draw.slow_loss)
    if campaign.delay_steps is not None:
        channels["slow_latency"] = (draw.delay_steps - 0.5) * scenario.timing.dt
    data["channels"] = channels
    velocity = list(draw.velocity)
    data["target"] = {"position": [0.0, 0.0], "velocity": velocity}
    first = dict(draw.formations[0][1])
    data["vehicles"] = [
        {"id": vid, "position": list(first[vid]), "velocity": velocity} for vid in sorted(first)
    ]
    data["links"] = [{"between": list(edge)} for edge in draw.edges]
    data["formations"] = [
        {"at": at, "slots": {str(vid): list(p) for vid, p in slots}}
        for at, slots in draw.formations
    ]
    data["faults"] = [f.to_dict() for f in draw.faults]
    return parse_scenario(data, f"<family draw {draw.index}: {draw.family}>")


def closest_linked_slots(draw: FamilyDraw) -> list[float]:
    """Per formation of ``draw``, the closest linked pair's slot distance (m)."""
    return [closest_linked(dict(slots), draw.edges) for _, slots in draw.formations]
