"""Receive rules of :class:`agents.vehicle.VehicleNode` that depend on the receiver's clock, and
what the node hands the controller and reports (targets, offsets, telemetry)."""

from __future__ import annotations

import dataclasses
import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agents.controller import Decision, Situation
from agents.mission import mission_for
from agents.scenario import Scenario, load_scenario
from agents.vehicle import _DECODED_MAX, VehicleNode
from bus.codec import decode, encode
from bus.messages import Channel, PlanMsg, StopMsg, VehicleMode

REPO = Path(__file__).resolve().parents[2]
SCENARIO = load_scenario(REPO / "scenarios" / "paper_triangle.toml")
H = SCENARIO.timing.horizon
DT = SCENARIO.timing.dt


def plan(step: int, seq: int, sent_at: float) -> PlanMsg:
    return PlanMsg(
        sender=2,
        boot=7,
        seq=seq,
        step=step,
        sent_at=sent_at,
        states=np.tile([10.0, 0.0, 1.0, 0.0], (H + 1, 1)),
        inputs=np.zeros((H, 2)),
        mode=VehicleMode.NORMAL,
        rate_limited=False,
    )


def node_at(k: int) -> VehicleNode:
    node = VehicleNode(mission_for(SCENARIO, 1), boot=1)
    node._k = k  # as control(k, ...) leaves it
    return node


def test_a_receiver_running_late_accepts_plans_that_are_on_time_by_the_clock() -> None:
    """The control loop ran step 30 last, but the clock says step 33: a neighbour's plan of
    step 33 (and 34, the skew allowance) is on time, not from the future."""
    node = node_at(30)
    now = 33 * DT + 0.01
    assert node.on_plan(Channel.FAST, 2, plan(33, 33, 33 * DT), now)
    assert node.on_plan(Channel.FAST, 2, plan(34, 34, 34 * DT), now)
    assert node.rejected.total() == 0


def test_a_plan_stamped_two_steps_ahead_of_the_clock_is_from_the_future() -> None:
    node = node_at(30)
    now = 30 * DT + 0.01
    assert not node.on_plan(Channel.FAST, 2, plan(32, 32, 30 * DT), now)
    assert node.rejected == {"future": 1}
    assert node.on_plan(Channel.FAST, 2, plan(31, 31, 30 * DT), now)  # skew allowance


def test_a_neighbour_running_ahead_does_not_push_its_usable_plan_out() -> None:
    """Live, a neighbour may send its plan of step 31 before this node runs step 31. That plan
    waits for step 32; step 31 uses the neighbour's plan of step 30, not an older one."""
    node = node_at(30)
    assert node.on_plan(Channel.FAST, 2, plan(30, 30, 30 * DT), 30 * DT + 0.01)
    assert node.on_plan(Channel.FAST, 2, plan(31, 31, 31 * DT), 31 * DT - 0.001)
    held = node._freshest(2, 31)
    assert held is not None and held.step == 30
    held = node._freshest(2, 32)
    assert held is not None and held.step == 31


# -- the situation the node hands the controller (cached targets and offsets) ----------


def direct_targets(scenario: Scenario, vid: int, k: int, count: int) -> np.ndarray:
    """The target formula written out: reference point plus the slot commanded at step k."""
    slot = np.asarray(scenario.slot(vid, k * scenario.timing.dt))
    p0 = np.asarray(scenario.target.position)
    vel = np.asarray(scenario.target.velocity)
    t = (k + np.arange(1, count + 1))[:, None] * scenario.timing.dt
    out = np.empty((count, 4))
    out[:, :2] = p0 + vel * t + slot
    out[:, 2:] = vel
    return out


def direct_offset(scenario: Scenario, i: int, j: int, k: int) -> np.ndarray:
    r = scenario.desired_offset(i, j, k * scenario.timing.dt)
    return np.array([r[0], r[1], 0.0, 0.0])


@pytest.mark.parametrize("name", ["paper_triangle", "hexagon_recovery"])
def test_cached_targets_and_offsets_are_the_formula_bit_for_bit(name: str) -> None:
    """Across formation changes and past the cache's first table (it grows), every target and
    offset equals the direct formula exactly; the public methods return fresh writeable arrays,
    the views read-only ones."""
    scenario = load_scenario(REPO / "scenarios" / f"{name}.toml")
    for vid in scenario.vehicle_ids[:2]:
        m = mission_for(scenario, vid)
        h, tail = m.controller.horizon, m.controller.tail_length
        for k in [*range(scenario.steps + 3), 255, 256, 600, 5000, 300]:
            for j in (vid, *m.neighbours):
                for count in (1, h, h + tail):
                    expected = direct_targets(scenario, j, k, count).tobytes()
                    fresh = m.targets(j, k, count)
                    view = m.target_view(j, k, count)
                    assert fresh.tobytes() == expected and view.tobytes() == expected
                    assert fresh.shape == view.shape == (count, 4)
                    assert fresh.flags.writeable and not view.flags.writeable
            offsets, view_offsets = m.offsets(k), m.offsets_view(k)
            assert list(offsets) == list(view_offsets) == list(m.neighbours)
            for j in m.neighbours:
                expected = direct_offset(scenario, vid, j, k).tobytes()
                assert offsets[j].tobytes() == expected == view_offsets[j].tobytes()
                assert offsets[j].flags.writeable and not view_offsets[j].flags.writeable


def test_fresh_targets_do_not_share_the_cache() -> None:
    m = mission_for(SCENARIO, 1)
    a = m.targets(1, 3, H)
    a[:] = 99.0
    m.offsets(3)[2][:] = 99.0
    assert m.targets(1, 3, H).tobytes() == direct_targets(SCENARIO, 1, 3, H).tobytes()
    assert m.offsets_view(3)[2].tobytes() == direct_offset(SCENARIO, 1, 2, 3).tobytes()
    with pytest.raises(ValueError):
        m.target_view(1, 3, H)[0, 0] = 1.0
    with pytest.raises(TypeError):
        m.offsets_view(3)[2] = np.zeros(4)  # type: ignore[index]


def test_neighbour_targets_are_a_lazy_mapping_of_the_neighbours() -> None:
    m = mission_for(SCENARIO, 1)
    count = H + m.controller.tail_length
    nt = m.neighbour_targets(25, count)
    assert list(nt) == list(m.neighbours) and len(nt) == len(m.neighbours)
    assert 2 in nt and 1 not in nt and "2" not in nt
    for j in m.neighbours:
        assert nt[j].tobytes() == direct_targets(SCENARIO, j, 25, count).tobytes()
    with pytest.raises(KeyError):
        nt[1]  # ourselves: not a neighbour
    with pytest.raises(KeyError):
        nt[7]
    assert {j: v.tobytes() for j, v in nt.items()} == {
        j: m.targets(j, 25, count).tobytes() for j in m.neighbours
    }


def test_a_pickled_mission_keeps_its_values() -> None:
    m = mission_for(SCENARIO, 2)
    m.target_view(2, 40, H)
    m.offsets_view(40)  # fill the caches (a read-only mapping is not picklable itself)
    back = pickle.loads(pickle.dumps(m))
    assert back.target_view(2, 40, H).tobytes() == m.target_view(2, 40, H).tobytes()
    assert dict(back.offsets(40)).keys() == m.offsets(40).keys()
    replaced = dataclasses.replace(m, vid=2)
    assert replaced.offsets_view(40)[1].tobytes() == m.offsets_view(40)[1].tobytes()


def _capture(node: VehicleNode) -> list[Situation]:
    seen: list[Situation] = []
    step = node.controller.step

    def spy(x: np.ndarray, s: Situation) -> Decision:
        seen.append(s)
        return step(x, s)

    node.controller.step = spy  # type: ignore[method-assign]
    return seen


def test_the_situation_carries_the_mission_targets_and_offsets() -> None:
    """What control hands the controller, on both sides of the formation change at t = 2 s."""
    m = mission_for(SCENARIO, 1)
    node = VehicleNode(m, boot=1)
    seen = _capture(node)
    x = m.initial_state()
    count = H + m.controller.tail_length
    for k in range(0, 30):
        node.control(k, k * DT, x)
        s = seen[-1]
        assert s.k == k
        assert s.target.tobytes() == direct_targets(SCENARIO, 1, k, H).tobytes()
        assert list(s.offsets) == list(m.neighbours)
        assert list(s.neighbour_targets) == list(m.neighbours)
        for j in m.neighbours:
            assert s.offsets[j].tobytes() == direct_offset(SCENARIO, 1, j, k).tobytes()
            expected = direct_targets(SCENARIO, j, k, count).tobytes()
            assert s.neighbour_targets[j].tobytes() == expected


def test_telemetry_counters_keep_their_order() -> None:
    node = VehicleNode(mission_for(SCENARIO, 1), boot=1)
    x = node.mission.initial_state()
    out = node.control(0, 0.0, x)
    assert list(out.telemetry.counters) == ["sent", "received", "rejected", "lost_packets"]
    assert node.on_plan(Channel.FAST, 2, plan(0, 1, 0.0), 0.05)
    assert not node.on_plan(Channel.FAST, 2, plan(0, 1, 0.0), 0.06)  # duplicate
    assert not node.on_plan(Channel.FAST, 3, plan(0, 1, 0.0), 0.06)  # sender mismatch
    assert not node.on_plan(Channel.FAST, 2, plan(9, 9, 0.0), 0.06)  # future
    node.stalls = 2
    out = node.control(1, DT, x)
    t = out.telemetry
    assert t.counters == {
        "sent": 2,
        "received": 1,
        "rejected": 3,
        "lost_packets": 0,
        "stalls": 2,
        "rejected_duplicate": 1,
        "rejected_future": 1,
        "rejected_sender_mismatch": 1,
    }
    assert list(t.counters)[4:] == [
        "stalls",
        "rejected_duplicate",
        "rejected_future",
        "rejected_sender_mismatch",
    ]
    assert t.state.tobytes() == x.tobytes() and t.state is not x
    assert t.faulty_neighbours == () and t.lost_neighbours == ()


def test_freshest_prefers_the_fast_channel_on_a_tie() -> None:
    node = node_at(30)
    fast, slow = plan(29, 29, 29 * DT), plan(29, 29, 29 * DT)
    assert node.on_plan(Channel.SLOW, 2, slow, 30 * DT)
    assert node.on_plan(Channel.FAST, 2, fast, 30 * DT)
    held = node._freshest(2, 30)
    assert held is not None and held.step == 29 and held.states is fast.states
    assert node._freshest(2, 29) is None
    assert node._freshest(3, 30) is None


def test_the_controller_gets_each_plans_rate_limit_flag() -> None:
    """The plan's ``r`` flag goes to the controller with it (a faulty neighbour's plan made
    before its own detection is bounded by its reachable box, not by the 19f tube)."""
    seen = _capture(node := node_at(30))
    x = node.mission.initial_state()
    for flag, step in ((False, 29), (True, 30)):
        sent = replace(plan(step, step, step * DT), rate_limited=flag)
        assert node.on_plan(Channel.SLOW, 2, sent, step * DT + 0.01)
        node.control(step + 1, (step + 1) * DT, x)
        held = seen[-1].plans[2]
        assert held is not None and held.step == step and held.rate_limited is flag


def test_an_older_slow_plan_from_before_a_skipped_step_is_not_a_forgery() -> None:
    """The sender skipped a step (a late control loop) after step 15: its fast plan of step 20
    carries seq 19. Its slow plan of step 15, seq 15, arrives five steps late: older, with a
    larger ``seq - step`` than the held fast plan, as every honest older plan has. Accepted
    (it used to be rejected as FUTURE, once per late step: a CI flake)."""
    node = node_at(20)
    fast = replace(plan(20, 19, 20 * DT), seq=19)
    assert node.on_plan(Channel.FAST, 2, fast, 20 * DT + 0.01)
    slow = replace(plan(15, 15, 15 * DT), seq=15)
    assert node.on_plan(Channel.SLOW, 2, slow, 20 * DT + 0.02)
    assert node.rejected.total() == 0


def test_an_older_step_with_a_newer_seq_is_a_forgery() -> None:
    node = node_at(20)
    assert node.on_plan(Channel.FAST, 2, replace(plan(20, 19, 20 * DT), seq=19), 20 * DT + 0.01)
    forged = replace(plan(15, 15, 15 * DT), seq=2**40)
    assert not node.on_plan(Channel.SLOW, 2, forged, 20 * DT + 0.02)
    assert node.rejected == {"future": 1}


def test_the_second_copy_of_a_payload_takes_the_first_ones_decoded_plan() -> None:
    node = node_at(30)
    now = 30 * DT + 0.01
    payload = encode(plan(30, 30, 30 * DT))
    assert node.on_payload(Channel.FAST, 2, payload, now)
    assert node._decoded  # kept for its slow copy
    assert node.on_payload(Channel.SLOW, 2, bytes(bytearray(payload)), now + 0.45)
    assert not node._decoded  # taken
    fast, slow = node._plans[(2, Channel.FAST)], node._plans[(2, Channel.SLOW)]
    assert slow is fast  # the same immutable plan
    again = decode(payload)
    assert (again.sender, again.boot, again.seq, again.step, again.sent_at) == (
        slow.sender,
        slow.boot,
        slow.seq,
        slow.step,
        slow.sent_at,
    )
    assert np.array_equal(again.states, slow.states) and not slow.states.flags.writeable
    assert node.received == 2 and node.rejected.total() == 0
    # a third copy (a duplicate) is decoded again and judged like any other
    assert not node.on_payload(Channel.SLOW, 2, payload, now + 0.46)
    assert node.rejected == {"duplicate": 1}


def test_payloads_that_fail_decoding_are_rejected_every_time() -> None:
    node = node_at(30)
    for _ in range(2):
        assert not node.on_payload(Channel.FAST, 2, b"\xc1 not msgpack", 3.0)
        assert not node.on_payload(Channel.FAST, 2, encode(StopMsg("no plan")), 3.0)
    assert node.rejected == {"malformed": 2, "schema": 2}
    assert not node._decoded


def test_the_decoded_plans_kept_are_bounded() -> None:
    node = node_at(30)
    for seq in range(_DECODED_MAX + 10):
        p = replace(plan(30, 30, 30 * DT), seq=seq)
        node.on_payload(Channel.SLOW, 2, encode(p), 30 * DT)  # never a second copy
    assert len(node._decoded) == _DECODED_MAX
    assert min(m.seq for m in node._decoded.values()) == 10  # the oldest went first
