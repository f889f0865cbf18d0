"""Fault spans, mode segments and detections of a run (orchestrator/run_marks.py)."""

from __future__ import annotations

from orchestrator.run_marks import FaultSpan, fault_spans


def test_a_channel_fault_spans_from_fail_to_restore() -> None:
    events = [
        {"t": 1.0, "kind": "fail_fast", "vehicle": 2},
        {"t": 2.0, "kind": "fail_slow", "vehicle": 2},
        {"t": 4.0, "kind": "restore_fast", "vehicle": 2},
    ]
    assert fault_spans(events, end=10.0) == [
        FaultSpan(2, "fail fast", 1.0, 4.0, "script"),
        FaultSpan(2, "fail slow", 2.0, 10.0, "script"),  # never restored: to the end
    ]


def test_process_faults_and_keyboard_faults() -> None:
    events = [
        {"t": 0.5, "kind": "kill", "vehicle": 3, "source": "key"},
        {"t": 1.5, "kind": "alive", "vehicle": 1},  # liveliness: not a fault
        {"t": 2.0, "kind": "restart", "vehicle": 3, "source": "key"},
        {"t": 3.0, "kind": "stop", "vehicle": 1, "source": "script"},
        {"t": 3.5, "kind": "cont", "vehicle": 1, "source": "script"},
        {"t": 4.0, "kind": "hang", "vehicle": 2, "source": "script"},
        {"t": 5.0, "kind": "kill", "vehicle": 1, "source": "key", "skipped": True},
        {"kind": "exit", "vehicle": 2, "returncode": 0},  # no time: ignored
    ]
    spans = fault_spans(events, end=6.0)
    assert spans == [
        FaultSpan(3, "kill", 0.5, 2.0, "key"),
        FaultSpan(1, "stop", 3.0, 3.5, "script"),
        FaultSpan(2, "hang", 4.0, 6.0, "script"),
    ]
    assert spans[0].channel is None


def test_restore_closes_its_own_vehicle_and_channel_only() -> None:
    events = [
        {"t": 1.0, "kind": "fail_fast", "vehicle": 1},
        {"t": 1.0, "kind": "degrade_fast", "vehicle": 2},
        {"t": 2.0, "kind": "restore_fast", "vehicle": 2},
        {"t": 3.0, "kind": "restore_slow", "vehicle": 1},
    ]
    spans = fault_spans(events, end=5.0)
    assert spans == [
        FaultSpan(1, "fail fast", 1.0, 5.0, "script"),
        FaultSpan(2, "degrade fast", 1.0, 2.0, "script"),
    ]
    assert [s.channel for s in spans] == ["fast", "fast"]
