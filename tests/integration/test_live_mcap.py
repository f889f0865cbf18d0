"""``fleet live --record``: recording.mcap of a real run (the paper triangle cut to 3 s, the fast
channel of vehicle 2 failed at 1 s), read back with the mcap reader, against what the run
folder says the vehicles sent and received.

What the protocol guarantees, and so what is asserted exactly: a vehicle publishes the plan of
step k on every channel not failed right after the telemetry row of step k (agents/runtime.py),
the row's ``sent`` counter is the plan's ``seq``, rows go with congestion control BLOCK and plans
with DROP on a reliable link, which on loopback drops nothing (a TX queue never fills at these
rates: docs/transport.md). So each channel of a vehicle holds exactly one plan per telemetry
row of it (the same seq and step), but the failed fast channel of vehicle 2, which holds the
plans before the failure: a prefix of the seqs. What a vehicle received is bounded: above by what
its neighbours published (each publication reaches it at most once per channel), below by what
had surely been released to its last step (sent a channel latency and two steps of transit
before it).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from agents.mission import channel_params
from agents.scenario import load_scenario
from tests.integration.procs import RUN_TIMEOUT, ProcessTracker, short_scenario
from tests.recording_support import Recording, read_recording

pytestmark = pytest.mark.integration

FAULTED = 2  # the vehicle whose fast channel the script fails at 1 s


def _jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _plans(rec: Recording, vid: int, channel: str) -> list[tuple[int, int]]:
    """(seq, step) of every plan of ``vid`` recorded on ``channel``, in seq order."""
    return sorted(
        (m["seq"], m["step"]) for m in rec.messages.get(f"/vehicle/{vid}/plan/{channel}", [])
    )


def test_the_recording_holds_what_the_vehicles_sent(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    scenario_path = short_scenario(tmp_path, 3.0)
    out = tmp_path / "run"
    proc = tracker.live(out, "--record", scenario=scenario_path)
    assert proc.wait_exit(RUN_TIMEOUT) == 0, proc.output()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"], summary["stop_reason"]
    rec = read_recording(out / "recording.mcap")  # finished: summary, index, schemas
    counts = rec.counts()
    assert counts == rec.statistics
    assert summary["recording"]["messages"] == dict(sorted(counts.items()))
    assert summary["recording"]["dropped"] == summary["recording"]["foreign"] == 0
    assert summary["recording"]["failure"] is None
    assert "/bus/undecodable" not in counts
    assert rec.encodings == {("json", "jsonschema")}

    rows = _jsonl(out / "telemetry.jsonl")
    scenario = load_scenario(scenario_path)
    ids = scenario.vehicle_ids
    for vid in ids:
        mine = [r for r in rows if r["vehicle"] == vid]
        recorded = rec.messages[f"/vehicle/{vid}/telemetry"]
        assert sorted(m["step"] for m in recorded) == sorted(r["step"] for r in mine)
        # a row's sent counter is the seq of the plan of its step
        sent = sorted((m["plans_sent"], m["step"]) for m in recorded)
        last = summary["vehicles"][str(vid)]["counters"]
        assert sent[-1][0] == last["sent"]
        slow = _plans(rec, vid, "slow")
        assert slow == sent, vid
        fast = _plans(rec, vid, "fast")
        if vid == FAULTED:  # the plans before the failure
            assert 0 < len(fast) < len(slow) and fast == slow[: len(fast)]
        else:
            assert fast == slow
        for channel in ("fast", "slow"):
            topic = f"/vehicle/{vid}/plan/{channel}"
            assert all(m["sender"] == vid and m["bytes"] > 0 for m in rec.messages[topic])
            assert len({m["boot"] for m in rec.messages[topic]}) == 1
            # the sender's stamp comes before the orchestrator received it (one host, one clock)
            times = zip(rec.publish_times[topic], rec.log_times[topic], strict=True)
            assert all(sent_ns <= got_ns for sent_ns, got_ns in times)

    # what each vehicle received, against what its neighbours published
    fast_p, slow_p = channel_params(scenario)
    delay = {"fast": fast_p.latency + fast_p.jitter, "slow": slow_p.latency + slow_p.jitter}
    for vid in ids:
        last_row = max((r for r in rows if r["vehicle"] == vid), key=lambda r: r["step"])
        counters = summary["vehicles"][str(vid)]["counters"]
        published = sure = 0
        for j in scenario.neighbours(vid):
            for channel in ("fast", "slow"):
                plans = rec.messages[f"/vehicle/{j}/plan/{channel}"]
                published += len(plans)
                if vid == FAULTED and channel == "fast":
                    continue  # its own fast channel drops what arrives after the failure
                released = last_row["t"] - delay[channel] - 2 * scenario.timing.dt
                sure += sum(1 for m in plans if m["sent_at"] <= released)
        assert counters["received"] <= published, vid
        assert counters["received"] + counters["rejected"] >= sure, vid

    # the orchestrator's own traffic and events
    control = Counter(m["kind"] for m in rec.messages["/control"])
    assert control["start"] >= 1 and control["stop"] == 1
    faults = [m for m in rec.messages["/control"] if m["kind"] == "fault"]
    assert [(m["vehicle"], m["channel"], m["action"]) for m in faults] == [
        (FAULTED, "fast", "fail")
    ]
    events = rec.messages["/events"]
    assert [e for e in events if e.get("source") != "telemetry"] == _jsonl(out / "events.jsonl")
    detections = {e["vehicle"] for e in events if e["kind"] == "detection"}
    assert detections == set(ids)
    # the flat rows beside telemetry.jsonl
    csv_lines = (out / "telemetry.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(rows)
