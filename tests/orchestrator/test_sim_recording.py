"""Tests for ``fleet sim --record`` (orchestrator/sim_recording.py): recording.mcap read back
with the mcap reader holds exactly the run's telemetry rows and events."""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from orchestrator.cli import main
from orchestrator.recording import RECORDING_FILE
from tests.recording_support import Recording, read_recording

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"


def _jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper triangle cut to 3 s, flown with --record."""
    folder = tmp_path_factory.mktemp("sim-record")
    scenario = folder / "tiny.toml"
    scenario.write_text(PAPER.read_text().replace("duration = 12.0", "duration = 3.0"))
    assert (
        main(["sim", str(scenario), "--out", str(folder / "run"), "--record", "--no-pictures"]) == 0
    )
    return folder / "run"


@pytest.fixture(scope="module")
def rec(run: Path) -> Recording:
    return read_recording(run / RECORDING_FILE)


def test_each_telemetry_channel_holds_exactly_that_vehicles_rows(run: Path, rec: Recording) -> None:
    rows = _jsonl(run / "telemetry.jsonl")
    per_vehicle = Counter(row["vehicle"] for row in rows)
    assert per_vehicle == {1: 30, 2: 30, 3: 30}
    for vid, count in per_vehicle.items():
        topic = f"/vehicle/{vid}/telemetry"
        assert rec.counts()[topic] == rec.statistics[topic] == count
        mine = [row for row in rows if row["vehicle"] == vid]
        for row, msg, ns in zip(mine, rec.messages[topic], rec.log_times[topic], strict=True):
            assert (msg["step"], msg["t"], msg["mode"]) == (row["step"], row["t"], row["mode"])
            assert [msg["px"], msg["py"], msg["vx"], msg["vy"]] == row["state"]
            assert [msg["ux"], msg["uy"]] == row["applied"]
            assert ns == round(row["t"] * 1e9)  # simulated time: ns since step 0
    assert rec.encodings == {("json", "jsonschema")}
    assert rec.metadata["run"]["clock"] == "simulated: ns since step 0"


def test_events_hold_the_injected_faults_and_the_detections(run: Path, rec: Recording) -> None:
    injected = _jsonl(run / "events.jsonl")
    assert [e["kind"] for e in injected] == ["fail_fast"]
    events = rec.messages["/events"]
    assert [e for e in events if e.get("source") != "telemetry"] == injected
    derived = [e for e in events if e.get("source") == "telemetry"]
    assert len(events) == rec.statistics["/events"] == len(injected) + len(derived)
    # every detection of the summary is a detection event at the time the summary gives
    summary = json.loads((run / "summary.json").read_text())
    found = [d for d in summary["detections"] if d["latency_s"] is not None]
    assert len(found) == 3
    for d in found:
        at = round(d["injected_at"] + d["latency_s"], 6)
        hits = [
            e
            for e in derived
            if e["kind"] == "detection" and e["vehicle"] == d["vehicle"] and e["t"] == at
        ]
        assert len(hits) == 1, d
        if d["vehicle"] == d["suspect"]:
            assert hits[0]["fast_ok"] is False
        else:
            assert d["suspect"] in hits[0]["faulty_neighbours"]
    modes = {e["vehicle"]: e["mode"] for e in derived if e["kind"] == "mode"}
    assert modes == {1: "neighbour_faulty", 2: "faulty", 3: "neighbour_faulty"}


def test_no_recording_without_the_option(tmp_path: Path) -> None:
    scenario = tmp_path / "tiny.toml"
    scenario.write_text(PAPER.read_text().replace("duration = 12.0", "duration = 1.5"))
    assert main(["sim", str(scenario), "--no-pictures", "--out", str(tmp_path / "run")]) == 0
    assert not (tmp_path / "run" / RECORDING_FILE).exists()
    assert (tmp_path / "run" / "telemetry.csv").is_file()


@pytest.mark.parametrize("command", ["sim", "live"])
def test_record_without_the_package_is_refused_while_parsing(
    command: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setitem(sys.modules, "mcap", None)
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        main([command, str(PAPER), "--out", str(out), "--record"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--record needs the mcap package: pip install '.[record]'" in err
    assert not out.exists()  # refused before anything ran
