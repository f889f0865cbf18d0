"""The scenario loader: :func:`load_scenario` reads a TOML file, :func:`parse_scenario` validates
an already parsed mapping (TOML or JSON), and both return a
:class:`~agents.scenario.schema.Scenario` or raise :class:`ScenarioError` with every problem
found, each naming its dotted key path (``<file>: <dotted.key>: <reason>``, or ``N errors in
<file>:`` and one line per error).

``scenarios/README.md`` (section "Scenario file reference") documents every key and rule. Units:
s, m, m/s, m/s^2.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agents.algorithm import Algorithm
from agents.scenario.key_sets import key_set
from agents.scenario.limits import MAX_FILE_BYTES
from agents.scenario.parse_faults import parse_fault_script
from agents.scenario.parse_fleet import parse_links, parse_target, parse_vehicles, vehicle_ids
from agents.scenario.parse_formations import check_linked_slots, parse_formations
from agents.scenario.parse_parameters import (
    parse_channels,
    parse_reconfiguration,
    parse_safety,
    parse_timing,
    parse_vehicle_params,
    parse_weights,
)
from agents.scenario.readers import Invalid, read_enum, read_name, read_str
from agents.scenario.schema import Scenario
from agents.scenario.table import Table, known

__all__ = ["MAX_ERRORS_SHOWN", "ScenarioError", "load_scenario", "parse_scenario"]

MAX_ERRORS_SHOWN = 50
"""Errors listed in one message at most (the rest are counted); ``errors`` holds them all."""


class ScenarioError(Exception):
    """A scenario that cannot be read or is invalid.

    ``source`` is the file (or ``"<scenario>"``), ``errors`` every problem found as
    ``(path, reason)``: the dotted key path of the offending value (``timing.dt``,
    ``vehicles[2].id``, ``formations[1].slots.3``; ``<file>`` when the file cannot be read,
    ``<toml>`` when it is not valid TOML) and what is wrong; ``path`` and ``reason`` are the
    first. The message is ``<source>: <path>: <reason>`` for one error and ``N errors in
    <source>:`` followed by one ``  <path>: <reason>`` line per error for several.
    """

    def __init__(self, source: str, path: str, reason: str, *more: tuple[str, str]) -> None:
        self.source = source
        self.path = path
        self.reason = reason
        self.errors: tuple[tuple[str, str], ...] = ((path, reason), *more)
        super().__init__(_message(source, self.errors))

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.source, *self.errors[0], *self.errors[1:]))


def _message(source: str, errors: tuple[tuple[str, str], ...]) -> str:
    if len(errors) == 1:
        return f"{source}: {errors[0][0]}: {errors[0][1]}"
    lines = [f"{len(errors)} errors in {source}:"]
    lines += [f"  {path}: {reason}" for path, reason in errors[:MAX_ERRORS_SHOWN]]
    if len(errors) > MAX_ERRORS_SHOWN:
        lines.append(f"  ... and {len(errors) - MAX_ERRORS_SHOWN} more")
    return "\n".join(lines)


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
    and build the :class:`Scenario`. Raises :class:`ScenarioError` with every problem found."""
    try:
        return _parse(data)
    except Invalid as exc:
        raise ScenarioError(source, *exc.errors[0], *exc.errors[1:]) from None


def _parse(data: Mapping[str, Any]) -> Scenario:
    """Every table checked, each against those it depends on when they are valid (a check
    against an invalid one is skipped: its own errors are reported)."""
    top = Table(data, "", key_set(""))
    name = top.read("name", read_name)
    description = top.read("description", read_str) if top.has("description") else ""
    seed = top.integer("seed")
    algorithm = top.read("algorithm", read_enum, Algorithm) if top.has("algorithm") else None

    timing = top.read("timing", parse_timing)
    vehicle = top.read("vehicle", parse_vehicle_params)
    weights = top.read("weights", parse_weights)
    safety = top.read("safety", parse_safety)
    channels = top.read("channels", parse_channels, timing)
    reconfiguration = top.read("reconfiguration", parse_reconfiguration, channels)
    target = top.read("target", parse_target, vehicle)
    vehicles = top.read("vehicles", parse_vehicles, safety, vehicle, timing)
    ids = vehicle_ids(top["vehicles"], "vehicles") if top.has("vehicles") else None
    links = top.read("links", parse_links, ids, timing)
    schedule = top.read("formations", parse_formations, ids)
    formations = None if schedule is None else schedule[0]
    if schedule is not None and links is not None and safety is not None and ids is not None:
        top.check(check_linked_slots, *schedule, links, safety, "formations")
    faults = top.read("faults", parse_fault_script, ids, timing) if top.has("faults") else ((), ())
    campaign = None
    if top.has("campaign"):  # only fleet campaign reads it: its parser is imported on demand
        from agents.scenario.parse_campaign import check_campaign_keys, parse_campaign

        needed = (ids, timing, vehicle, safety, reconfiguration, formations)
        if any(value is None for value in needed):
            top.read("campaign", check_campaign_keys)  # its keys: the rest needs those tables
        else:
            campaign = top.read("campaign", parse_campaign, *needed)
    top.close()

    return Scenario(
        name=known(name),
        description=known(description),
        seed=known(seed),
        algorithm=Algorithm.RECONFIGURABLE if algorithm is None else algorithm,
        timing=known(timing),
        vehicle=known(vehicle),
        weights=known(weights),
        safety=known(safety),
        reconfiguration=known(reconfiguration),
        channels=known(channels),
        target=known(target),
        vehicles=known(vehicles),
        links=known(links),
        formations=known(formations),
        faults=known(faults)[0],
        campaign=campaign,
        process_faults=known(faults)[1],
    )
