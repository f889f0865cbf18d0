"""The scenario schema: :class:`Scenario`, the one description of a run that every part of the
fleet (simulator, live orchestrator, vehicles, result files) reads, and its queries (graph,
formation and targets, timing, variants, serialisation).

A scenario is a TOML file; ``scenarios/README.md`` (section "Scenario file reference") documents
every key and :mod:`agents.scenario.loader` reads and validates it. Its tables are the
dataclasses of :mod:`agents.scenario.tables`.

Units: times in seconds, steps are integers ``k`` with ``t_k = k * dt``, positions in metres,
velocities in m/s, inputs (accelerations) in m/s^2, all in the common world frame (x east,
y north). Vectors are ``(x, y)`` tuples of floats.

The dataclasses are plain, immutable data: only the loader validates, so a :class:`Scenario` built
by hand is not checked. The ``with_*`` / ``without_faults`` helpers keep a valid scenario valid.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

from agents.algorithm import Algorithm
from agents.scenario.tables import (
    Campaign,
    Channels,
    FaultEvent,
    Formation,
    Link,
    ProcessFault,
    Reconfiguration,
    Safety,
    Target,
    Timing,
    Vec2,
    VehicleInit,
    VehicleParams,
    Weights,
)

__all__ = ["TIME_EPS", "Scenario"]

TIME_EPS = 1e-9
"""s (or steps): tolerance for comparing times computed as ``k * dt`` in floating point."""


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
            "reconfiguration": _reconfiguration_dict(self.reconfiguration),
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


def _reconfiguration_dict(r: Reconfiguration) -> dict[str, Any]:
    """``[reconfiguration]`` as a plain dict, with the ``planes`` option only when it is on
    (off, the dump keeps the keys of a file that does not name it)."""
    out = asdict(r)
    if not r.planes:
        del out["planes"]
    return out
