"""The scenario's fleet: ``[target]``, ``[[vehicles]]``, ``[[links]]`` (the interaction graph)
and ``[[formations]]``, and the check that every formation keeps linked slots ``safety.d_min``
apart (``scenarios/README.md`` documents each key). Parsers raise
:class:`~agents.scenario.readers.Invalid` naming the dotted key. Units: m, m/s, s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from agents.scenario.limits import (
    MAX_COLLISION_ROWS,
    MAX_COORD,
    MAX_FORMATIONS,
    MAX_VEHICLE_ID,
    MAX_VEHICLE_STEPS,
    MAX_VEHICLES,
    SPACING_TOL,
)
from agents.scenario.readers import (
    Table,
    as_table,
    describe,
    fail,
    fmt,
    join,
    key_name,
    read_float,
    read_int,
    read_tables,
    read_vec2,
    shown,
    slot_key,
)
from agents.scenario.tables import (
    Formation,
    Link,
    Safety,
    Target,
    Timing,
    Vec2,
    VehicleInit,
    VehicleParams,
)

__all__ = [
    "MIN_NEIGHBOURS",
    "check_linked_slots",
    "parse_formations",
    "parse_links",
    "parse_target",
    "parse_vehicles",
]


MIN_NEIGHBOURS = 2
"""Every vehicle needs at least this many neighbours so a fault can be isolated (paper III.A)."""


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


def parse_target(raw: Any, vehicle: VehicleParams) -> Target:
    """``[target]``: the fleet reference point's position (m) and velocity (m/s)."""
    t = Table(raw, "target", ("position",), ("velocity",))
    position = read_vec2(t["position"], t.p("position"), limit=MAX_COORD)
    return Target(position=position, velocity=_velocity(t, vehicle))


def parse_vehicles(
    raw: Any, safety: Safety, vehicle: VehicleParams, timing: Timing
) -> tuple[VehicleInit, ...]:
    """``[[vehicles]]``, sorted by id: unique ids, initial states, at least ``safety.d_min``
    apart, within the size limits of a run."""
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


def parse_links(raw: Any, ids: set[int], timing: Timing) -> tuple[Link, ...]:
    """``[[links]]`` in file order, each ``i < j``: distinct links between defined vehicles, each
    vehicle with at least :data:`MIN_NEIGHBOURS` neighbours."""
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


def parse_formations(raw: Any, ids: set[int]) -> tuple[Formation, ...]:
    """``[[formations]]``: the first at 0, strictly increasing in ``at`` (s), each with exactly
    one slot (m) per vehicle."""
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


def check_linked_slots(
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
