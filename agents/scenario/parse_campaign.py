"""The scenario's optional ``[campaign]`` table: the ranges a Monte Carlo safety campaign draws
from, checked against the rest of the scenario (``scenarios/README.md`` documents each key);
``[campaign.families]`` is parsed by :mod:`agents.scenario.family_spec`. Raises
:class:`~agents.scenario.readers.Invalid` with every error of the table, each naming its dotted
key. Units: s, m, degrees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from agents.scenario.family_spec import FamilySpec, FamilySpecError, parse_family_spec
from agents.scenario.key_sets import key_set
from agents.scenario.limits import MAX_COORD, SPACING_TOL
from agents.scenario.readers import describe, fail, fmt, read_float, read_int, shown
from agents.scenario.table import Table, known
from agents.scenario.tables import (
    Campaign,
    Formation,
    Reconfiguration,
    Safety,
    Timing,
    VehicleParams,
)

__all__ = ["check_campaign_keys", "parse_campaign"]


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
    raw: Any, path: str, *, ge: float | None = None, le: float | None = None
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


def check_campaign_keys(raw: Any, path: str) -> None:
    """``[campaign]`` when a table it is checked against is invalid: its keys only."""
    Table(raw, path, key_set("campaign")).close()


def parse_campaign(
    raw: Any,
    path: str,
    ids: set[int],
    timing: Timing,
    vehicle: VehicleParams,
    safety: Safety,
    reconfiguration: Reconfiguration,
    formations: tuple[Formation, ...],
) -> Campaign:
    """``[campaign]``: its ranges, each checked against the scenario it varies (fault times
    within the run, delays up to ``max_age``, scaled formations keeping ``d_min``), or with
    ``[campaign.families]`` the family table instead of the triangle-only keys."""
    t = Table(raw, path, key_set("campaign"))
    families = None
    if t.has("families"):
        for key in _TRIANGLE_ONLY:
            if t.has(key):
                t.errors.add(
                    t.p(key), "not used with [campaign.families] (each family draws its own)"
                )
        families = t.read("families", _families, timing, vehicle, safety)
    fault_time = t.read("fault_time", _float_range, ge=0, le=timing.duration)
    faulty = t.read("faulty", _faulty, ids) if t.has("faulty") else tuple(sorted(ids))
    faulty_count: tuple[int, int] | None = (1, 1)
    if t.has("faulty_count") and faulty is not None:
        faulty_count = t.read("faulty_count", _int_range, ge=0, le=len(faulty))
    delay_steps = t.read("delay_steps", _delays, reconfiguration)
    fast_loss = t.read("fast_loss", _float_range, ge=0, lt=1)
    slow_loss = t.read("slow_loss", _float_range, ge=0, lt=1)
    formation_scale = t.read("formation_scale", _scales, formations[0], safety)
    formation_rotation = t.read("formation_rotation", _float_range, ge=-180, le=180)
    command_time = t.read("command_time", _float_range, gt=0, le=timing.duration)
    changes = t.has("formation_scale") or t.has("formation_rotation")
    misspelt = t.hinted & {"formation_scale", "formation_rotation", "command_time"}
    if changes and not t.has("command_time") and not misspelt:
        t.errors.add(
            t.p("command_time"),
            "missing: formation_scale and formation_rotation need a command time",
        )
    elif t.has("command_time") and not changes and not misspelt:
        t.errors.add(
            t.p("command_time"),
            "needs formation_scale and/or formation_rotation (the command would change nothing)",
        )
    t.close()
    return Campaign(
        fault_time=known(fault_time),
        faulty=known(faulty),
        faulty_count=known(faulty_count),
        delay_steps=delay_steps,
        fast_loss=fast_loss,
        slow_loss=slow_loss,
        formation_scale=formation_scale,
        formation_rotation=formation_rotation,
        command_time=command_time,
        families=families,
    )


def _families(
    raw: Any, path: str, timing: Timing, vehicle: VehicleParams, safety: Safety
) -> FamilySpec:
    try:
        return parse_family_spec(
            raw, path, duration=timing.duration, d_min=safety.d_min, v_max=vehicle.v_max
        )
    except FamilySpecError as exc:
        fail(exc.path, exc.reason)


def _faulty(value: Any, path: str, ids: set[int]) -> tuple[int, ...]:
    """``"any"`` (every vehicle) or a non-empty list of distinct defined ids, sorted."""
    if isinstance(value, str):
        if value != "any":
            fail(path, f'must be "any" or a list of vehicle ids (got {shown(value)})')
        return tuple(sorted(ids))
    if not isinstance(value, Sequence) or not value:
        fail(path, f'must be "any" or a non-empty list of vehicle ids (got {describe(value)})')
    chosen: list[int] = []
    for index, item in enumerate(value):
        vid = read_int(item, f"{path}[{index}]")
        if vid not in ids:
            fail(f"{path}[{index}]", f"vehicle {shown(vid)} is not defined")
        if vid in chosen:
            fail(f"{path}[{index}]", f"duplicate vehicle id {vid}")
        chosen.append(vid)
    return tuple(sorted(chosen))


def _delays(raw: Any, path: str, reconfiguration: Reconfiguration) -> tuple[int, int]:
    """Slow-channel delays (steps), 1 to ``max_age``."""
    delay_steps = _int_range(raw, path, ge=1)
    if delay_steps[1] > reconfiguration.max_age:
        fail(
            path + "[1]",
            f"must be <= reconfiguration.max_age = {reconfiguration.max_age}: a plan older"
            " than max_age is never used, so the slow channel would carry nothing usable"
            f" (got {shown(delay_steps[1])})",
        )
    return delay_steps


def _scales(raw: Any, path: str, first: Formation, safety: Safety) -> tuple[float, float]:
    """Scales (> 0) of ``formations[0]`` that keep its slots within the coordinate limit and
    its closest pair at least ``d_min`` apart."""
    formation_scale = _float_range(raw, path, gt=0)
    _check_scaled_slots(first, formation_scale[1], path + "[1]")
    slots = first.slots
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
                path + "[0]",
                f"commands vehicles {closest[1]} and {closest[2]} to {spacing:.6g} m apart"
                f" (formations[0] spacing {closest[0]:.6g} m times {fmt(formation_scale[0])}),"
                f" closer than safety.d_min = {fmt(safety.d_min)} m: such a formation cannot"
                " be flown safely",
            )
    return formation_scale
