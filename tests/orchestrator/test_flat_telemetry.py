"""Tests for the flat telemetry columns and telemetry.csv (orchestrator/flat_telemetry.py)."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import pytest

from agents.scenario import load_scenario
from orchestrator.flat_telemetry import TELEMETRY_CSV, flat_columns, flat_row
from orchestrator.results import TELEMETRY_FILE, write_run
from orchestrator.sim import RunRecord, run_sim

ROOT = Path(__file__).resolve().parents[2]
IDS = (1, 2, 3)

ROW = {
    "t": 1.2,
    "vehicle": 2,
    "step": 12,
    "state": [10.5, -0.25, 1.0, 0.5],
    "applied": [0.75, -3.0],
    "mode": "faulty",
    "problem": "P3",
    "faulty_neighbours": [1, 3],
    "lost_neighbours": [3],
    "info_age": {"1": 0, "3": 5},
    "solve_ms": 4.5,
    "qp_status": "solved",
    "fast_ok": False,
    "slow_ok": True,
    "deadline_misses": 1,
    "qp_failures": 0,
    "step_late_ms": 0.25,
}


def test_a_row_becomes_one_column_per_scalar() -> None:
    flat = flat_row(ROW, {"sent": 13, "received": 20, "rejected": 1}, IDS)
    assert tuple(flat) == flat_columns(IDS)
    assert (flat["px"], flat["py"], flat["vx"], flat["vy"]) == (10.5, -0.25, 1.0, 0.5)
    assert (flat["ux"], flat["uy"]) == (0.75, -3.0)
    assert (flat["t"], flat["step"], flat["vehicle"]) == (1.2, 12, 2)
    assert (flat["mode"], flat["problem"], flat["fast_ok"]) == ("faulty", "P3", False)
    assert (flat["plans_sent"], flat["plans_received"], flat["plans_rejected"]) == (13, 20, 1)
    assert flat["lost_packets"] is None  # a counter the row does not carry
    assert (flat["info_age_1"], flat["info_age_3"]) == (0, 5)
    assert (flat["faulty_1"], flat["faulty_3"], flat["lost_1"], flat["lost_3"]) == (
        True,
        True,
        False,
        True,
    )
    # the vehicle itself is no neighbour of its own
    assert flat["info_age_2"] is None and flat["faulty_2"] is None and flat["lost_2"] is None


def test_columns_follow_the_fleet() -> None:
    columns = flat_columns((4, 9))
    assert columns[:11] == (
        "t", "step", "vehicle", "px", "py", "vx", "vy", "ux", "uy", "mode", "problem",
    )  # fmt: skip
    assert columns[-6:] == ("info_age_4", "faulty_4", "lost_4", "info_age_9", "faulty_9", "lost_9")
    assert len(set(columns)) == len(columns)


@pytest.fixture(scope="module")
def record() -> RunRecord:
    """The paper triangle cut to 2 s: its fault at 1 s included."""
    s = load_scenario(ROOT / "scenarios" / "paper_triangle.toml")
    return run_sim(dataclasses.replace(s, timing=dataclasses.replace(s.timing, duration=2.0)))


def test_the_csv_holds_the_rows_of_telemetry_jsonl(record: RunRecord, tmp_path: Path) -> None:
    write_run(record, tmp_path)
    rows = [json.loads(line) for line in (tmp_path / TELEMETRY_FILE).read_text().splitlines()]
    with (tmp_path / TELEMETRY_CSV).open(newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames or ()) == flat_columns(record.ids)
        table = list(reader)
    assert len(table) == len(rows) == len(record.telemetry)
    for row, line, msg in zip(rows, table, record.telemetry, strict=True):
        assert (int(line["step"]), int(line["vehicle"])) == (row["step"], row["vehicle"])
        state = [float(line[c]) for c in ("px", "py", "vx", "vy")]
        assert state == row["state"]
        assert [float(line["ux"]), float(line["uy"])] == row["applied"]
        assert (line["mode"], line["problem"]) == (row["mode"], row["problem"])
        assert line["fast_ok"] == ("1" if row["fast_ok"] else "0")
        assert int(line["plans_sent"]) == msg.counters["sent"]
        for j in record.ids:
            if j == row["vehicle"]:
                assert line[f"info_age_{j}"] == line[f"faulty_{j}"] == ""
                continue
            age = row["info_age"].get(str(j))
            assert line[f"info_age_{j}"] == ("" if age is None else str(age))
            assert line[f"faulty_{j}"] == ("1" if j in row["faulty_neighbours"] else "0")
