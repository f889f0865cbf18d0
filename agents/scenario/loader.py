"""The scenario loader: :func:`load_scenario` reads a TOML file, :func:`parse_scenario` validates
an already parsed mapping (TOML or JSON), and both return a
:class:`~agents.scenario.schema.Scenario` or raise :class:`ScenarioError` naming the dotted key
path of the first problem found (``<file>: <dotted.key>: <reason>``).

``scenarios/README.md`` (section "Scenario file reference") documents every key and rule. Units:
s, m, m/s, m/s^2.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agents.algorithm import Algorithm
from agents.scenario.limits import MAX_FILE_BYTES, MAX_SEED
from agents.scenario.parse_campaign import parse_campaign
from agents.scenario.parse_faults import parse_faults, parse_process_faults
from agents.scenario.parse_fleet import (
    check_linked_slots,
    parse_formations,
    parse_links,
    parse_target,
    parse_vehicles,
)
from agents.scenario.parse_parameters import (
    parse_channels,
    parse_reconfiguration,
    parse_safety,
    parse_timing,
    parse_vehicle_params,
    parse_weights,
)
from agents.scenario.readers import Invalid, Table, read_enum, read_int, read_name, read_str
from agents.scenario.schema import Scenario

__all__ = ["ScenarioError", "load_scenario", "parse_scenario"]


class ScenarioError(Exception):
    """A scenario that cannot be read or is invalid.

    ``source`` is the file (or ``"<scenario>"``), ``path`` the dotted key path of the offending
    value (``timing.dt``, ``vehicles[2].id``, ``formations[1].slots.3``; ``<file>`` when the file
    cannot be read, ``<toml>`` when it is not valid TOML) and ``reason`` what is wrong.
    """

    def __init__(self, source: str, path: str, reason: str) -> None:
        super().__init__(f"{source}: {path}: {reason}")
        self.source = source
        self.path = path
        self.reason = reason

    def __reduce__(self) -> tuple[type[ScenarioError], tuple[str, str, str]]:
        return (type(self), (self.source, self.path, self.reason))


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
    and build the :class:`Scenario`. Raises :class:`ScenarioError` for the first problem."""
    try:
        return _parse(data)
    except Invalid as exc:
        raise ScenarioError(source, exc.path, exc.reason) from None


def _parse(data: Mapping[str, Any]) -> Scenario:
    top = Table(
        data,
        "",
        required=(
            "name",
            "timing",
            "vehicle",
            "weights",
            "safety",
            "reconfiguration",
            "channels",
            "target",
            "vehicles",
            "links",
            "formations",
        ),
        optional=("description", "seed", "algorithm", "faults", "campaign"),
    )

    name = read_name(top["name"], "name")
    description = read_str(top["description"], "description") if top.has("description") else ""
    seed = read_int(top["seed"], "seed", ge=0, le=MAX_SEED) if top.has("seed") else 0
    algorithm = (
        read_enum(top["algorithm"], "algorithm", Algorithm)
        if top.has("algorithm")
        else Algorithm.RECONFIGURABLE
    )

    timing = parse_timing(top["timing"])
    vehicle = parse_vehicle_params(top["vehicle"])
    weights = parse_weights(top["weights"])
    safety = parse_safety(top["safety"])
    channels = parse_channels(top["channels"], timing)
    reconfiguration = parse_reconfiguration(top["reconfiguration"], channels)
    target = parse_target(top["target"], vehicle)
    vehicles = parse_vehicles(top["vehicles"], safety, vehicle, timing)
    ids = {v.id for v in vehicles}
    links = parse_links(top["links"], ids, timing)
    formations = parse_formations(top["formations"], ids)
    check_linked_slots(formations, links, safety)
    faults = parse_faults(top["faults"], ids, timing) if top.has("faults") else ()
    process_faults = parse_process_faults(top["faults"], ids, timing) if top.has("faults") else ()
    campaign = (
        parse_campaign(top["campaign"], ids, timing, vehicle, safety, reconfiguration, formations)
        if top.has("campaign")
        else None
    )

    return Scenario(
        name=name,
        description=description,
        seed=seed,
        algorithm=algorithm,
        timing=timing,
        vehicle=vehicle,
        weights=weights,
        safety=safety,
        reconfiguration=reconfiguration,
        channels=channels,
        target=target,
        vehicles=vehicles,
        links=links,
        formations=formations,
        faults=faults,
        campaign=campaign,
        process_faults=process_faults,
    )
