"""The scenario's fault script, ``[[faults]]``: channel faults (an entry with a ``channel``:
fail, restore, degrade) and process faults (kill, stop, cont, hang, restart), the latter checked
in time order against what each vehicle then is (``scenarios/README.md`` documents each key).
Parsers raise :class:`~agents.scenario.readers.Invalid` naming the dotted key. Units: s.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from agents.scenario.limits import MAX_FAULTS, MAX_TIME
from agents.scenario.readers import (
    Table,
    fail,
    fmt,
    join,
    read_enum,
    read_float,
    read_int,
    read_tables,
    shown,
)
from agents.scenario.tables import FaultEvent, ProcessAction, ProcessFault, Timing
from bus.messages import Channel, FaultAction

__all__ = ["parse_faults", "parse_process_faults"]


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


def parse_faults(raw: Any, ids: set[int], timing: Timing) -> tuple[FaultEvent, ...]:
    """The channel-fault entries of ``[[faults]]``, sorted by ``at`` (stable); the degrade keys
    only with ``action = "degrade"``."""
    entries = read_tables(raw, "faults")
    if len(entries) > MAX_FAULTS:
        fail("faults", f"at most {MAX_FAULTS} fault events (got {len(entries)})")
    events: list[FaultEvent] = []
    for index, entry in enumerate(entries):
        if _process_action(entry, f"faults[{index}]") is not None:
            continue  # a process fault: parse_process_faults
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


def parse_process_faults(raw: Any, ids: set[int], timing: Timing) -> tuple[ProcessFault, ...]:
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
