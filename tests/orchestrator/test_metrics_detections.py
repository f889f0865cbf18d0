"""Which detection belongs to which scripted fault (orchestrator/metrics.py ``detections``): a
fault's window ends ``T_c + dt`` after its restore or at the next failure of the same channel,
and a fault restored within ``T_c + dt`` is not expected to be detected (no miss)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from agents.scenario import FaultEvent, Scenario, load_scenario
from bus.messages import Channel, FaultAction
from orchestrator.metrics import detection_missed, detections

ROOT = Path(__file__).resolve().parents[2]
PAPER = load_scenario(ROOT / "scenarios" / "paper_triangle.toml")
BOUND = PAPER.channels.t_c + PAPER.timing.dt  # 0.35 s


def _script(*events: tuple[float, str]) -> Scenario:
    faults = tuple(FaultEvent(at, 2, Channel.FAST, FaultAction(a)) for at, a in events)
    return dataclasses.replace(PAPER, faults=faults)


def _series(flagged: set[int]) -> dict[int, list[tuple[float, frozenset[int], bool]]]:
    """Every vehicle's detector per step (0.1 s): vehicle 2 in V_F of 1 and 3, and 2's own
    fault, at the steps in ``flagged``."""
    out: dict[int, list[tuple[float, frozenset[int], bool]]] = {}
    for vid in (1, 2, 3):
        rows = []
        for k in range(120):
            on = k in flagged
            rows.append(
                (k * 0.1, frozenset({2}) if on and vid != 2 else frozenset(), on and vid == 2)
            )
        out[vid] = rows
    return out


def test_a_fault_undone_within_the_bound_is_not_a_miss() -> None:
    scenario = _script((1.0, "fail"), (1.13, "restore"))
    found = detections(scenario, _series(set()))
    assert [(d.vehicle, d.expected, d.restored_at, d.missed) for d in found] == [
        (2, False, 1.13, False),
        (1, False, 1.13, False),
        (3, False, 1.13, False),
    ]
    assert not any(detection_missed(d.to_dict()) for d in found)
    long = detections(_script((1.0, "fail"), (1.5, "restore")), _series(set()))
    assert all(d.expected and d.missed for d in long)


def test_a_later_fault_s_detection_is_not_given_to_an_earlier_one() -> None:
    scenario = _script((1.0, "fail"), (1.1, "restore"), (3.0, "fail"))
    (
        first,
        *_,
    ) = found = detections(scenario, _series({33, 34, 35}))
    assert len(found) == 6
    assert all(d.detected_at is None for d in found[:3]), found[:3]
    assert all(d.detected_at is not None and abs(d.detected_at - 3.3) < 1e-9 for d in found[3:])
    assert first.injected_at == 1.0


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(1, 100), min_size=1, max_size=6, unique=True),
    st.sets(st.integers(0, 119), max_size=30),
)
def test_every_detection_lies_in_its_fault_s_window(steps: list[int], flagged: set[int]) -> None:
    """Random fail/restore scripts (alternating, from a fail) and random detector flags."""
    times = sorted(k / 10 for k in steps)
    events = [(t, "fail" if n % 2 == 0 else "restore") for n, t in enumerate(times)]
    scenario = _script(*events)
    fails = [t for t, a in events if a == "fail"]
    found = detections(scenario, _series(flagged))
    assert len(found) == 3 * len(fails)
    for n, d in enumerate(found):
        at = fails[n // 3]
        assert d.injected_at == at
        later = [t for t, _ in events if t > at]
        restored = later[0] if later else None
        assert d.restored_at == restored
        again = later[1] if len(later) > 1 else None
        ends = [t for t in (None if restored is None else restored + BOUND, again) if t]
        until = min(ends) if ends else float("inf")
        assert d.expected == (restored is None or restored - at >= BOUND - 1e-9)
        hits = [k * 0.1 for k in sorted(flagged) if at - 1e-9 <= k * 0.1 < until - 1e-9]
        assert d.detected_at == (hits[0] if hits else None)
        assert d.missed == (d.detected_at is None and d.expected)
