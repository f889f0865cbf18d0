"""The freshness rule of the fault detector (``agents/fault_detector.py``): only a fast message
whose content is no older than ``t_c`` refreshes the fast timer; a stale one is tracked (seq,
duplicates, gaps) but is no evidence of a working fast link. And the vehicle's judgement of
freshness (``agents/vehicle.py``: a fast plan whose step lies more than ``t_c`` back)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.fault_detector import DetectorParams, FaultDetector
from agents.mission import mission_for
from agents.scenario import load_scenario
from agents.vehicle import VehicleNode
from bus.messages import Channel, PlanMsg, VehicleMode

FAST, SLOW = Channel.FAST, Channel.SLOW
DT = 0.1  # s, control step
PARAMS = DetectorParams(t_c=0.3, recovery_hold=1.0, lost_after=2.0)
NEIGHBOURS = (1, 2, 3)


def make() -> FaultDetector:
    return FaultDetector(0, list(NEIGHBOURS), PARAMS, start=0.0)


def test_stale_fast_messages_leave_the_fast_timer_and_the_link_is_faulty() -> None:
    """Neighbour 3's fast messages all arrive stale: accepted (new seqs) but its fast timer
    stays at the start, so it is fast-silent after t_c and in V_F, while 1 and 2 are healthy."""
    det = make()
    for k in range(1, 11):
        t = k * DT
        for n in (1, 2):
            assert det.heard(n, FAST, boot=7, seq=k, now=t).accepted
        assert det.heard(3, FAST, boot=7, seq=k, now=t, fresh=False).accepted
        state = det.update(t)
        assert (3 in state.faulty) == (t > PARAMS.t_c + 1e-9)
    assert det.last_heard(3, FAST) == 0.0
    assert det.last_heard(1, FAST) == 1.0
    assert state.faulty == {3} and not state.own_fast_failed
    assert state.channel_for(3) is SLOW and state.channel_for(1) is FAST
    assert state.mode is VehicleMode.NEIGHBOUR_FAULTY


def test_stale_fast_messages_from_everyone_are_my_own_fault() -> None:
    det = make()
    for k in range(1, 6):
        for n in NEIGHBOURS:
            det.heard(n, FAST, boot=7, seq=k, now=k * DT, fresh=False)
        state = det.update(k * DT)
    assert state.own_fast_failed and state.faulty == set(NEIGHBOURS)


def test_stale_fast_messages_are_still_tracked_by_seq() -> None:
    """A stale message's seq counts: a repeat is a duplicate, a jump counts lost packets, an
    older seq is late; only the timer ignores it."""
    det = make()
    assert det.heard(3, FAST, boot=7, seq=5, now=0.1, fresh=False).accepted
    assert det.heard(3, FAST, boot=7, seq=5, now=0.2, fresh=False).duplicate
    gap = det.heard(3, FAST, boot=7, seq=8, now=0.3, fresh=False)
    assert gap.accepted and gap.gap == 2
    assert det.heard(3, FAST, boot=7, seq=6, now=0.4, fresh=True).late  # older than 8
    state = det.update(0.4)
    assert state.duplicates == 1 and state.late == 1
    assert state.lost_packets[(3, FAST)] == 1  # 6 came late: only 7 is missing
    assert det.last_heard(3, FAST) == 0.0


def test_stale_fast_messages_neither_start_nor_extend_a_recovery_run() -> None:
    """Neighbour 3, in V_F, sends stale fast messages for longer than recovery_hold: it stays
    in V_F. Fresh ones from t1 on recover it at t1 + recovery_hold, not an update earlier."""
    det = make()
    k = 1
    while k * DT < 1.0 - 1e-9:  # 3 fast-silent (slow only): in V_F
        for n in (1, 2):
            det.heard(n, FAST, boot=7, seq=k, now=k * DT)
        det.heard(3, SLOW, boot=7, seq=k, now=k * DT)
        assert det.update(k * DT).faulty == ({3} if k * DT > PARAMS.t_c + 1e-9 else set())
        k += 1
    t1 = 2.5
    while k * DT < t1 - 1e-9:  # stale fast messages for 1.5 s > recovery_hold
        for n in (1, 2):
            det.heard(n, FAST, boot=7, seq=k, now=k * DT)
        det.heard(3, FAST, boot=7, seq=k, now=k * DT, fresh=False)
        assert 3 in det.update(k * DT).faulty
        k += 1
    recovered_at = None
    while recovered_at is None and k < 60:
        t = k * DT
        for n in NEIGHBOURS:
            det.heard(n, FAST, boot=7, seq=k, now=t)
        if 3 not in det.update(t).faulty:
            recovered_at = t
        k += 1
    assert recovered_at is not None
    assert abs(recovered_at - (t1 + PARAMS.recovery_hold)) < 1e-9


@st.composite
def traffic(draw: st.DrawFn) -> list[list[tuple[int, Channel, int, bool]]]:
    """Per control step, the messages heard: (neighbour, channel, seq, fresh). Fast messages
    are fresh, stale or absent; some repeat their seq (duplicates), some skip (gaps)."""
    steps = draw(st.integers(5, 60))
    seqs = {(n, ch): 0 for n in NEIGHBOURS for ch in Channel}
    out = []
    for _ in range(steps):
        heard = []
        for n in NEIGHBOURS:
            for ch in Channel:
                kind = draw(
                    st.sampled_from(["none", "fresh", "stale"] if ch is FAST else ["none", "fresh"])
                )
                if kind == "none":
                    continue
                seqs[(n, ch)] += draw(st.sampled_from([0, 1, 1, 1, 2]))
                heard.append((n, ch, seqs[(n, ch)], kind == "fresh"))
        out.append(heard)
    return out


@given(steps=traffic())
@settings(max_examples=100, deadline=None)
def test_stale_fast_messages_change_no_membership_and_no_timer(
    steps: list[list[tuple[int, Channel, int, bool]]],
) -> None:
    """Against two references: a detector that never hears the stale messages (nor a seq
    already seen, stale or not) has the same
    membership (V_F, own fault, lost), events and timers at every update; a detector that hears
    them as fresh has the same seq bookkeeping (duplicates, late, lost packets)."""
    det, without, as_fresh = make(), make(), make()
    newest: dict[tuple[int, Channel], int] = {}
    for k, heard in enumerate(steps, start=1):
        t = k * DT
        for n, ch, seq, fresh in heard:
            det.heard(n, ch, boot=7, seq=seq, now=t, fresh=fresh)
            as_fresh.heard(n, ch, boot=7, seq=seq, now=t)
            if fresh and seq > newest.get((n, ch), -1):  # (a seen seq never refreshes)
                without.heard(n, ch, boot=7, seq=seq, now=t)
            newest[(n, ch)] = max(seq, newest.get((n, ch), -1))
        got, want, counted = det.update(t), without.update(t), as_fresh.update(t)
        assert (got.faulty, got.own_fast_failed, got.lost) == (
            want.faulty,
            want.own_fast_failed,
            want.lost,
        )
        assert got.events == want.events
        for n in NEIGHBOURS:
            assert det.last_heard(n, FAST) == without.last_heard(n, FAST)
        assert (got.duplicates, got.late) == (counted.duplicates, counted.late)
        assert got.lost_packets == counted.lost_packets


# -- the vehicle's judgement ------------------------------------------------------------------

SCENARIO = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml")
T_C = SCENARIO.channels.t_c  # s


def _plan(step: int, seq: int) -> PlanMsg:
    H = SCENARIO.timing.horizon
    return PlanMsg(
        sender=2,
        boot=7,
        seq=seq,
        step=step,
        sent_at=step * SCENARIO.timing.dt,
        states=np.tile([10.0, 0.0, 1.0, 0.0], (H + 1, 1)),
        inputs=np.zeros((H, 2)),
        mode=VehicleMode.NORMAL,
        rate_limited=False,
    )


def test_the_vehicle_hands_a_fast_plan_older_than_t_c_to_the_detector_as_stale() -> None:
    """A fast plan of step 30 received more than t_c after its step time is accepted (it is
    within max_age) but does not refresh the fast timer; received at t_c it does; a slow plan
    as old refreshes the slow timer (the slow channel is slow by design)."""
    dt = SCENARIO.timing.dt
    node = VehicleNode(mission_for(SCENARIO, 1), boot=1)
    node._k = 33  # as control(33, ...) leaves it
    late = 30 * dt + T_C + 0.05
    assert node.on_plan(FAST, 2, _plan(30, 30), late)
    assert node.detector.last_heard(2, FAST) == 0.0
    assert node.on_plan(SLOW, 2, _plan(30, 30), late)
    assert node.detector.last_heard(2, SLOW) == late
    on_time = 31 * dt + T_C
    assert node.on_plan(FAST, 2, _plan(31, 31), on_time)
    assert node.detector.last_heard(2, FAST) == on_time
