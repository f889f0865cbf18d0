"""The scenario's optional ``[campaign]`` table: the ranges a Monte Carlo safety campaign draws
from, checked against the rest of the scenario (``scenarios/README.md`` documents each key);
``[campaign.families]`` is parsed by :mod:`agents.scenario.family_spec`. Raises
:class:`~agents.scenario.readers.Invalid` naming the dotted key. Units: s, m, degrees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from agents.scenario.family_spec import FamilySpecError, parse_family_spec
from agents.scenario.limits import MAX_COORD, SPACING_TOL
from agents.scenario.readers import Table, describe, fail, fmt, read_float, read_int, shown
from agents.scenario.tables import (
    Campaign,
    Formation,
    Reconfiguration,
    Safety,
    Timing,
    VehicleParams,
)

__all__ = ["parse_campaign"]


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


def parse_campaign(
    raw: Any,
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
