"""Tests for the ``[campaign.families]`` table (agents/scenario/family_spec.py) and its place in the
``[campaign]`` table of the scenario loader."""

from __future__ import annotations

import copy
import json
import math
from typing import Any

import pytest

from agents.scenario import ScenarioError, load_scenario, parse_scenario
from agents.scenario.family_spec import FAMILIES, TOPOLOGIES, FamilySpec
from bench.short_campaign import FAMILIES_TOML, families_raw


def with_families(**changes: Any) -> dict[str, Any]:
    """The shipped campaign with keys of ``[campaign.families]`` replaced (``None`` deletes)."""
    data = copy.deepcopy(families_raw())
    table = data["campaign"]["families"]
    for key, value in changes.items():
        if value is None:
            table.pop(key, None)
        else:
            table[key] = value
    return data


def test_the_shipped_family_campaign_parses() -> None:
    sc = load_scenario(FAMILIES_TOML)
    assert sc.campaign is not None and sc.campaign.families is not None
    spec = sc.campaign.families
    assert spec.drawn == FAMILIES  # every family, weight 1
    assert spec.vehicles == (3, 8) and spec.topologies == TOPOLOGIES
    assert spec.rotation == (-180.0, 180.0) and spec.margin == (0.2, 2.0)
    assert spec.all_algorithms_first == 1000
    assert sc.campaign.delay_steps == (1, 10) and sc.campaign.fast_loss == (0.0, 0.3)


def test_round_trip_through_to_dict() -> None:
    sc = load_scenario(FAMILIES_TOML)
    again = parse_scenario(json.loads(json.dumps(sc.to_dict())))
    assert again == sc
    assert "faulty" not in sc.to_dict()["campaign"]  # a family campaign draws its own


def test_an_empty_table_takes_every_default() -> None:
    data = families_raw()
    data["campaign"]["families"] = {}
    sc = parse_scenario(data)
    assert sc.campaign is not None and sc.campaign.families == FamilySpec()


def test_weights_list_only_the_families_drawn() -> None:
    sc = parse_scenario(with_families(weights={"fast": 2, "process-kill": 0.5}))
    assert sc.campaign is not None and sc.campaign.families is not None
    spec = sc.campaign.families
    assert spec.drawn == ("fast", "process-kill")
    assert dict(spec.weights)["fast"] == 2.0 and dict(spec.weights)["slow"] == 0.0


CASES = [
    ("unknown-key", {"colour": 1}, "campaign.families.colour", "unknown key"),
    ("unknown-family", {"weights": {"fastt": 1}}, "campaign.families.weights.fastt", "unknown"),
    ("no-weight", {"weights": {"fast": 0}}, "campaign.families.weights", "at least one"),
    ("weight-negative", {"weights": {"fast": -1}}, "campaign.families.weights.fast", "[0,"),
    ("vehicles-two", {"vehicles": [2, 5]}, "campaign.families.vehicles[0]", "in [3, 12]"),
    ("vehicles-float", {"vehicles": [3.0, 5]}, "campaign.families.vehicles[0]", "an integer"),
    ("vehicles-reversed", {"vehicles": [6, 4]}, "campaign.families.vehicles", "low must be"),
    ("topology", {"topologies": ["star"]}, "campaign.families.topologies[0]", "one of"),
    ("topology-twice", {"topologies": ["grid", "grid"]}, "campaign.families.topologies[1]", "dup"),
    ("grid-odd", {"topologies": ["grid"]}, "campaign.families.topologies", "even fleet"),
    ("spacing-below-d-min", {"spacing": [3.0, 8.0]}, "campaign.families.spacing[0]", "[4,"),
    ("speed-above-v-max", {"speed": [0.0, 7.0]}, "campaign.families.speed[1]", "6]"),
    ("margin-zero", {"margin": [0.0, 1.0]}, "campaign.families.margin[0]", "(0,"),
    ("command-late", {"command_time": [1.0, 13.0]}, "campaign.families.command_time[1]", "12]"),
    ("gap-zero", {"command_gap": [0.0, 1.0]}, "campaign.families.command_gap[0]", "(0,"),
    ("rotation", {"rotation": [-181.0, 0.0]}, "campaign.families.rotation[0]", "[-180, 180]"),
    ("permute", {"permute": 1.5}, "campaign.families.permute", "[0, 1]"),
    ("flaps-zero", {"flaps": [0, 2]}, "campaign.families.flaps[0]", "[1, 100]"),
    ("range-nan", {"scale": [0.5, math.nan]}, "campaign.families.scale[1]", "finite"),
    ("range-string", {"scale": "0.5"}, "campaign.families.scale", "range [low, high]"),
    ("first-negative", {"all_algorithms_first": -1}, "campaign.families.all_algorithms_first", "["),
]


@pytest.mark.parametrize(
    ("changes", "path", "reason"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_rejections_name_the_key(changes: dict[str, Any], path: str, reason: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(with_families(**changes))
    assert info.value.path == path
    assert reason in info.value.reason


@pytest.mark.parametrize(
    "key", ["faulty", "faulty_count", "formation_scale", "formation_rotation", "command_time"]
)
def test_triangle_keys_are_rejected_in_a_family_campaign(key: str) -> None:
    data = families_raw()
    data["campaign"][key] = [1, 1] if key != "faulty" else "any"
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    assert info.value.path == f"campaign.{key}"
    assert "not used with [campaign.families]" in info.value.reason


def test_families_must_be_a_table() -> None:
    data = families_raw()
    data["campaign"]["families"] = ["fast"]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    assert info.value.path == "campaign.families"
