"""The scenario's fleet: ``[target]``, ``[[vehicles]]`` and ``[[links]]`` (the interaction
graph); ``scenarios/README.md`` documents each key. Parsers raise
:class:`~agents.scenario.readers.Invalid` with every error found, each naming its dotted key; a
check against another table is skipped when that table is invalid (passed as None). Units: m,
m/s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from agents.scenario.key_sets import key_set
from agents.scenario.limits import (
    MAX_COLLISION_ROWS,
    MAX_VEHICLE_STEPS,
    MAX_VEHICLES,
)
from agents.scenario.readers import (
    Errors,
    Invalid,
    describe,
    fail,
    fmt,
    read_int,
    read_tables,
    shown,
)
from agents.scenario.table import Table, known
from agents.scenario.tables import Link, Safety, Target, Timing, Vec2, VehicleInit, VehicleParams

__all__ = [
    "MIN_NEIGHBOURS",
    "parse_links",
    "parse_target",
    "parse_vehicles",
    "vehicle_ids",
]


MIN_NEIGHBOURS = 2
"""Every vehicle needs at least this many neighbours so a fault can be isolated (paper III.A)."""


def _velocity(t: Table, vehicle: VehicleParams | None) -> Vec2 | None:
    """The optional ``velocity`` of table ``t`` (m/s), each axis within ``vehicle.v_max``."""
    velocity = t.pair("velocity", limit=math.inf)
    if velocity is None or vehicle is None or not t.has("velocity"):
        return velocity
    for axis, value in enumerate(velocity):
        if abs(value) > vehicle.v_max:
            t.errors.add(
                f"{t.p('velocity')}[{axis}]",
                f"must be in [-vehicle.v_max, vehicle.v_max] = [-{fmt(vehicle.v_max)},"
                f" {fmt(vehicle.v_max)}] m/s (got {t['velocity'][axis]!r})",
            )
    return velocity


def parse_target(raw: Any, path: str, vehicle: VehicleParams | None) -> Target:
    """``[target]``: the fleet reference point's position (m) and velocity (m/s)."""
    t = Table(raw, path, key_set("target"))
    position = t.pair("position")
    velocity = _velocity(t, vehicle)
    t.close()
    return Target(position=known(position), velocity=known(velocity))


def _entries(raw: Any, path: str) -> list[Mapping[Any, Any]]:
    """The entries of ``[[vehicles]]``: 1 to :data:`MAX_VEHICLES` tables."""
    entries = read_tables(raw, path)
    if not entries:
        fail(path, "must define at least one vehicle (got an empty list)")
    if len(entries) > MAX_VEHICLES:
        fail(path, f"at most {MAX_VEHICLES} vehicles (got {len(entries)})")
    return entries


def vehicle_ids(raw: Any, path: str) -> set[int] | None:
    """The ids of ``[[vehicles]]`` when every entry has a valid and unique one, else None (the
    checks against the ids are then skipped; :func:`parse_vehicles` reports the errors)."""
    bounds = key_set("vehicles[]").key("id")
    try:
        ids = [read_int(e.get("id"), path, ge=bounds.ge, le=bounds.le) for e in _entries(raw, path)]
    except Invalid:
        return None
    return set(ids) if len(set(ids)) == len(ids) else None


def parse_vehicles(
    raw: Any,
    path: str,
    safety: Safety | None,
    vehicle: VehicleParams | None,
    timing: Timing | None,
) -> tuple[VehicleInit, ...]:
    """``[[vehicles]]``, sorted by id: unique ids, initial states, at least ``safety.d_min``
    apart, within the size limits of a run."""
    entries = _entries(raw, path)
    errors = Errors()
    steps = 0 if timing is None else round(timing.duration / timing.dt)
    if len(entries) * steps > MAX_VEHICLE_STEPS:
        errors.add(
            path,
            f"{len(entries)} vehicles for {steps} steps are {len(entries) * steps} vehicle-steps,"
            f" more than the limit of {MAX_VEHICLE_STEPS} (shorten timing.duration)",
        )
    seen: dict[int, int] = {}
    vehicles: list[VehicleInit] = []
    for index, entry in enumerate(entries):
        t = Table(entry, f"{path}[{index}]", key_set("vehicles[]"))
        vid = t.integer("id")
        if vid is not None and vid in seen:
            t.errors.add(
                t.p("id"), f"duplicate vehicle id {vid} (already used by {path}[{seen[vid]}])"
            )
        elif vid is not None:
            seen[vid] = index
        position = t.pair("position")
        velocity = _velocity(t, vehicle)
        if t.errors:
            errors.extend(t.errors)
        else:
            vehicles.append(
                VehicleInit(id=known(vid), position=known(position), velocity=known(velocity))
            )
    vehicles.sort(key=lambda v: v.id)
    if len(vehicles) == len(entries) and safety is not None:
        errors.attempt(_check_spacing, vehicles, safety, path)
    errors.raise_any()
    return tuple(vehicles)


def _check_spacing(vehicles: list[VehicleInit], safety: Safety, path: str) -> None:
    """No two vehicles (sorted by id) start closer than ``safety.d_min``: the first such pair."""
    for a_index, a in enumerate(vehicles):
        for b in vehicles[a_index + 1 :]:
            distance = math.hypot(a.position[0] - b.position[0], a.position[1] - b.position[1])
            if distance < safety.d_min:
                fail(
                    path,
                    f"vehicles {a.id} and {b.id} start {distance:.6g} m apart, closer than"
                    f" safety.d_min = {fmt(safety.d_min)} m",
                )


def parse_links(
    raw: Any, path: str, ids: set[int] | None, timing: Timing | None
) -> tuple[Link, ...]:
    """``[[links]]`` in file order, each ``i < j``: distinct links between defined vehicles, each
    vehicle with at least :data:`MIN_NEIGHBOURS` neighbours (checked when every link and every
    vehicle id is valid)."""
    entries = read_tables(raw, path)
    errors = Errors()
    rows = 0 if timing is None else 2 * len(entries) * timing.horizon
    if rows > MAX_COLLISION_ROWS:
        assert timing is not None
        errors.add(
            path,
            f"{len(entries)} links with timing.horizon = {timing.horizon} give {rows} collision"
            f" rows (2 x links x horizon), more than the limit of {MAX_COLLISION_ROWS}",
        )
    seen: dict[tuple[int, int], int] = {}
    links: list[Link] = []
    for index, entry in enumerate(entries):
        t = Table(entry, f"{path}[{index}]", key_set("links[]"))
        pair = t.read("between", _between, ids)
        if pair is not None and pair in seen:
            t.errors.add(
                t.p("between"),
                f"duplicate link: vehicles {pair[0]} and {pair[1]} are already linked by"
                f" {path}[{seen[pair]}]",
            )
        elif pair is not None:
            seen[pair] = index
        if t.errors:
            errors.extend(t.errors)
        else:
            links.append(Link(*known(pair)))
    if ids is not None and len(links) == len(entries):
        degree = dict.fromkeys(ids, 0)
        for link in links:
            degree[link.i] += 1
            degree[link.j] += 1
        for vid in sorted(ids):
            if degree[vid] < MIN_NEIGHBOURS:
                noun = "neighbour" if degree[vid] == 1 else "neighbours"
                errors.add(
                    path,
                    f"vehicle {vid} has {degree[vid]} {noun}; fault isolation needs at least"
                    f" {MIN_NEIGHBOURS} (paper III.A)",
                )
    errors.raise_any()
    return tuple(links)


def _between(raw: Any, path: str, ids: set[int] | None) -> tuple[int, int]:
    """A link's ``[i, j]``: two different vehicle ids (defined ones, when ``ids`` is known),
    as ``(min, max)``."""
    if isinstance(raw, str) or not isinstance(raw, Sequence) or len(raw) != 2:
        fail(path, f"must be a pair of vehicle ids [i, j] (got {describe(raw)})")
    a = read_int(raw[0], f"{path}[0]")
    b = read_int(raw[1], f"{path}[1]")
    for vid in (a, b):
        if ids is not None and vid not in ids:
            fail(path, f"vehicle {shown(vid)} is not defined")
    if a == b:
        fail(path, f"a vehicle cannot be linked to itself (got [{a}, {b}])")
    return (min(a, b), max(a, b))
