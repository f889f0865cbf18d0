"""The JSON Schema of scenario files (agents/scenario/json_schema.py, ``fleet schema``): a valid
draft 2020-12 schema, built from the key sets, that accepts every shipped scenario and every
file the loader accepts, and rejects unknown keys, wrong types and missing keys."""

from __future__ import annotations

import copy
import dataclasses
import json
import tomllib
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.scenario import (
    Campaign,
    Channels,
    Reconfiguration,
    Safety,
    ScenarioError,
    Target,
    Timing,
    VehicleInit,
    VehicleParams,
    Weights,
    load_scenario,
    parse_scenario,
)
from agents.scenario.family_spec import FamilySpec
from agents.scenario.json_schema import scenario_schema
from agents.scenario.key_sets import all_key_sets, key_set
from orchestrator.cli import main
from orchestrator.families import draw_family, family_scenario
from tests.agents.scenario.test_scenario_fuzz import mutants

SCENARIOS = sorted((Path(__file__).resolve().parents[3] / "scenarios").glob("*.toml"))
VALIDATOR = jsonschema.Draft202012Validator(scenario_schema())


def shipped(name: str = "paper_triangle") -> dict[str, Any]:
    path = next(p for p in SCENARIOS if p.stem == name)
    return tomllib.loads(path.read_text(encoding="utf-8"))


def problems(data: Any) -> list[str]:
    return [error.json_path for error in VALIDATOR.iter_errors(data)]


def test_the_schema_is_a_draft_2020_12_schema() -> None:
    jsonschema.Draft202012Validator.check_schema(scenario_schema())


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_is_valid(path: Path) -> None:
    assert problems(tomllib.loads(path.read_text(encoding="utf-8"))) == []


def edited(change: Any) -> dict[str, Any]:
    data = shipped()
    change(data)
    return data


MALFORMED = [
    ("unknown-top-key", lambda d: d.update(colour="red"), "$"),
    ("misspelt-table", lambda d: d.update(saftey=d.pop("safety")), "$"),
    ("unknown-key", lambda d: d["timing"].update(dtt=0.1), "$.timing"),
    ("unknown-entry-key", lambda d: d["vehicles"][0].update(mass=1.0), "$.vehicles[0]"),
    ("string-number", lambda d: d["vehicle"].update(u_max="3"), "$.vehicle.u_max"),
    ("bool-number", lambda d: d["timing"].update(dt=True), "$.timing.dt"),
    ("float-integer", lambda d: d["timing"].update(horizon=20.5), "$.timing.horizon"),
    ("out-of-bounds", lambda d: d["safety"].update(d_min=0.0), "$.safety.d_min"),
    ("short-pair", lambda d: d["target"].update(position=[1.0]), "$.target.position"),
    ("missing-key", lambda d: d["timing"].pop("dt"), "$.timing"),
    ("unknown-algorithm", lambda d: d.update(algorithm="clever"), "$.algorithm"),
    (
        "bad-slot-id",
        lambda d: d["formations"][0]["slots"].update(x=[0, 0]),
        "$.formations[0].slots",
    ),
    ("process-with-channel", lambda d: d["faults"][0].update(action="kill"), "$.faults[0]"),
    ("channel-action-without", lambda d: d["faults"][0].pop("channel"), "$.faults[0]"),
    ("fail-with-loss", lambda d: d["faults"][0].update(loss=0.5), "$.faults[0]"),
    ("slots-and-from", lambda d: d["formations"][1].update({"from": 0}), "$.formations[1]"),
    ("rotate-without-from", lambda d: d["formations"][1].update(rotate=9), "$.formations[1]"),
]


@pytest.mark.parametrize(("change", "where"), [pytest.param(c, w, id=n) for n, c, w in MALFORMED])
def test_malformed_files_are_rejected_by_the_schema_and_the_loader(change: Any, where: str) -> None:
    data = edited(change)
    assert where in problems(data)
    with pytest.raises(ScenarioError):
        parse_scenario(data)


def test_the_schema_describes_every_key_with_its_unit_and_default() -> None:
    schema = scenario_schema()
    timing = schema["$defs"]["timing"]
    assert timing["required"] == ["dt", "horizon", "duration"]
    assert timing["properties"]["dt"] == {
        "description": "Sampling period: one control step. [s]",
        "type": "number",
        "minimum": 0.001,
        "maximum": 10.0,
    }
    assert schema["$defs"]["channels"]["properties"]["fast_loss"]["default"] == 0.0
    assert schema["$defs"]["formations"]["properties"]["scale"]["exclusiveMinimum"] == 0.0
    families = schema["$defs"]["campaign.families"]["properties"]
    assert families["vehicles"]["default"] == [3, 8]
    for keys in all_key_sets():
        node = schema if not keys.name else schema["$defs"][keys.name.removesuffix("[]")]
        assert list(node["properties"]) == list(keys.names)


# ---- the key sets against the loader ----------------------------------------------------------

TABLES = [
    ("timing", Timing),
    ("vehicle", VehicleParams),
    ("weights", Weights),
    ("safety", Safety),
    ("reconfiguration", Reconfiguration),
    ("channels", Channels),
    ("target", Target),
    ("vehicles[]", VehicleInit),
    ("campaign", Campaign),
    ("campaign.families", FamilySpec),
]


@pytest.mark.parametrize(("table", "cls"), TABLES, ids=[t for t, _ in TABLES])
def test_the_key_sets_are_the_fields_of_the_tables(table: str, cls: type) -> None:
    assert key_set(table).names == tuple(f.name for f in dataclasses.fields(cls))


DEFAULTED = [
    (keys.name, key.name, key.default)
    for keys in all_key_sets()
    if keys.name in ("", "reconfiguration", "channels", "target", "vehicles[]")
    for key in keys.keys
    if not key.required and key.default is not None and key.kind != "tables"
]


@pytest.mark.parametrize(
    ("table", "key", "default"), DEFAULTED, ids=[f"{t}.{k}" for t, k, _ in DEFAULTED]
)
def test_a_default_is_what_the_loader_takes_for_a_key_left_out(
    table: str, key: str, default: Any
) -> None:
    data = shipped()
    node = data if not table else data[table.removesuffix("[]")]
    node = node[0] if table.endswith("[]") else node
    node[key] = copy.deepcopy(default)
    given_default = parse_scenario(data)
    del node[key]
    assert parse_scenario(data) == given_default


# ---- the schema is never stricter than the loader ---------------------------------------------


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutants(kinds=("near", "near", "delete", "add"), most=2))
def test_a_file_the_loader_accepts_the_schema_accepts(case: tuple[str, Any]) -> None:
    name, data = case
    try:
        parse_scenario(data, name)
    except ScenarioError:
        return
    assert problems(data) == []


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32), st.integers(0, 10**6))
def test_random_family_scenarios_are_valid(seed: int, index: int) -> None:
    base = load_scenario(next(p for p in SCENARIOS if p.stem == "campaign_families"))
    sc = family_scenario(base, draw_family(base, seed, index))
    assert problems(json.loads(json.dumps(sc.to_dict()))) == []


def test_fleet_schema_prints_it(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == scenario_schema()
