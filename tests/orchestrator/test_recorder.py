"""Tests of the telemetry recorder (orchestrator/recorder.py): the checks, first row wins, and
rows on disk after every flush (without close)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from bus.codec import encode
from bus.messages import StopMsg, TelemetryMsg, VehicleMode
from orchestrator.inbox import Tally
from orchestrator.recorder import JsonlWriter, TelemetryRecorder

DT = 0.1
STEPS = 50


def row(vid: int, step: int, x: float = 0.0) -> TelemetryMsg:
    return TelemetryMsg(
        sender=vid,
        boot=7,
        step=step,
        t=step * DT,
        state=np.array([x, 0.0, 0.0, 0.0]),
        applied=np.zeros(2),
        mode=VehicleMode.NORMAL,
        faulty_neighbours=(),
        lost_neighbours=(),
        info_age={},
        solve_ms=1.0,
        qp_status="solved",
        fast_ok=True,
        slow_ok=True,
        deadline_misses=0,
        qp_failures=0,
    )


def lines(path: Path) -> list[dict[str, Any]]:
    text = path.read_text()
    assert text == "" or text.endswith("\n")
    return [json.loads(line) for line in text.splitlines()]


def recorder(tmp_path: Path, tally: Tally) -> TelemetryRecorder:
    return TelemetryRecorder(tmp_path / "telemetry.jsonl", (1, 2, 3), STEPS, DT, tally)


def test_checks_and_first_row_wins(tmp_path: Path) -> None:
    tally = Tally()
    rec = recorder(tmp_path, tally)
    now = 2.0  # s: step 20; rows up to 1 s ahead (step 30) are accepted
    assert rec.take(1, encode(row(1, 3, x=1.0)), now) is not None
    assert rec.take(1, encode(row(1, 3, x=99.0)), now) is None  # duplicate: the first stays
    assert rec.take(3, encode(row(1, 4)), now) is None  # vehicle 1's row on vehicle 3's key
    assert rec.take(1, encode(row(1, STEPS)), now) is None  # beyond the scenario
    assert rec.take(1, encode(row(1, -1)), now) is None  # the codec refuses it already
    assert rec.take(1, encode(row(1, 31)), now) is None  # 3.1 s > 2 s + 1 s of slack
    assert rec.take(1, encode(row(1, 30)), now) is not None
    assert rec.take(1, b"\x00garbage", now) is None
    assert rec.take(1, encode(StopMsg("not telemetry")), now) is None
    assert rec.take(2, encode(replace(row(2, 3), boot=8)), now) is not None
    assert [(m.sender, m.step) for m in rec.rows] == [(1, 3), (1, 30), (2, 3)]
    assert rec.rows[0].state[0] == 1.0
    assert tally.snapshot() == {
        "accepted": 3,
        "duplicate": 1,
        "future": 1,
        "out_of_range": 1,
        "sender_mismatch": 1,
        "undecodable": 3,
    }
    rec.close()
    got = lines(tmp_path / "telemetry.jsonl")
    assert [(r["vehicle"], r["step"]) for r in got] == [(1, 3), (1, 30), (2, 3)]
    assert got[0]["state"][0] == 1.0


def test_rows_are_on_disk_after_each_flush(tmp_path: Path) -> None:
    rec = recorder(tmp_path, Tally())
    path = tmp_path / "telemetry.jsonl"
    for step in range(5):
        rec.take(2, encode(row(2, step)), 10.0)
    assert rec.written == 0 and path.read_text() == ""  # queued until the flush
    rec.flush()
    assert rec.written == 5
    assert [r["step"] for r in lines(path)] == [0, 1, 2, 3, 4]  # the file is still open
    rec.take(2, encode(row(2, 5)), 10.0)
    rec.flush()
    assert [r["step"] for r in lines(path)] == [0, 1, 2, 3, 4, 5]
    rec.close()
    rec.close()  # idempotent
    assert len(lines(path)) == 6


def test_jsonl_writer_caps_its_lines(tmp_path: Path) -> None:
    writer = JsonlWriter(tmp_path / "events.jsonl", max_lines=2)
    assert [writer.add({"n": n}) for n in range(4)] == [True, True, False, False]
    writer.close()
    assert writer.dropped == 2
    assert lines(tmp_path / "events.jsonl") == [{"n": 0}, {"n": 1}]
