"""Plan hijack: a forger publishes ``(step n + 1, seq q + 1)`` under a live vehicle's boot as
soon as it sees that vehicle's plan ``(n, q)``, shifted 5 m. Without a rule its neighbours
accept it and then reject the real plan ``(n + 1, q + 1)`` as a duplicate.

The rule (``agents/equivocation.py``): two different plans under one ``(sender, boot, seq)`` or
``(sender, boot, step)`` are an equivocation; both are dropped, the sender is faulty at the
receiver (its tube applies) until a recovery hold of clean fast plans has passed, and the event
is counted (``equivocations``, ``rejected_equivocation``).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from agents.equivocation import EquivocationLog
from agents.fault_detector import DetectorParams, FaultDetector
from agents.mission import mission_for
from agents.vehicle import VehicleNode
from bus.codec import encode
from bus.messages import Channel, PlanMsg
from orchestrator.sim import run_sim
from tests.reliability.test_spoof_boot import (
    DT,
    REAL,
    SCENARIO,
    H,
    _min_distance,
    fly_with_forger,
)

SHIFT = 5.0  # m
RECOVERY_HOLD = SCENARIO.reconfiguration.recovery_hold


def plan(step: int, seq: int, shift: float = 0.0, sender: int = 2) -> PlanMsg:
    states = np.tile([10.0 + shift, 0.0, 1.0, 0.0], (H + 1, 1))
    return PlanMsg(sender, REAL, seq, step, step * DT, states, np.zeros((H, 2)))


def hijack(p: PlanMsg) -> PlanMsg:
    """The forger's answer to the real plan ``p``: the next step's name, shifted ``SHIFT``."""
    states = p.states.copy()
    states[:, 0] -= SHIFT
    return PlanMsg(p.sender, p.boot, p.seq + 1, p.step + 1, p.sent_at, states, p.inputs)


def node() -> VehicleNode:
    return VehicleNode(mission_for(SCENARIO, 1), boot=1)


def feed(n: VehicleNode, msg: PlanMsg, now: float, ch: Channel = Channel.FAST) -> bool:
    return n.on_payload(ch, 2, encode(msg), now)


def test_the_hijacked_step_is_refused_and_the_sender_made_faulty() -> None:
    n = node()
    x = n.mission.initial_state()
    for k in range(10):  # clean: vehicle 2 talks on both channels
        n.control(k, k * DT, x)
        assert feed(n, plan(k, k + 1), k * DT + 0.01)
        assert feed(n, plan(k, k + 1), k * DT + 0.02, Channel.SLOW)
    assert 2 not in n.detector.update(10 * DT).faulty
    # step 10: the real plan (10, 11), then the forger's (11, 12): accepted, nothing to tell yet
    n.control(10, 10 * DT, x)
    assert feed(n, plan(10, 11), 10 * DT + 0.01)
    assert feed(n, hijack(plan(10, 11)), 10 * DT + 0.02)
    # step 11: the real (11, 12) shows the equivocation; both are dropped before any use
    assert not feed(n, plan(11, 12), 11 * DT + 0.01)
    held = n._freshest(2, 12)
    assert held is not None and (held.step, float(held.states[0, 0])) == (10, 10.0)
    out = n.control(11, 11 * DT + 0.02, x)
    assert 2 in out.detector.faulty and 1 not in out.detector.faulty
    # every later copy of either version is refused too, and counted as the one event it is
    assert not feed(n, plan(11, 12), 11 * DT + 0.03, Channel.SLOW)
    assert not feed(n, hijack(plan(10, 11)), 11 * DT + 0.04, Channel.SLOW)
    out = n.control(12, 12 * DT, x)
    assert n.rejected == Counter({"equivocation": 3})
    assert out.telemetry.counters["equivocations"] == 1
    assert out.telemetry.counters["rejected_equivocation"] == 3


def test_the_sender_recovers_after_a_hold_of_clean_plans() -> None:
    n = node()
    x = n.mission.initial_state()
    for k in range(5):
        n.control(k, k * DT, x)
        feed(n, plan(k, k + 1), k * DT + 0.01)
    feed(n, hijack(plan(4, 5)), 4 * DT + 0.02)
    k = 5
    n.control(k, k * DT, x)
    assert not feed(n, plan(5, 6), 5 * DT + 0.01)
    clean_from = 6
    faulty_until = None
    for k in range(6, 6 + 4 * round(RECOVERY_HOLD / DT)):
        out = n.control(k, k * DT, x)
        if 2 in out.detector.faulty:
            faulty_until = k
        assert feed(n, plan(k, k + 1), k * DT + 0.01)
    assert faulty_until is not None
    # out of V_F once clean fast plans have spanned the hold (none sooner)
    assert (faulty_until - clean_from) * DT >= RECOVERY_HOLD - DT - 1e-9
    assert 2 not in n.detector.state.faulty


def test_a_second_plan_for_the_same_step_is_an_equivocation() -> None:
    """Same step, another seq (lower, so the seq rule lets it through): the step name clashes."""
    n = node()
    n._k = 10
    assert feed(n, plan(10, 11), 10 * DT + 0.01)
    assert not feed(n, plan(10, 9, shift=SHIFT), 10 * DT + 0.02)
    assert n.rejected == Counter({"equivocation": 1})
    assert n._freshest(2, 11) is None  # the held plan of that step is dropped too


def test_honest_copies_are_no_equivocation() -> None:
    """The same plan on both channels, and duplicated by the link, is the same plan."""
    n = node()
    n._k = 10
    p = plan(10, 11)
    assert feed(n, p, 10 * DT + 0.01)
    assert feed(n, p, 10 * DT + 0.05, Channel.SLOW)
    assert not feed(n, p, 10 * DT + 0.06)  # a link duplicate
    assert n.rejected == Counter({"duplicate": 1})
    assert n.equivocation.events == 0


def test_a_forgery_on_another_vehicles_key_is_a_sender_mismatch() -> None:
    """The key names the sender: a plan of vehicle 2 on vehicle 3's key is not vehicle 3's."""
    n = node()
    n._k = 10
    assert not n.on_payload(Channel.FAST, 3, encode(plan(10, 11)), 10 * DT + 0.01)
    assert n.rejected == Counter({"sender_mismatch": 1})


def test_the_log_is_bounded() -> None:
    log = EquivocationLog(window=8)
    for q in range(100):
        assert not log.check(2, plan(q, q + 1))
    assert len(log._seen[2]) <= 8
    assert log.check(2, plan(99, 100, shift=1.0))  # the newest names are kept
    assert log.events == 1


def test_distrust_puts_a_heard_neighbour_in_vf_until_the_hold() -> None:
    params = DetectorParams(t_c=0.25, recovery_hold=0.5, lost_after=1.5)
    det = FaultDetector(1, (2, 3), params, 0.0)
    for i in range(1, 6):
        det.heard(2, Channel.FAST, 1, i, i * DT)
        det.heard(3, Channel.FAST, 1, i, i * DT)
    det.distrust(2, 0.5)
    assert det.update(0.5).faulty == frozenset({2})
    seq = 6
    t = 0.5
    while t < 0.5 + params.recovery_hold - 1e-9:
        t = round(t + DT, 9)
        det.heard(2, Channel.FAST, 1, seq, t)
        det.heard(3, Channel.FAST, 1, seq, t)
        seq += 1
        state = det.update(t)
        if t < 0.5 + params.recovery_hold - 1e-9:
            assert 2 in state.faulty, t
    assert det.state.faulty == frozenset()


# -- closed loop in simulated time -----------------------------------------------------------


def hijack_forger(k: int, real: dict[int, PlanMsg]) -> list[tuple[Channel, PlanMsg]]:
    forged = hijack(real[2])
    return [(Channel.FAST, forged), (Channel.SLOW, forged)]


@pytest.mark.parametrize("faults", [False, True], ids=["no-fault", "paper-fault"])
def test_the_hijack_in_closed_loop_keeps_d_min(faults: bool) -> None:
    scenario = SCENARIO if faults else SCENARIO.without_faults()
    clean = run_sim(scenario)
    until = scenario.steps - 10
    faulty: dict[tuple[int, int], frozenset[int]] = {}
    positions, rejected, forged = fly_with_forger(scenario, hijack_forger, until, faulty)
    d_min = scenario.safety.d_min
    got, base = _min_distance(positions), _min_distance(clean.positions)
    steps_faulty = sum(1 for (k, v), vf in faulty.items() if v in (1, 3) and 2 in vf)
    print(
        f"\n[hijack sim] faults={faults}: {forged} forged plans on vehicle 2's keys;"
        f" rejected {dict(rejected[1])} at 1, {dict(rejected[3])} at 3;"
        f" min distance {got:.3f} m (clean {base:.3f}, d_min {d_min});"
        f" vehicle 2 in V_F of 1 or 3 for {steps_faulty} vehicle-steps"
    )
    assert got >= d_min - 1e-6
    for vid in (1, 3):
        assert rejected[vid]["equivocation"] > 0
        assert rejected[vid]["duplicate"] == 0  # the real plan is never taken for a repeat
    assert rejected[2] == Counter()
    assert steps_faulty > 0
