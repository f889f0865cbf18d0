"""The short family campaign (bench/short_campaign.py): the TOML file the command-line tests fly
is the scenario the cluster benchmark flies, and it is the shipped campaign shortened."""

from __future__ import annotations

from pathlib import Path

from agents.scenario import load_scenario
from bench.short_campaign import (
    FAMILIES_TOML,
    SHORT_DURATION,
    SHORT_FAMILIES,
    short_families_toml,
    short_family_scenario,
)


def test_the_short_campaign_file_is_the_short_scenario(tmp_path: Path) -> None:
    written = load_scenario(short_families_toml(tmp_path / "short.toml"))
    scenario = short_family_scenario()
    assert written.to_dict() == scenario.to_dict()
    shipped = load_scenario(FAMILIES_TOML)
    assert shipped.timing.duration > SHORT_DURATION == scenario.timing.duration
    families = scenario.to_dict()["campaign"]["families"]
    assert families["vehicles"] == SHORT_FAMILIES["vehicles"]
    assert shipped.to_dict()["campaign"]["families"]["vehicles"] != SHORT_FAMILIES["vehicles"]
