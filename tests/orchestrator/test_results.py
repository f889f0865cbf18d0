"""Tests for the result files of a run (orchestrator/results.py)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from agents.scenario import Scenario, load_scenario
from orchestrator.metrics import distance_stats, linked_distance_stats, pair_key
from orchestrator.results import summarize, write_run
from orchestrator.sim import RunRecord, run_sim

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PAPER = SCENARIOS / "paper_triangle.toml"
HEXAGON = SCENARIOS / "hexagon_recovery.toml"


def tiny() -> Scenario:
    """The paper triangle cut to 3 s: the fault at 1 s and the reform command at 2 s stay."""
    s = load_scenario(PAPER)
    return dataclasses.replace(s, timing=dataclasses.replace(s.timing, duration=3.0))


@pytest.fixture(scope="module")
def record() -> RunRecord:
    return run_sim(tiny())


def test_summary_keys_and_types(record: RunRecord) -> None:
    s = summarize(record)
    assert s["scenario"] == "paper_triangle"
    assert s["mode"] == "sim"
    assert s["algorithm"] == "reconfigurable"
    assert s["faults"] is True
    assert s["seed"] == 1
    assert s["dt"] == pytest.approx(0.1)
    assert s["steps"] == 30
    assert s["d_min"] == 4.0
    assert isinstance(s["min_distance"], float)
    assert set(s["min_distance_pairs"]) == {"1-2", "1-3", "2-3"}
    assert s["min_distance"] == min(s["min_distance_pairs"].values())
    assert all(isinstance(v, float) for v in s["min_distance_pairs"].values())
    assert isinstance(s["steps_below_d_min"], int)
    # the triangle is fully linked: the linked figures are the overall ones, no unlinked pair
    assert s["min_distance_linked"] == s["min_distance"]
    assert s["steps_below_d_min_linked"] == s["steps_below_d_min"]
    assert s["min_distance_unlinked"] is None
    assert isinstance(s["formation_error_rms"], float) and s["formation_error_rms"] >= 0
    assert isinstance(s["formation_error_final"], float) and s["formation_error_final"] >= 0
    assert isinstance(s["detections"], list) and s["detections"]
    for d in s["detections"]:
        assert set(d) == {
            "vehicle", "suspect", "injected_at", "detected_at", "latency_s", "restored_at", "expected"
        }  # fmt: skip
        assert d["suspect"] == 2 and d["injected_at"] == 1.0
    assert {d["vehicle"] for d in s["detections"]} == {1, 2, 3}
    # Wall-clock figures are kept out of the sim summary.
    assert s["solve_ms"] == {"p50": None, "p99": None, "max": None, "note": s["solve_ms"]["note"]}
    assert "timing.json" in s["solve_ms"]["note"]
    assert s["deadline_misses"] == 0
    assert isinstance(s["qp_failures"], int)
    assert isinstance(s["fallback_steps"], int)
    msgs = s["messages"]
    assert set(msgs) == {"sent", "received", "rejected", "rejected_by_reason"}
    assert all(isinstance(msgs[k], int) for k in ("sent", "received", "rejected"))
    assert msgs["sent"] > 0 and msgs["received"] > 0
    assert isinstance(msgs["rejected_by_reason"], dict)
    json.dumps(s, allow_nan=False)


def test_floats_are_rounded(record: RunRecord) -> None:
    s = summarize(record)
    for key in ("min_distance", "min_distance_linked", "formation_error_rms"):
        assert round(s[key], 6) == s[key]
    assert round(s["formation_error_final"], 6) == s["formation_error_final"]


# ---- linked and unlinked distances --------------------------------------------------------------


def test_linked_distance_stats_by_hand() -> None:
    # three vehicles on the x axis, linked 1-2 and 3-2 (1-3 unlinked), d_min = 4 m
    x = np.array([[0.0, 5.0, 10.0], [0.0, 3.0, 6.0], [0.0, 6.0, 2.0]])  # (T, N) m
    positions = np.stack([x, np.zeros_like(x)], axis=-1)
    stats = linked_distance_stats((1, 2, 3), positions, 4.0, [(1, 2), (3, 2)])
    assert stats.min_distance_linked == 3.0  # step 1, both links
    assert stats.steps_below_d_min_linked == 1  # step 2's 2-3 at exactly 4 m is not below
    assert stats.min_distance_unlinked == 2.0  # step 2's 1-3
    overall = distance_stats((1, 2, 3), positions, 4.0)
    assert overall.min_distance == 2.0 and overall.steps_below_d_min == 2


def test_linked_distance_stats_ids_order_and_all_linked() -> None:
    positions = np.array([[[0.0, 0.0], [0.0, 7.0], [5.0, 0.0]]])  # ids 3, 1, 2
    stats = linked_distance_stats((3, 1, 2), positions, 4.0, [(1, 2), (2, 3), (3, 1)])
    assert stats.min_distance_linked == 5.0  # 3-2
    assert stats.steps_below_d_min_linked == 0
    assert stats.min_distance_unlinked is None
    only = linked_distance_stats((3, 1, 2), positions, 4.0, [(1, 2)])
    assert only.min_distance_linked == pytest.approx(math.hypot(5.0, 7.0))
    assert only.min_distance_unlinked == 5.0


def test_linked_distance_stats_without_links() -> None:
    positions = np.zeros((2, 2, 2))
    stats = linked_distance_stats((1, 2), positions, 4.0, [])
    assert stats.min_distance_linked == math.inf
    assert stats.steps_below_d_min_linked == 0
    assert stats.min_distance_unlinked == 0.0


@pytest.mark.parametrize("link", [(1, 9), (2, 2)])
def test_linked_distance_stats_rejects_a_bad_link(link: tuple[int, int]) -> None:
    with pytest.raises(ValueError, match="is not a pair"):
        linked_distance_stats((1, 2, 3), np.zeros((1, 3, 2)), 4.0, [(1, 2), link])


@st.composite
def fleets(draw: st.DrawFn) -> tuple[list[int], np.ndarray, list[tuple[int, int]]]:
    """1-5 vehicles with random ids, 1-6 steps of random positions (m), random links."""
    ids = draw(st.lists(st.integers(1, 99), min_size=1, max_size=5, unique=True))
    steps = draw(st.integers(1, 6))
    positions = draw(hnp.arrays(np.float64, (steps, len(ids), 2), elements=st.floats(-20.0, 20.0)))
    pairs = [(a, b) for n, a in enumerate(ids) for b in ids[n + 1 :]]
    links = draw(st.lists(st.sampled_from(pairs), unique=True)) if pairs else []
    return ids, positions, [(b, a) if (a + b) % 2 else (a, b) for a, b in links]


@given(fleets())
def test_linked_and_unlinked_split_the_overall_figures(
    fleet: tuple[list[int], np.ndarray, list[tuple[int, int]]],
) -> None:
    ids, positions, links = fleet
    d_min = 4.0
    overall = distance_stats(ids, positions, d_min)
    split = linked_distance_stats(ids, positions, d_min, links)
    keys = {pair_key(i, j) for i, j in links}
    linked = [v for k, v in overall.min_distance_pairs.items() if k in keys]
    unlinked = [v for k, v in overall.min_distance_pairs.items() if k not in keys]
    assert split.min_distance_linked == min(linked, default=math.inf)
    assert split.min_distance_unlinked == min(unlinked, default=None)
    unlinked_min = math.inf if split.min_distance_unlinked is None else split.min_distance_unlinked
    assert overall.min_distance == min(split.min_distance_linked, unlinked_min)
    assert split.steps_below_d_min_linked <= overall.steps_below_d_min
    if not unlinked:
        assert split.steps_below_d_min_linked == overall.steps_below_d_min


def test_summary_splits_linked_and_unlinked_pairs() -> None:
    """The hexagon (ring plus long diagonals) has unlinked pairs: vehicle 3 is moved next to
    vehicle 1 (unlinked) on the second step."""
    sc = load_scenario(HEXAGON)
    start = np.array([sc.vehicle_init(v).position for v in sc.vehicle_ids])
    moved = start.copy()
    moved[2] = start[0] + (1.5, 0.0)
    record = RunRecord(
        sc, "sim", sc.vehicle_ids, np.array([0.0, sc.timing.dt]), np.stack([start, moved])
    )
    s = summarize(record)
    pairs = s["min_distance_pairs"]
    edges = {pair_key(i, j) for i, j in sc.edges}
    assert s["min_distance_linked"] == min(v for k, v in pairs.items() if k in edges)
    assert s["min_distance_unlinked"] == min(v for k, v in pairs.items() if k not in edges)
    assert s["min_distance_unlinked"] == 1.5
    assert s["min_distance"] == 1.5
    assert s["min_distance_linked"] > sc.safety.d_min
    assert s["steps_below_d_min"] == 1 and s["steps_below_d_min_linked"] == 0
    json.dumps(s, allow_nan=False)


def test_live_summary_carries_the_wall_clock_figures(record: RunRecord) -> None:
    s = summarize(dataclasses.replace(record, mode="live"))
    assert s["mode"] == "live"
    assert set(s["solve_ms"]) == {"p50", "p99", "max"}
    assert s["min_distance_linked"] == summarize(record)["min_distance_linked"]
    assert "steps_below_d_min_linked" in s and "min_distance_unlinked" in s
    assert 0 < s["solve_ms"]["p50"] <= s["solve_ms"]["p99"] <= s["solve_ms"]["max"]
    assert isinstance(s["deadline_misses"], int)


def test_no_faults_summary(tmp_path: Path) -> None:
    s = write_run(run_sim(tiny().without_faults()), tmp_path)
    assert s["faults"] is False
    assert s["detections"] == []


def test_same_scenario_and_seed_give_identical_summary(tmp_path: Path, record: RunRecord) -> None:
    write_run(record, tmp_path / "a")
    write_run(run_sim(tiny()), tmp_path / "b")
    a = (tmp_path / "a" / "summary.json").read_bytes()
    b = (tmp_path / "b" / "summary.json").read_bytes()
    assert a == b
    assert a.endswith(b"}\n")
    text = a.decode()
    assert list(json.loads(text)) == sorted(json.loads(text))
    assert '\n  "algorithm"' in text  # indent 2


def test_run_files(tmp_path: Path, record: RunRecord) -> None:
    summary = write_run(record, tmp_path / "run")
    out = tmp_path / "run"
    assert json.loads((out / "summary.json").read_text()) == summary
    timing = json.loads((out / "timing.json").read_text())
    assert set(timing["solve_ms"]) == {"p50", "p99", "max"}
    assert timing["solve_ms"]["max"] > 0
    assert timing["wall_s"] > 0 and timing["vehicle_steps"] == 90
    assert timing["vehicle_steps_per_s"] > 0

    lines = (out / "telemetry.jsonl").read_text().splitlines()
    assert len(lines) == summary["steps"] * len(record.ids)
    rows = [json.loads(line) for line in lines]
    expected = {
        "t",
        "vehicle",
        "step",
        "state",
        "applied",
        "mode",
        "problem",
        "faulty_neighbours",
        "lost_neighbours",
        "info_age",
        "solve_ms",
        "qp_status",
        "fast_ok",
        "deadline_misses",
        "qp_failures",
    }
    for row in rows:
        assert expected <= set(row)
        assert len(row["state"]) == 4 and len(row["applied"]) == 2
        assert row["problem"] in {"P1", "P3", "fallback", "failsafe"}
    first = rows[0]
    assert first["vehicle"] == 1 and first["step"] == 0 and first["t"] == 0.0
    assert first["state"] == [0.0, 0.0, 1.0, 0.0]
    # Vehicle 2's fast channel fails at 1 s: later rows show it.
    late = [r for r in rows if r["t"] >= 1.5]
    assert any(r["vehicle"] == 2 and not r["fast_ok"] for r in late)
    assert any(r["vehicle"] == 1 and 2 in r["faulty_neighbours"] for r in late)
    assert all(isinstance(k, str) for r in rows for k in r["info_age"])
