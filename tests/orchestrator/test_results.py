"""Tests for the result files of a run (orchestrator/results.py)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from orchestrator.results import summarize, write_run
from orchestrator.scenario import Scenario, load_scenario
from orchestrator.sim import RunRecord, run_sim

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml"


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
    assert isinstance(s["formation_error_rms"], float) and s["formation_error_rms"] >= 0
    assert isinstance(s["formation_error_final"], float) and s["formation_error_final"] >= 0
    assert isinstance(s["detections"], list) and s["detections"]
    for d in s["detections"]:
        assert set(d) == {"vehicle", "suspect", "injected_at", "detected_at", "latency_s"}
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
    for value in (s["min_distance"], s["formation_error_rms"], s["formation_error_final"]):
        assert round(value, 6) == value


def test_live_summary_carries_the_wall_clock_figures(record: RunRecord) -> None:
    s = summarize(dataclasses.replace(record, mode="live"))
    assert s["mode"] == "live"
    assert set(s["solve_ms"]) == {"p50", "p99", "max"}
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
