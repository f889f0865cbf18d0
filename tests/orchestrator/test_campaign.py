"""Tests for the Monte Carlo safety campaign (orchestrator/campaign.py) and its [campaign] table."""

from __future__ import annotations

import copy
import csv
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.scenario import (
    SPACING_TOL,
    Algorithm,
    Campaign,
    Channel,
    FaultAction,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
)
from agents.scenario.family_spec import FAMILIES
from bench.short_campaign import short_families_raw
from orchestrator.campaign import (
    CAMPAIGN_FILE,
    count_false_alarms,
    draw_run,
    draw_scenario,
    run_family_draw,
    run_index,
)
from orchestrator.campaign_csv import CSV_FILE
from orchestrator.cli import COMMANDS, main
from orchestrator.families import draw_family

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
CAMPAIGN_TOML = SCENARIOS / "campaign_triangle.toml"


@pytest.fixture(scope="module")
def raw() -> dict[str, Any]:
    return tomllib.loads(CAMPAIGN_TOML.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load_scenario(CAMPAIGN_TOML)


def with_campaign(raw: dict[str, Any], **changes: Any) -> dict[str, Any]:
    """``raw`` with keys of its [campaign] table replaced (``None`` deletes a key)."""
    data = copy.deepcopy(raw)
    table = data["campaign"]
    for key, value in changes.items():
        if value is None:
            table.pop(key, None)
        else:
            table[key] = value
    return data


# ---- schema -----------------------------------------------------------------------------------


def test_the_shipped_campaign_parses_with_its_ranges(scenario: Scenario) -> None:
    c = scenario.campaign
    assert c is not None
    assert c.fault_time == (0.5, 2.0)
    assert c.faulty == (1, 2, 3)  # "any"
    assert c.faulty_count == (1, 1)
    assert c.delay_steps == (1, 10)
    assert c.fast_loss == (0.0, 0.05)
    assert c.slow_loss is None
    assert c.formation_scale == (0.4, 0.7)
    assert c.formation_rotation == (-30.0, 30.0)
    assert c.command_time == (1.5, 3.0)


def test_campaign_round_trips_through_to_dict(scenario: Scenario) -> None:
    again = parse_scenario(json.loads(json.dumps(scenario.to_dict())))
    assert again == scenario
    assert again.campaign == scenario.campaign


def test_a_scenario_without_campaign_has_none_and_no_key() -> None:
    sc = load_scenario(SCENARIOS / "paper_triangle.toml")
    assert sc.campaign is None
    assert "campaign" not in sc.to_dict()


def test_minimal_campaign_defaults(raw: dict[str, Any]) -> None:
    data = copy.deepcopy(raw)
    data["campaign"] = {"fault_time": [1, 1.5]}
    c = parse_scenario(data).campaign
    assert c == Campaign(fault_time=(1.0, 1.5), faulty=(1, 2, 3))
    assert c.delay_steps is None and c.command_time is None and c.faulty_count == (1, 1)


def test_faulty_may_list_vehicles(raw: dict[str, Any]) -> None:
    c = parse_scenario(with_campaign(raw, faulty=[3, 1], faulty_count=[0, 2])).campaign
    assert c is not None
    assert c.faulty == (1, 3)
    assert c.faulty_count == (0, 2)


def test_scale_at_exactly_d_min_is_accepted(raw: dict[str, Any]) -> None:
    # the 10 m triangle (as written, 9.99999997 m) at 0.4 is the 4 m d_min within the tolerance
    c = parse_scenario(with_campaign(raw, formation_scale=[0.4, 0.4])).campaign
    assert c is not None and c.formation_scale == (0.4, 0.4)


REJECTIONS: list[tuple[str, dict[str, Any], str, str]] = [
    ("missing-fault-time", {"fault_time": None}, "campaign.fault_time", "missing required key"),
    (
        "unknown-key",
        {"delay": [1, 2]},
        "campaign.delay",
        "unknown key, did you mean 'delay_steps'? (expected one of:",
    ),
    ("range-not-pair", {"fault_time": [1.0]}, "campaign.fault_time", "must be a range [low, high]"),
    ("range-string", {"fault_time": "1"}, "campaign.fault_time", "must be a range [low, high]"),
    ("range-reversed", {"fault_time": [2.0, 1.0]}, "campaign.fault_time", "low must be <= high"),
    (
        "fault-after-end",
        {"fault_time": [1.0, 13.0]},
        "campaign.fault_time[1]",
        "must be in [0, 12]",
    ),
    ("fault-negative", {"fault_time": [-1.0, 1.0]}, "campaign.fault_time[0]", "must be in [0, 12]"),
    ("fault-nan", {"fault_time": [0.5, math.nan]}, "campaign.fault_time[1]", "must be finite"),
    ("fault-bool", {"fault_time": [True, 1.0]}, "campaign.fault_time[0]", "must be a number"),
    ("delay-zero", {"delay_steps": [0, 5]}, "campaign.delay_steps[0]", "must be >= 1"),
    ("delay-float", {"delay_steps": [1.0, 5]}, "campaign.delay_steps[0]", "must be an integer"),
    (
        "delay-beyond-max-age",
        {"delay_steps": [1, 11]},
        "campaign.delay_steps[1]",
        "must be <= reconfiguration.max_age = 10",
    ),
    ("delay-reversed", {"delay_steps": [5, 2]}, "campaign.delay_steps", "low must be <= high"),
    ("loss-one", {"fast_loss": [0.0, 1.0]}, "campaign.fast_loss[1]", "must be in [0, 1)"),
    ("slow-loss-negative", {"slow_loss": [-0.1, 0.0]}, "campaign.slow_loss[0]", "in [0, 1)"),
    ("scale-zero", {"formation_scale": [0.0, 0.5]}, "campaign.formation_scale[0]", "must be > 0"),
    (
        "scale-below-d-min",
        {"formation_scale": [0.3, 0.7]},
        "campaign.formation_scale[0]",
        "closer than safety.d_min = 4 m",
    ),
    (
        "rotation-too-large",
        {"formation_rotation": [-200.0, 0.0]},
        "campaign.formation_rotation[0]",
        "must be in [-180, 180]",
    ),
    ("command-at-zero", {"command_time": [0.0, 3.0]}, "campaign.command_time[0]", "in (0, 12]"),
    (
        "manoeuvre-without-command-time",
        {"command_time": None},
        "campaign.command_time",
        "missing: formation_scale and formation_rotation need a command time",
    ),
    (
        "command-time-without-manoeuvre",
        {"formation_scale": None, "formation_rotation": None},
        "campaign.command_time",
        "needs formation_scale and/or formation_rotation",
    ),
    ("faulty-word", {"faulty": "some"}, "campaign.faulty", 'must be "any" or a list'),
    ("faulty-empty", {"faulty": []}, "campaign.faulty", 'must be "any" or a non-empty list'),
    ("faulty-unknown", {"faulty": [1, 9]}, "campaign.faulty[1]", "vehicle 9 is not defined"),
    ("faulty-duplicate", {"faulty": [2, 2]}, "campaign.faulty[1]", "duplicate vehicle id 2"),
    ("faulty-not-int", {"faulty": [1.5]}, "campaign.faulty[0]", "must be an integer"),
    ("count-too-many", {"faulty_count": [1, 4]}, "campaign.faulty_count[1]", "must be in [0, 3]"),
    (
        "count-vs-list",
        {"faulty": [1, 2], "faulty_count": [1, 3]},
        "campaign.faulty_count[1]",
        "must be in [0, 2]",
    ),
]


@pytest.mark.parametrize(
    ("changes", "path", "reason"),
    [pytest.param(c, p, r, id=name) for name, c, p, r in REJECTIONS],
)
def test_campaign_rejections(
    raw: dict[str, Any], changes: dict[str, Any], path: str, reason: str
) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(with_campaign(raw, **changes))
    assert info.value.path == path
    assert reason in info.value.reason


def test_campaign_must_be_a_table(raw: dict[str, Any]) -> None:
    data = copy.deepcopy(raw)
    data["campaign"] = 3
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    assert info.value.path == "campaign"
    assert "must be a table" in info.value.reason


# ---- draws ------------------------------------------------------------------------------------


def _inside(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] <= value <= bounds[1]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**63), index=st.integers(0, 10**6))
def test_draws_stay_inside_the_ranges(scenario: Scenario, seed: int, index: int) -> None:
    c = scenario.campaign
    assert c is not None
    draw = draw_run(scenario, seed, index)
    assert draw == draw_run(scenario, seed, index)  # a pure function of (seed, index)
    assert draw.index == index
    vids = [v for v, _ in draw.faults]
    assert c.faulty_count[0] <= len(vids) <= c.faulty_count[1]
    assert len(set(vids)) == len(vids) and set(vids) <= set(c.faulty)
    assert all(_inside(at, c.fault_time) for _, at in draw.faults)
    assert c.delay_steps is not None and c.delay_steps[0] <= draw.delay_steps <= c.delay_steps[1]
    assert c.fast_loss is not None and _inside(draw.fast_loss, c.fast_loss)
    assert draw.slow_loss == scenario.channels.slow_loss  # no range: the scenario's value
    assert draw.formation_scale is not None and c.formation_scale is not None
    assert _inside(draw.formation_scale, c.formation_scale)
    assert draw.formation_rotation is not None and c.formation_rotation is not None
    assert _inside(draw.formation_rotation, c.formation_rotation)
    assert draw.command_time is not None and c.command_time is not None
    assert _inside(draw.command_time, c.command_time)

    # the scenario flown is what was drawn, and a valid one
    run = draw_scenario(scenario, draw)
    assert run.campaign is None
    assert run.seed == draw.seed
    assert run.slow_delay_steps == draw.delay_steps
    assert run.channels.fast_loss == draw.fast_loss
    assert sorted((e.vehicle, e.at) for e in run.faults) == sorted(draw.faults)
    assert all(e.channel is Channel.FAST and e.action is FaultAction.FAIL for e in run.faults)
    assert len(run.formations) == 2
    assert run.formations[0] == scenario.formations[0]
    assert run.formations[1].at == draw.command_time
    slots = [p for _, p in run.formations[1].slots]
    spacing = min(math.dist(a, b) for n, a in enumerate(slots) for b in slots[n + 1 :])
    assert spacing >= scenario.safety.d_min - SPACING_TOL


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32), index=st.integers(0, 1000))
def test_draws_with_several_faulty_vehicles_and_fixed_values(
    raw: dict[str, Any], seed: int, index: int
) -> None:
    sc = parse_scenario(
        with_campaign(
            raw,
            faulty=[1, 3],
            faulty_count=[0, 2],
            delay_steps=[4, 4],
            fast_loss=None,
            formation_scale=None,
            formation_rotation=[90.0, 90.0],
        )
    )
    draw = draw_run(sc, seed, index)
    assert {v for v, _ in draw.faults} <= {1, 3}
    assert draw.delay_steps == 4
    assert draw.fast_loss == sc.channels.fast_loss
    assert draw.formation_scale == 1.0 and draw.formation_rotation == 90.0
    run = draw_scenario(sc, draw)
    before = dict(sc.formations[0].slots)
    after = dict(run.formations[1].slots)
    # a quarter turn keeps every distance
    for i in before:
        for j in before:
            assert math.isclose(
                math.dist(before[i], before[j]), math.dist(after[i], after[j]), abs_tol=1e-9
            )


def test_a_range_that_is_set_does_not_shift_the_other_draws(raw: dict[str, Any]) -> None:
    a = parse_scenario(raw)
    b = parse_scenario(with_campaign(raw, slow_loss=[0.0, 0.1]))
    for index in range(20):
        da, db = draw_run(a, 5, index), draw_run(b, 5, index)
        assert (da.faults, da.delay_steps, da.fast_loss, da.command_time) == (
            db.faults,
            db.delay_steps,
            db.fast_loss,
            db.command_time,
        )


def test_different_seeds_draw_differently(scenario: Scenario) -> None:
    assert [draw_run(scenario, 1, i) for i in range(5)] != [
        draw_run(scenario, 2, i) for i in range(5)
    ]


# ---- false alarms -----------------------------------------------------------------------------


def test_false_alarms_count_unexplained_alarm_episodes(raw: dict[str, Any]) -> None:
    sc = parse_scenario(raw)  # vehicle 2's fast channel fails at 1.0 s (the paper's script)
    f = frozenset
    series = {
        # own fault of 2 after its failure: explained; its V_F then holds everyone: explained
        2: [(0.9, f(), False), (1.2, f({1, 3}), True), (1.3, f({1}), False)],
        # 1 suspects 2 after 2's failure: explained; suspects 3 (fault-free link): one episode
        # lasting two steps, then again after a clean step: a second one
        1: [
            (1.0, f(), False),
            (1.3, f({2}), False),
            (1.4, f({2, 3}), False),
            (1.5, f({2, 3}), False),
            (1.6, f({2}), False),
            (1.7, f({3}), False),
        ],
        # 3 declares its own fault though its channel is fine; and suspects 2 before 2 failed
        3: [(0.5, f({2}), False), (0.6, f(), False), (1.5, f({1, 2}), True)],
    }
    assert count_false_alarms(sc, series) == 2 + 2


# ---- command line -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped campaign on a 4 s run (cheaper; the command still comes before the end)."""
    text = CAMPAIGN_TOML.read_text(encoding="utf-8").replace("duration = 12.0", "duration = 4.0")
    assert "duration = 4.0" in text
    path = tmp_path_factory.mktemp("campaign") / "short.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_campaign_is_a_command() -> None:
    assert "campaign" in COMMANDS


def test_six_run_campaign_is_deterministic_and_prints_the_table(
    short_toml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [str(short_toml), "--runs", "6", "--seed", "3", "--no-pictures", "--jobs", "2"]
    assert main(["campaign", *args, "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    first = (tmp_path / "a" / CAMPAIGN_FILE).read_bytes()

    # in-process (--jobs 1) gives the same file: results depend neither on the workers nor on
    # the order in which their draws arrive
    assert main(["campaign", *args[:-1], "1", "--out", str(tmp_path / "c")]) == 0
    capsys.readouterr()
    assert first == (tmp_path / "c" / CAMPAIGN_FILE).read_bytes()

    report = json.loads(first)
    assert report["run_count"] == 6 and report["seed"] == 3
    assert [r["index"] for r in report["runs"]] == list(range(6))
    sc = load_scenario(short_toml)
    for run in report["runs"]:
        assert run["draw"] == draw_run(sc, 3, run["index"]).to_dict()
        for label in ("algorithm 1", "algorithm 2"):
            m = run[label]
            assert set(m) >= {
                "min_distance",
                "collision_free",
                "formation_error_rms",
                "detection_latency_max",
                "false_alarms",
                "fallback_steps",
                "retreat_steps",
            }
            assert m["collision_free"] == (m["min_distance"] >= sc.safety.d_min)
    summary = report["summary"]
    assert sum(g["runs"] for g in summary["by_delay"]) == 6
    assert summary["all"]["runs"] == 6
    delays = {r["draw"]["delay_steps"] for r in report["runs"]}
    assert [g["delay_steps"] for g in summary["by_delay"]] == sorted(delays)

    # the table: a section per delay and a total, both algorithms' rates and formation errors
    words = " ".join(out.split())  # however the console wraps the table
    for word in ("Alg. 1", "Alg. 2", "collision-free", "form err", "detection", "false alarms"):
        assert word in words
    for group in summary["by_delay"]:
        assert f"delay {group['delay_steps']}" in words
    assert re.search(r"\ball\s*│\s*6 runs\b", out)
    all_row = summary["all"]
    for label in ("algorithm 1", "algorithm 2"):
        assert f"({all_row[label]['collision_free']}/6)" in out
    timing = json.loads((tmp_path / "a" / "campaign_timing.json").read_text())
    assert timing["runs"] == 6 and timing["jobs"] == 2

    # campaign.csv: both algorithms of every run, in the report's order, the same figures
    with (tmp_path / "a" / CSV_FILE).open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert [(int(r["index"]), r["algorithm"]) for r in rows] == [
        (i, label) for i in range(6) for label in ("algorithm 1", "algorithm 2")
    ]
    for row in rows:
        run = report["runs"][int(row["index"])]
        assert int(row["delay_steps"]) == run["draw"]["delay_steps"]
        assert float(row["min_distance"]) == run[row["algorithm"]]["min_distance"]
        assert row["collision_free"] == str(run[row["algorithm"]]["collision_free"])
    assert (tmp_path / "c" / CSV_FILE).read_bytes() == (tmp_path / "a" / CSV_FILE).read_bytes()


def test_replaying_one_run_gives_its_campaign_figures(
    short_toml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(
            [
                "campaign",
                str(short_toml),
                "--runs",
                "3",
                "--seed",
                "8",
                "--jobs",
                "1",
                "--no-pictures",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    report = json.loads((tmp_path / CAMPAIGN_FILE).read_text())
    replay = ["campaign", str(short_toml), "--seed", "8", "--index", "2", "--no-pictures"]
    assert main([*replay, "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    replay = json.loads((tmp_path / "run-2" / "compare.json").read_text())
    for label in ("algorithm 1", "algorithm 2"):
        assert replay["cases"][label]["min_distance"] == report["runs"][2][label]["min_distance"]
    assert json.loads((tmp_path / "run-2" / "draw.json").read_text()) == report["runs"][2]["draw"]


def test_campaign_needs_a_campaign_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        ["campaign", str(SCENARIOS / "paper_triangle.toml"), "--runs", "2", "--out", str(tmp_path)]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "paper_triangle.toml: campaign: missing" in err
    assert not (tmp_path / CAMPAIGN_FILE).exists()


def test_campaign_rejects_zero_runs(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["campaign", str(CAMPAIGN_TOML), "--runs", "0"])
    assert info.value.code == 2
    assert "--runs" in capsys.readouterr().err


def test_the_campaign_benchmark_runs_and_agrees(short_toml: Path) -> None:
    import sys

    root = Path(__file__).resolve().parents[2]
    if str(root) not in sys.path:  # ``bench`` is not an installed package
        sys.path.insert(0, str(root))
    from bench.campaign import campaign_table, run_campaign_bench

    result = run_campaign_bench(2, jobs=2, scenario=load_scenario(short_toml))
    assert result.identical
    assert result.jobs == 2 and len(result.parallel.runs) == 2
    assert campaign_table(result).row_count == 5


# ---- family campaigns: flights ----------------------------------------------------------------

FAMILY_FIGURES = {
    "min_distance_linked",
    "steps_below_d_min_linked",
    "collision_free",
    "qp_failures",
    "fallback_steps",
    "formation_error_rms",
    "formation_error_final",
}


@pytest.mark.parametrize("family", FAMILIES)
def test_each_family_flies_with_every_algorithm_on_the_first_draws(family: str) -> None:
    base = parse_scenario(short_families_raw(weights={family: 1}))
    draw = draw_family(base, 0, 0)
    assert draw.family == family
    result = run_family_draw(base, draw, 1)
    assert result["algorithms"] == ["fault-free", "algorithm 1", "paper", "algorithm 2"]
    assert result["draw"] == draw.to_dict() and result["family"] == family
    for label in result["algorithms"]:
        m = result[label]
        assert "error" not in m, m
        assert set(m) >= FAMILY_FIGURES
        assert m["collision_free"] == (
            m["steps_below_d_min_linked"] == 0 and m["min_distance_linked"] >= 4.0
        )
    assert result["fault-free"]["detection_latency_max"] is None  # flown without the faults
    if family == "fault-free-manoeuvre":
        assert result["algorithm 2"] == result["fault-free"]  # the same run, flown once
    if family == "fast":
        assert result["algorithm 2"]["detections_missed"] == 0
        assert result["algorithm 2"]["detection_latency_max"] is not None


def test_later_draws_fly_fault_free_and_algorithm_2_only() -> None:
    base = parse_scenario(short_families_raw(weights={"slow": 1}, vehicles=[3, 3]))
    result = run_index(base, 0, 3, 2)
    assert result["algorithms"] == ["fault-free", "algorithm 2"]
    assert "algorithm 1" not in result and "paper" not in result


def test_a_run_that_raises_is_an_error_not_collision_free(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from orchestrator.sim import RunRecord, run_sim

    def fragile(sc: Scenario) -> RunRecord:
        if sc.algorithm is Algorithm.PAPER:
            raise RuntimeError("solver exploded")
        return run_sim(sc)

    monkeypatch.setattr("orchestrator.campaign_runs.run_sim", fragile)
    base = parse_scenario(short_families_raw(weights={"two-faulty": 1}, vehicles=[3, 3]))
    result = run_family_draw(base, draw_family(base, 0, 0), 1)
    assert result["paper"] == {"collision_free": False, "error": "RuntimeError: solver exploded"}
    assert "error" not in result["algorithm 1"]
