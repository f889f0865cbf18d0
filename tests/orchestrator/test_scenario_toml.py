"""Writing scenarios back to TOML round-trips through the loader."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.scenario import load_scenario
from orchestrator.scenario_toml import dumps, write_scenario

SCENARIOS = sorted((Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_round_trips(path: Path, tmp_path: Path) -> None:
    sc = load_scenario(path)
    assert load_scenario(write_scenario(sc, tmp_path / "out.toml")) == sc


def test_strings_are_escaped_and_non_finite_numbers_refused() -> None:
    assert 'name = "a \\"quoted\\" name"' in dumps({"name": 'a "quoted" name'})
    with pytest.raises(ValueError, match="non-finite"):
        dumps({"x": float("nan")})
