"""Tests for ``campaign.csv`` (orchestrator/campaign_csv.py): one row per draw and algorithm of
both kinds of campaign, the draw flattened, the figures as in ``campaign.json``."""

from __future__ import annotations

import copy
import csv
import io
from typing import Any

from orchestrator.campaign_csv import (
    FAMILY_DRAW_COLUMNS,
    FIGURE_COLUMNS,
    TRIANGLE_DRAW_COLUMNS,
    campaign_csv,
    campaign_rows,
    csv_columns,
    report_labels,
    write_campaign_csv,
)
from tests.orchestrator.campaign_reports import family_report_of, triangle_report


def read(text: str) -> list[dict[str, str]]:
    rows = list(csv.reader(io.StringIO(text)))
    return [dict(zip(rows[0], row, strict=True)) for row in rows[1:]]


def test_labels_are_in_table_order_although_the_json_sorts_them() -> None:
    assert report_labels(triangle_report(2)) == ("algorithm 1", "algorithm 2")
    assert report_labels(family_report_of(2)) == (
        "fault-free",
        "algorithm 1",
        "paper",
        "algorithm 2",
    )


def test_triangle_rows_flatten_the_draw_and_keep_every_figure() -> None:
    report = triangle_report(6)
    text = campaign_csv(report)
    header = text.splitlines()[0].split(",")
    assert tuple(header) == ("index", "algorithm", *TRIANGLE_DRAW_COLUMNS, *FIGURE_COLUMNS)
    rows = read(text)
    assert [(r["index"], r["algorithm"]) for r in rows[:3]] == [
        ("0", "algorithm 1"),
        ("0", "algorithm 2"),
        ("1", "algorithm 1"),
    ]
    assert len(rows) == 2 * 6
    for row in rows:
        run = report["runs"][int(row["index"])]
        draw, figures = run["draw"], run[row["algorithm"]]
        for key in ("seed", "delay_steps", "fast_loss", "formation_scale", "command_time"):
            assert row[key] == str(draw[key]), key
        assert row["formation_rotation_deg"] == str(draw["formation_rotation_deg"])
        (fault,) = draw["faults"]  # the shipped file fails one vehicle per run
        assert row["fault_events"] == "1" and row["faulty_vehicles"] == str(fault["vehicle"])
        assert row["first_fault_at"] == str(fault["at"])
        assert row["faults"] == f"{fault['vehicle']} fail fast at {fault['at']}"
        for key in FIGURE_COLUMNS:
            value = figures.get(key)
            assert row[key] == ("" if value is None else str(value)), key
    failed = [r for r in rows if r["error"]]
    assert [(r["index"], r["algorithm"]) for r in failed] == [("1", "algorithm 1")]
    assert failed[0]["collision_free"] == "False" and failed[0]["min_distance_linked"] == ""


def test_family_rows_are_one_per_draw_and_label_flown() -> None:
    report = family_report_of(10, first=4)
    rows = read(campaign_csv(report))
    assert tuple(rows[0]) == ("index", "algorithm", *FAMILY_DRAW_COLUMNS, *FIGURE_COLUMNS)
    assert len(rows) == 4 * 4 + 6 * 2
    assert [(r["index"], r["algorithm"]) for r in rows[:5]] == [
        ("0", "fault-free"),
        ("0", "algorithm 1"),
        ("0", "paper"),
        ("0", "algorithm 2"),
        ("1", "fault-free"),
    ]
    for row in rows:
        run = report["runs"][int(row["index"])]
        draw = run["draw"]
        assert row["family"] == run["family"]
        for key in ("vehicles", "topology", "spacing", "margin", "delay_steps", "slow_loss"):
            assert row[key] == str(draw[key]), key
        assert row["links"] == str(len(draw["edges"]))
        commands = draw["commands"]
        assert row["commands"] == str(len(commands))
        assert row["min_scale"] == str(min(c["scale"] for c in commands))
        assert row["max_abs_rotation_deg"] == str(max(abs(c["rotation_deg"]) for c in commands))
        assert row["swaps"] == str(sum(c["swap"] is not None for c in commands))
        assert row["fault_events"] == str(len(draw["faults"]))
        value = run[row["algorithm"]].get("min_distance_linked")
        assert row["min_distance_linked"] == ("" if value is None else str(value))
    failed = [r for r in rows if r["error"]]
    assert [(r["index"], r["algorithm"]) for r in failed] == [("1", "paper")]
    assert failed[0]["min_distance_linked"] == "" and failed[0]["collision_free"] == "False"
    assert {r["collision_free"] for r in rows if r["algorithm"] == "algorithm 1"} == {
        "True",
        "False",
    }


def test_a_family_fault_script_is_one_cell_in_time_order() -> None:
    report: dict[str, Any] = copy.deepcopy(family_report_of(2))
    draw = report["runs"][0]["draw"]
    draw["faults"] = [
        {"at": 2.5, "vehicle": 3, "action": "restart"},
        {"at": 0.75, "vehicle": 3, "action": "kill"},
        {"at": 1.0, "vehicle": 1, "action": "fail", "channel": "slow"},
    ]
    draw["commands"] = []
    row = campaign_rows(report)[0]
    assert row["faults"] == "3 kill at 0.75; 1 fail slow at 1.0; 3 restart at 2.5"
    assert (row["fault_events"], row["faulty_vehicles"], row["first_fault_at"]) == (3, "1 3", 0.75)
    assert row["commands"] == 0 and row["first_command_at"] is None and row["max_scale"] is None
    draw["faults"] = []
    row = campaign_rows(report)[0]
    assert (row["fault_events"], row["faulty_vehicles"], row["first_fault_at"]) == (0, "", None)
    assert row["faults"] == ""


def test_written_file_is_the_text(tmp_path: Any) -> None:
    report = triangle_report(3)
    path = write_campaign_csv(tmp_path / "out", report)
    assert path.name == "campaign.csv"
    assert path.read_text(encoding="utf-8") == campaign_csv(report)
    assert csv_columns(report)[0:2] == ("index", "algorithm")
