"""Tests for the MCAP file side of --record (orchestrator/recording.py)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from orchestrator.recording import McapFile, Transitions, mcap_missing, read_messages
from orchestrator.recording_schemas import EVENTS_TOPIC, SCHEMAS, telemetry_topic
from tests.recording_support import read_recording, schema_problems

ROOT = Path(__file__).resolve().parents[2]


def _event(n: int) -> dict[str, object]:
    return {"t": n * 0.1, "kind": "fail_fast", "vehicle": 2, "source": "script"}


def test_a_finished_file_reads_back_with_its_channels_schemas_and_times(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    mcap = McapFile(path)
    mcap.metadata("run", {"scenario": "x", "dt": 0.1})
    for n in range(5):
        mcap.write(EVENTS_TOPIC, "fleet.Event", _event(n), 1_000 + n, publish_ns=500 + n)
    mcap.write(
        telemetry_topic(3),
        "fleet.Telemetry",
        {"t": 0.0, "step": 0, "vehicle": 3, "mode": "normal"},
        2_000,
        sequence=7,
    )
    mcap.close()
    mcap.close()  # idempotent
    rec = read_recording(path)
    assert rec.counts() == {EVENTS_TOPIC: 5, "/vehicle/3/telemetry": 1}
    assert rec.statistics == {EVENTS_TOPIC: 5, "/vehicle/3/telemetry": 1}
    assert rec.encodings == {("json", "jsonschema")}
    assert rec.schema_of == {EVENTS_TOPIC: "fleet.Event", "/vehicle/3/telemetry": "fleet.Telemetry"}
    assert rec.log_times[EVENTS_TOPIC] == [1_000, 1_001, 1_002, 1_003, 1_004]
    assert rec.publish_times[EVENTS_TOPIC] == [500, 501, 502, 503, 504]
    assert rec.sequences[EVENTS_TOPIC] == [0, 1, 2, 3, 4]
    assert rec.sequences["/vehicle/3/telemetry"] == [7]
    assert rec.messages[EVENTS_TOPIC][2] == _event(2)
    assert rec.metadata == {"run": {"scenario": "x", "dt": "0.1"}}
    messages, finished = read_messages(path)
    assert finished and len(messages) == 6


def test_a_writer_that_dies_leaves_every_message_up_to_its_last_flush(tmp_path: Path) -> None:
    path = tmp_path / "crashed.mcap"
    script = textwrap.dedent(
        f"""
        import os
        from orchestrator.recording import McapFile
        mcap = McapFile({str(path)!r})
        for n in range(40):
            mcap.write("/events", "fleet.Event", {{"t": n * 0.1, "kind": "k{{}}".format(n)}}, n)
            if n in (9, 29):
                mcap.flush()
        os._exit(0)  # no close: no summary, no footer, the last 10 messages unflushed
        """
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, timeout=60, check=False)
    assert done.returncode == 0
    messages, finished = read_messages(path)
    assert not finished
    assert [m.message["kind"] for m in messages] == [f"k{n}" for n in range(30)]
    assert [m.log_time for m in messages] == list(range(30))
    assert {m.topic for m in messages} == {"/events"}
    # cut anywhere (the writer died while a chunk was being written): whole chunks only
    whole = path.read_bytes()
    seen = set()
    for end in range(0, len(whole), 5):
        path.write_bytes(whole[:end])
        messages, finished = read_messages(path)
        assert not finished
        kinds = [m.message["kind"] for m in messages]
        assert kinds == [f"k{n}" for n in range(len(kinds))], end
        seen.add(len(kinds))
    assert seen == {0, 10, 30}


def test_the_missing_package_is_named_with_its_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    assert mcap_missing() is None
    monkeypatch.setitem(sys.modules, "mcap", None)
    problem = mcap_missing()
    assert problem is not None and "pip install '.[record]'" in problem


def _row(step: int, mode: str = "normal", faulty: tuple[int, ...] = (), **extra: object) -> dict:
    row: dict[str, object] = {
        "t": step * 0.1,
        "step": step,
        "vehicle": 1,
        "mode": mode,
        "faulty_neighbours": list(faulty),
        "lost_neighbours": [],
        "fast_ok": True,
    }
    row.update(extra)
    return row


def test_transitions_report_mode_and_detection_changes_once() -> None:
    tr = Transitions()
    assert tr.events(_row(0)) == []  # a normal first row: nothing changed
    assert tr.events(_row(1)) == []
    events = tr.events(_row(2, "neighbour_faulty", (2,)))
    assert [e["kind"] for e in events] == ["mode", "detection"]
    assert events[0]["mode"] == "neighbour_faulty" and events[0]["previous"] == "normal"
    assert events[1]["faulty_neighbours"] == [2] and events[1]["step"] == 2
    assert tr.events(_row(3, "neighbour_faulty", (2,))) == []
    own = tr.events(_row(4, "faulty", (2, 3), fast_ok=False))
    assert [e["kind"] for e in own] == ["mode", "detection"] and own[1]["fast_ok"] is False
    for event in [*events, *own]:
        assert schema_problems(event, SCHEMAS["fleet.Event"]) == []
    # a vehicle's first row in another mode is compared with a normal vehicle
    first = Transitions().events(_row(0, "failsafe"))
    assert [e["kind"] for e in first] == ["mode"] and first[0]["previous"] == "normal"


def test_every_channel_and_field_is_in_the_docs() -> None:
    doc = (ROOT / "docs" / "recording.md").read_text()
    for topic in ("/vehicle/<id>/telemetry", "/events", "/vehicle/<id>/plan/fast", "/control"):
        assert f"`{topic}`" in doc, topic
    assert "`/bus/undecodable`" in doc
    for name, schema in SCHEMAS.items():
        assert f"`{name}`" in doc, name
        for field in schema["properties"]:
            assert f"`{field}`" in doc, (name, field)
        for pattern in schema.get("patternProperties", {}):
            column = pattern.strip("^$").replace("[0-9]+", "<j>")
            assert f"`{column}`" in doc, (name, column)
