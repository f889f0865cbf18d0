"""Writing scenarios back to TOML (tomli-w) round-trips through the loader: every shipped file,
random family draws (whole random fleets, formations and fault scripts, process faults
included) and arbitrary text in the free-text fields."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.scenario import Scenario, load_scenario
from orchestrator.families import draw_family, family_scenario
from orchestrator.scenario_toml import dumps, to_toml, write_scenario

SCENARIOS = sorted((Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml"))
FAMILIES = Path(__file__).resolve().parents[2] / "scenarios" / "campaign_families.toml"


def round_trip(scenario: Scenario, folder: Path) -> Scenario:
    return load_scenario(write_scenario(scenario, folder / "out.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_round_trips(path: Path, tmp_path: Path) -> None:
    sc = load_scenario(path)
    assert round_trip(sc, tmp_path) == sc


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32), index=st.integers(0, 10**6))
def test_random_family_scenarios_round_trip(
    tmp_path_factory: pytest.TempPathFactory, seed: int, index: int
) -> None:
    base = load_scenario(FAMILIES)
    sc = family_scenario(base, draw_family(base, seed, index))
    assert round_trip(sc, tmp_path_factory.mktemp("family")) == sc


@settings(max_examples=60, deadline=None)
@given(description=st.text(max_size=40), seed=st.integers(0, 2**63 - 1))
def test_any_description_and_seed_round_trip(
    tmp_path_factory: pytest.TempPathFactory, description: str, seed: int
) -> None:
    sc = dataclasses.replace(load_scenario(SCENARIOS[0]), description=description, seed=seed)
    assert round_trip(sc, tmp_path_factory.mktemp("text")) == sc


def test_the_text_is_the_dict_of_the_scenario() -> None:
    sc = load_scenario(SCENARIOS[0])
    assert tomllib.loads(to_toml(sc)) == sc.to_dict()


def test_strings_are_escaped_and_non_finite_numbers_refused() -> None:
    assert 'name = "a \\"quoted\\" name"' in dumps({"name": 'a "quoted" name'})
    with pytest.raises(ValueError, match="non-finite"):
        dumps({"x": float("nan")})
    with pytest.raises(ValueError, match="non-finite"):
        dumps({"formations": [{"at": 0.0, "slots": {"1": [float("inf"), 0.0]}}]})
