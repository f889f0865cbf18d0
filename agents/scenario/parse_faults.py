"""The scenario's fault script, ``[[faults]]``: channel faults (an entry with a ``channel``:
fail, restore, degrade) and process faults (kill, stop, cont, hang, restart), the latter checked
in time order against what each vehicle then is (``scenarios/README.md`` documents each key).
Raises :class:`~agents.scenario.readers.Invalid` with every error found, each naming its dotted
key; checks against ``[timing]`` or the vehicle ids are skipped when those are invalid. Units: s.
"""

from __future__ import annotations

from typing import Any

from agents.scenario.key_sets import key_set
from agents.scenario.limits import MAX_FAULTS
from agents.scenario.readers import (
    Errors,
    describe,
    fail,
    fmt,
    read_enum,
    read_float,
    read_int,
    read_tables,
    shown,
)
from agents.scenario.table import Table, known
from agents.scenario.tables import FaultEvent, ProcessAction, ProcessFault, Timing
from bus.messages import Channel, FaultAction

__all__ = ["parse_fault_script"]


_DEGRADE_KEYS = ("latency", "loss", "duplicate", "reorder")
"""Keys of a ``[[faults]]`` entry that only a ``degrade`` action takes."""


def parse_fault_script(
    raw: Any, path: str, ids: set[int] | None, timing: Timing | None
) -> tuple[tuple[FaultEvent, ...], tuple[ProcessFault, ...]]:
    """The channel faults and the process faults of ``[[faults]]``, each sorted by ``at``
    (stable); the degrade keys only with ``action = "degrade"``, a channel only with a channel
    action; the process faults checked in time order (when every entry is valid)."""
    entries = read_tables(raw, path)
    if len(entries) > MAX_FAULTS:
        fail(path, f"at most {MAX_FAULTS} fault events (got {len(entries)})")
    errors = Errors()
    events: list[FaultEvent] = []
    processes: list[tuple[int, ProcessFault]] = []
    for index, entry in enumerate(entries):
        event = errors.attempt(_entry, entry, f"{path}[{index}]", ids, timing)
        if isinstance(event, ProcessFault):
            processes.append((index, event))
        elif event is not None:
            events.append(event)
    events.sort(key=lambda e: e.at)
    processes.sort(key=lambda item: item[1].at)
    if not errors and ids is not None:
        errors.attempt(_check_process_order, processes, ids, path)
    errors.raise_any()
    return tuple(events), tuple(ev for _, ev in processes)


def _entry(
    raw: Any, path: str, ids: set[int] | None, timing: Timing | None
) -> FaultEvent | ProcessFault:
    """One ``[[faults]]`` entry."""
    t = Table(raw, path, key_set("faults[]"))
    at = t.read("at", _time, timing)
    vid = t.read("vehicle", _vehicle, ids)
    action = t.read("action", _action)
    if isinstance(action, ProcessAction):
        if t.has("channel"):
            t.errors.add(
                t.p("channel"),
                f'not allowed with action = "{action}" (a process fault has no channel)',
            )
        for key in _DEGRADE_KEYS:
            if t.has(key):
                t.errors.add(
                    t.p(key), f'only allowed with action = "degrade" (got action "{action}")'
                )
        t.close()
        return ProcessFault(at=known(at), vehicle=known(vid), action=action)
    if action is not None and not t.has("channel") and "channel" not in t.hinted:
        t.errors.add(t.p("channel"), "missing required key")
    channel = t.read("channel", read_enum, Channel)
    if action is not None and action is not FaultAction.DEGRADE:
        for key in _DEGRADE_KEYS:
            if t.has(key):
                t.errors.add(
                    t.p(key), f'only allowed with action = "degrade" (got action "{action}")'
                )
    elif action is not None and not any(t.has(k) or k in t.hinted for k in _DEGRADE_KEYS):
        t.errors.add(
            t.path,
            'action "degrade" needs at least one of latency, loss, duplicate, reorder (got none)',
        )
    latency, loss, duplicate, reorder = (t.number(key) for key in _DEGRADE_KEYS)
    t.close()
    return FaultEvent(
        at=known(at),
        vehicle=known(vid),
        channel=known(channel),
        action=known(action),
        latency=latency,
        loss=loss,
        duplicate=duplicate,
        reorder=reorder,
    )


def _time(raw: Any, path: str, timing: Timing | None) -> float:
    """An event's ``at`` (s), within the run when ``[timing]`` is known."""
    at = read_float(raw, path)
    if timing is not None and not 0.0 <= at <= timing.duration:
        fail(path, f"must be in [0, timing.duration = {fmt(timing.duration)}] (got {raw!r})")
    return at


def _vehicle(raw: Any, path: str, ids: set[int] | None) -> int:
    """An event's ``vehicle``: a defined id (when the ids are known)."""
    vid = read_int(raw, path)
    if ids is not None and vid not in ids:
        fail(path, f"vehicle {shown(vid)} is not defined")
    return vid


def _action(raw: Any, path: str) -> FaultAction | ProcessAction:
    """A channel action or a process action."""
    if isinstance(raw, str) and raw in FaultAction._value2member_map_:
        return FaultAction(raw)
    if isinstance(raw, str) and raw in ProcessAction._value2member_map_:
        return ProcessAction(raw)
    choices = ", ".join(f'"{a.value}"' for a in (*FaultAction, *ProcessAction))
    got = shown(raw) if isinstance(raw, str) else describe(raw)
    fail(path, f"must be one of: {choices} (got {got})")


# What each process action needs the vehicle to be, and what it makes of it.
_PROCESS_RULES: dict[ProcessAction, tuple[frozenset[str], str]] = {
    ProcessAction.KILL: (frozenset({"alive", "stopped", "hung"}), "dead"),
    ProcessAction.STOP: (frozenset({"alive", "hung"}), "stopped"),
    ProcessAction.CONT: (frozenset({"stopped"}), "resumed"),
    ProcessAction.HANG: (frozenset({"alive"}), "hung"),
    ProcessAction.RESTART: (frozenset({"dead"}), "alive"),
}


def _check_process_order(found: list[tuple[int, ProcessFault]], ids: set[int], path: str) -> None:
    """The process faults (``(entry index, fault)`` sorted by ``at``) in time order against
    what each vehicle is then: ``kill`` a running, stopped or hung one, ``stop`` a running or
    hung one, ``cont`` a stopped one, ``hang`` a running one, ``restart`` a killed one. The
    first violation is reported (what follows it depends on it)."""
    state = dict.fromkeys(ids, "alive")
    before_stop: dict[int, str] = {}
    for index, ev in found:
        allowed, after = _PROCESS_RULES[ev.action]
        now = state[ev.vehicle]
        if now not in allowed:
            fail(
                f"{path}[{index}].action",
                f'"{ev.action}" needs vehicle {ev.vehicle} {" or ".join(sorted(allowed))} at'
                f" t = {fmt(ev.at)} s, but it is {now} then",
            )
        if ev.action is ProcessAction.STOP:
            before_stop[ev.vehicle] = now
        state[ev.vehicle] = before_stop.pop(ev.vehicle) if after == "resumed" else after
