"""The scenario's formation schedule, ``[[formations]]``: each entry gives its ``slots``, or is
relative to an earlier entry (``from``, then ``rotate``, ``scale``, ``translate``, ``permute``)
and resolved here to ordinary slots; and the check that every formation keeps linked slots
``safety.d_min`` apart (``scenarios/README.md`` documents each key). Parsers raise
:class:`~agents.scenario.readers.Invalid` with every error found. Units: m, s, degrees.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from agents.scenario.key_sets import key_set
from agents.scenario.limits import MAX_COORD, MAX_FORMATIONS, SPACING_TOL
from agents.scenario.readers import (
    Errors,
    as_table,
    fail,
    fmt,
    join,
    key_name,
    read_int,
    read_tables,
    read_vec2,
    slot_key,
)
from agents.scenario.table import Table, known
from agents.scenario.tables import Formation, Link, Safety, Vec2

__all__ = ["RESOLUTION", "check_linked_slots", "parse_formations", "resolve"]

RESOLUTION = 9
"""Decimals (m) a resolved slot is rounded to: 1 nm, so that ``rotate = 90`` of ``[10, 0]``
gives ``[0, 10]`` and not ``[6.1e-16, 10]``."""


def parse_formations(
    raw: Any, path: str, ids: set[int] | None
) -> tuple[tuple[Formation, ...], dict[int, int]]:
    """``[[formations]]``: the first at 0, strictly increasing in ``at`` (s), each with exactly
    one slot (m) per vehicle (checked when the vehicle ids are known). Returns the formations,
    relative ones resolved, and the index each relative one is ``from``."""
    entries = read_tables(raw, path)
    if not entries:
        fail(path, "must define at least one formation (got an empty list)")
    if len(entries) > MAX_FORMATIONS:
        fail(path, f"at most {MAX_FORMATIONS} formations (got {len(entries)})")
    errors = Errors()
    formations: list[Formation | None] = []
    sources: dict[int, int] = {}
    previous_at: float | None = None
    for index, entry in enumerate(entries):
        t = Table(entry, f"{path}[{index}]", key_set("formations[]"))
        at = t.number("at")
        if at is not None and index == 0 and at != 0.0:
            t.errors.add(t.p("at"), f"the first formation must be at 0 (got {t['at']!r})")
        elif at is not None and previous_at is not None and at <= previous_at:
            t.errors.add(
                t.p("at"),
                f"must be > {path}[{index - 1}].at = {fmt(previous_at)}: formations"
                f" must be strictly increasing in time (got {t['at']!r})",
            )
        previous_at = at
        slots: dict[int, Vec2] | None = None
        if t.has("slots"):
            slots = t.read("slots", _slots, ids)
        elif t.has("from"):
            slots = _relative(t, index, formations)
            sources[index] = t["from"]
        if t.errors or slots is None:  # None without an error: its base formation is invalid
            errors.extend(t.errors)
            formations.append(None)
        else:
            formations.append(Formation(at=known(at), slots=tuple(sorted(slots.items()))))
    errors.raise_any()
    return tuple(known(f) for f in formations), sources


def _slots(raw: Any, path: str, ids: set[int] | None) -> dict[int, Vec2]:
    """A ``slots`` table: one ``[x, y]`` (m) per vehicle, every defined vehicle exactly once."""
    errors = Errors()
    slots: dict[int, Vec2] = {}
    given: set[int] = set()
    for key, value in as_table(raw, path).items():
        key_path = join(path, key_name(key))
        vid = errors.attempt(slot_key, key, key_path)
        if vid is None:
            continue
        if ids is not None and vid not in ids:
            errors.add(key_path, f"vehicle {vid} is not defined")
        elif vid in given:
            errors.add(key_path, f"duplicate slot for vehicle {vid}")
        else:
            given.add(vid)
            offset = errors.attempt(read_vec2, value, key_path, limit=MAX_COORD)
            if offset is not None:
                slots[vid] = offset
    missing = sorted((ids or set()) - given)
    if missing:
        noun = "vehicle" if len(missing) == 1 else "vehicles"
        errors.add(
            path,
            f"missing {noun} {', '.join(map(str, missing))} (every vehicle needs exactly one slot)",
        )
    errors.raise_any()
    return slots


def _relative(t: Table, index: int, formations: list[Formation | None]) -> dict[int, Vec2] | None:
    """The slots of the formation relative to ``formations[from]``: None when a key is
    invalid (recorded) or that formation is."""
    source = t.integer("from")
    if source is not None and source >= index:
        reason = (
            "the first formation cannot be relative: give its slots"
            if index == 0
            else f"must be the index of an earlier formation, 0 to {index - 1} (got {source})"
        )
        t.errors.add(t.p("from"), reason)
        return None
    base = None if source is None else formations[source]
    rotate, scale, translate = t.number("rotate"), t.number("scale"), t.pair("translate")
    permute = t.read("permute", _permutation, base) if t.has("permute") and base else {}
    if base is None or None in (rotate, scale, translate, permute):
        return None
    slots = resolve(base.as_dict(), known(rotate), known(scale), known(translate), known(permute))
    for vid, (x, y) in sorted(slots.items()):
        if max(abs(x), abs(y)) > MAX_COORD:
            t.errors.add(
                t.path,
                f"resolves vehicle {vid}'s slot to [{x:g}, {y:g}], beyond the coordinate limit"
                f" of {fmt(MAX_COORD)} m",
            )
            return None
    return slots


def _permutation(raw: Any, path: str, base: Formation) -> dict[int, int]:
    """A ``permute`` table ``i = j`` (vehicle i takes vehicle j's slot of ``base``): vehicles of
    the formation, the ones given taking each other's slots exactly once."""
    moves: dict[int, int] = {}
    slots = base.as_dict()
    for key, value in as_table(raw, path).items():
        key_path = join(path, key_name(key))
        vid = slot_key(key, key_path)
        taken = read_int(value, key_path)
        for v in (vid, taken):
            if v not in slots:
                fail(key_path, f"vehicle {v} is not defined")
        moves[vid] = taken
    if sorted(moves) != sorted(moves.values()):
        fail(
            path,
            f"not a permutation: vehicles {sorted(moves)} would take the slots of"
            f" {sorted(moves.values())}; the vehicles given must take each other's slots, each"
            " once (e.g. {1 = 2, 2 = 1})",
        )
    return moves


def resolve(
    slots: Mapping[int, Vec2],
    rotate: float,
    scale: float,
    translate: Vec2,
    permute: Mapping[int, int],
) -> dict[int, Vec2]:
    """``slots`` (m) permuted (vehicle i takes vehicle ``permute[i]``'s slot), rotated by
    ``rotate`` (degrees, counter-clockwise) and scaled by ``scale`` about their centroid, then
    shifted by ``translate`` (m); the order does not matter (the centroid is the same for every
    permutation). Rounded to :data:`RESOLUTION` decimals."""
    n = len(slots)
    cx = sum(x for x, _ in slots.values()) / n
    cy = sum(y for _, y in slots.values()) / n
    angle = math.radians(rotate)
    cos, sin = math.cos(angle), math.sin(angle)
    out: dict[int, Vec2] = {}
    for vid in slots:
        x, y = slots[permute.get(vid, vid)]
        dx, dy = x - cx, y - cy
        out[vid] = (
            _rounded(cx + scale * (cos * dx - sin * dy) + translate[0]),
            _rounded(cy + scale * (sin * dx + cos * dy) + translate[1]),
        )
    return out


def _rounded(x: float) -> float:
    return round(x, RESOLUTION) + 0.0  # + 0.0: no -0.0


def _apart(distance: float, d_min: float) -> tuple[str, str]:
    """``distance`` and ``d_min`` (m) with 2 decimals, or as many more as it takes to tell them
    apart (a distance just below ``d_min`` must not print as ``d_min`` itself)."""
    for digits in range(2, 13):
        shown = (f"{distance:.{digits}f}", f"{d_min:.{digits}f}")
        if shown[0] != shown[1]:
            break
    return shown


def check_linked_slots(
    formations: tuple[Formation, ...],
    sources: Mapping[int, int],
    links: tuple[Link, ...],
    safety: Safety,
    path: str,
) -> None:
    """Every formation keeps the slots of each linked pair at least ``safety.d_min`` apart
    (within :data:`SPACING_TOL`): a formation that commands linked vehicles closer cannot be
    flown safely. The closest offending pair of each such formation is reported (the first link
    on a tie), a relative one (``sources``: its index -> its ``from``) by its resolved slots.
    Unlinked pairs may be closer: the safety claim is about linked pairs."""
    errors = Errors()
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
            where, which = f"{path}[{index}].slots", "slots"
            if index in sources:
                where, which = f"{path}[{index}]", f"slots (from {path}[{sources[index]}])"
            errors.add(
                where,
                f"vehicles {link.i} and {link.j} are linked but their {which} are {shown} m"
                f" apart, below safety.d_min = {limit} m",
            )
    errors.raise_any()
