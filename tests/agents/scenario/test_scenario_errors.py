"""Every error of a scenario file at once (agents/scenario/loader.py): independent tables and
keys are all reported, each naming its dotted key, one per line under a count; a check against a
table that is itself invalid is skipped (its own errors say what to fix)."""

from __future__ import annotations

import pickle
import tomllib
from pathlib import Path
from typing import Any

import pytest

from agents.scenario import ScenarioError, load_scenario, parse_scenario
from agents.scenario.loader import MAX_ERRORS_SHOWN

PAPER = Path(__file__).resolve().parents[3] / "scenarios" / "paper_triangle.toml"


def paper() -> dict[str, Any]:
    return tomllib.loads(PAPER.read_text(encoding="utf-8"))


def errors_of(data: dict[str, Any]) -> list[tuple[str, str]]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "x.toml")
    return list(info.value.errors)


def test_three_independent_errors_are_reported_together(tmp_path: Path) -> None:
    text = PAPER.read_text(encoding="utf-8")
    text = text.replace("dt = 0.1", "dt = -0.1")  # [timing]
    text = text.replace("[safety]", "[saftey]")  # a misspelt table
    text = text.replace("between = [1, 2]", "between = [1, 7]")  # [[links]]
    path = tmp_path / "three.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).splitlines() == [
        f"3 errors in {path}:",
        "  saftey: unknown key, did you mean 'safety'? (expected one of: algorithm, campaign,"
        " channels, description, faults, formations, links, name, reconfiguration, safety, seed,"
        " target, timing, vehicle, vehicles, weights)",
        "  timing.dt: must be in [0.001, 10] (got -0.1)",
        "  links[0].between: vehicle 7 is not defined",
    ]
    assert (info.value.path, info.value.reason) == info.value.errors[0]


def test_independent_keys_of_one_table_are_all_reported() -> None:
    data = paper()
    data["vehicle"] = {"damping": -1.0, "u_max": "3", "v_mx": 6.0}
    assert [path for path, _ in errors_of(data)] == [
        "vehicle.v_mx",  # "did you mean 'v_max'?": not also reported missing
        "vehicle.damping",
        "vehicle.u_max",
    ]


def test_independent_entries_are_all_reported() -> None:
    data = paper()
    data["vehicles"][0]["position"] = [0.0]
    data["vehicles"][2]["velocity"] = [1.0, 99.0]
    data["formations"][1]["slots"]["3"] = "here"
    data["faults"][0]["channel"] = "medium"
    assert [path for path, _ in errors_of(data)] == [
        "vehicles[0].position",
        "vehicles[2].velocity[1]",
        "formations[1].slots.3",
        "faults[0].channel",
    ]


def test_a_check_against_an_invalid_table_is_skipped() -> None:
    """With [timing] invalid, t_c >= dt, the run's size and the fault times are not checked;
    with a vehicle id invalid, nothing that names vehicles is (links, slots, faults)."""
    data = paper()
    data["timing"]["dt"] = "0.1"
    data["channels"]["t_c"] = 0.01  # below dt = 0.1, but dt is unknown
    data["faults"][0]["at"] = 1e5  # beyond the duration, unknown too
    assert errors_of(data) == [("timing.dt", "must be a number (got str '0.1')")]
    data = paper()
    data["vehicles"][1]["id"] = 1.5
    data["links"][0]["between"] = [1, 9]  # vehicle 9 is not known to be undefined
    assert errors_of(data) == [("vehicles[1].id", "must be an integer (got float 1.5)")]


def test_an_invalid_link_drops_the_degree_and_spacing_checks() -> None:
    data = paper()
    data["links"][0]["between"] = [1, 1]
    data["formations"][1]["slots"]["2"] = [2.5, 3.0]  # 0.84 m from vehicle 1: links unknown
    assert errors_of(data) == [
        ("links[0].between", "a vehicle cannot be linked to itself (got [1, 1])")
    ]


def test_every_formation_too_close_is_named() -> None:
    data = paper()
    for formation in data["formations"]:
        formation["slots"]["2"] = [1.0, 0.0]
    assert [path for path, _ in errors_of(data)] == ["formations[0].slots", "formations[1].slots"]


def test_a_long_list_is_cut_in_the_message_but_kept_whole() -> None:
    data = paper()
    data["faults"] = [{"at": -1.0, "vehicle": 2, "channel": "fast", "action": "fail"}] * 60
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "x.toml")
    assert len(info.value.errors) == 60
    lines = str(info.value).splitlines()
    assert lines[0] == "60 errors in x.toml:"
    assert len(lines) == 1 + MAX_ERRORS_SHOWN + 1
    assert lines[-1] == f"  ... and {60 - MAX_ERRORS_SHOWN} more"


def test_a_scenario_error_of_several_errors_pickles() -> None:
    error = ScenarioError("a.toml", "timing.dt", "must be > 0", ("safety.d_min", "must be > 0"))
    again = pickle.loads(pickle.dumps(error))
    assert again.errors == error.errors
    assert (again.source, again.path, again.reason) == ("a.toml", "timing.dt", "must be > 0")
    assert str(again) == str(error)
