"""Spoofing, at the node: messages forged on another vehicle's key are rejected by the
sender, boot and sequence checks, and change nothing.

* wrong sender field: SENDER_MISMATCH;
* right sender, fake boot, while the real boot still talks: BOOT_CONFLICT (the boot rule of
  ``agents/boots.py``: a different boot is adopted only after the adopted one has been silent on
  both channels for ``lost_after``), so a forger cannot displace a live vehicle; a restarted
  vehicle (silent that long) is adopted and its old boot is then OLD_BOOT;
* replayed seqs of the live boot: DUPLICATE (or STALE once older than ``max_age`` steps).

The closed-loop test flies ``paper_triangle`` in simulated time with a forger publishing on
vehicle 2's keys every step and checks that every vehicle's trajectory is bit-identical to the
clean run's, with every forged message counted under its reason.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.boots import boot_conflict
from agents.mission import channel_params, mission_for
from agents.scenario import Scenario, load_scenario
from agents.vehicle import VehicleNode
from bus.channel import DualChannel
from bus.codec import RejectReason, encode
from bus.keys import KeyBuilder
from bus.memory import InMemoryBus
from bus.messages import Channel, PlanMsg
from orchestrator.fault_player import ChannelChange, FaultPlayer, channel_command
from orchestrator.sim import run_sim

REPO = Path(__file__).resolve().parents[2]
SCENARIO = load_scenario(REPO / "scenarios" / "paper_triangle.toml")
H = SCENARIO.timing.horizon
DT = SCENARIO.timing.dt
LOST_AFTER = SCENARIO.reconfiguration.lost_after
MAX_AGE = SCENARIO.reconfiguration.max_age
REAL, FAKE, RESTARTED = 1000, 666, 2000


def plan(seq: int, step: int, boot: int = REAL, sender: int = 2, shift: float = 0.0) -> PlanMsg:
    states = np.tile([10.0 + shift, 0.0, 1.0, 0.0], (H + 1, 1))
    return PlanMsg(sender, boot, seq, step, step * DT, states, np.zeros((H, 2)))


def node_at(k: int) -> VehicleNode:
    node = VehicleNode(mission_for(SCENARIO, 1), boot=1)
    node._k = k
    return node


def feed(node: VehicleNode, msg: PlanMsg, now: float, channel: Channel = Channel.FAST) -> bool:
    node._k = max(node._k, round(now / DT))
    return node.on_payload(channel, 2, encode(msg), now)


# -- the rule itself ---------------------------------------------------------------------------


def test_boot_conflict_rule() -> None:
    assert not boot_conflict(None, None, 5, 1.0, LOST_AFTER)  # first boot heard: adopted
    assert not boot_conflict(5, 1.0, 5, 1.1, LOST_AFTER)  # the adopted boot itself
    assert boot_conflict(5, 1.0, 6, 1.0 + LOST_AFTER - 0.01, LOST_AFTER)  # still talking
    assert not boot_conflict(5, 1.0, 6, 1.0 + LOST_AFTER, LOST_AFTER)  # silent long enough
    assert not boot_conflict(5, 1.0, 6, 10.0, LOST_AFTER)


# -- at the node -------------------------------------------------------------------------------


def test_wrong_sender_field_is_rejected() -> None:
    node = node_at(10)
    assert not node.on_payload(Channel.FAST, 2, encode(plan(1, 10, sender=3)), 1.0)
    assert not node.on_payload(Channel.SLOW, 2, encode(plan(1, 10, sender=3)), 1.0)
    assert node.rejected == Counter({"sender_mismatch": 2})
    assert node._plans == {}


@pytest.mark.parametrize("channel", [Channel.FAST, Channel.SLOW])
def test_fake_boot_does_not_displace_a_live_vehicle(channel: Channel) -> None:
    node = node_at(10)
    assert feed(node, plan(1, 10), 1.0)
    # the forger interleaves with the real vehicle for 3 s, with seqs and steps ahead of it
    for i in range(1, 31):
        t = 1.0 + i * DT
        assert not feed(node, plan(100 + i, 10 + i + 1, boot=FAKE, shift=5.0), t, channel)
        assert feed(node, plan(1 + i, 10 + i), t), node.rejected
    assert node.rejected == Counter({"boot_conflict": 30})
    assert node._boots[2] == REAL
    assert all(p.boot == REAL for p in node._plans.values())
    assert node._retired.get(2, set()) == set()
    # the detector kept hearing the real vehicle only: not faulty, not lost
    det = node.detector.update(4.0)
    assert 2 not in det.faulty and 2 not in det.lost


def test_restarted_vehicle_is_adopted_after_the_silence_and_its_old_boot_retired() -> None:
    node = node_at(10)
    assert feed(node, plan(1, 10), 1.0)
    assert feed(node, plan(2, 11), 1.1)  # the last word of the old boot, at 1.1 s
    # the new boot speaks too early: rejected (not adopted) until 1.1 + lost_after
    early = 1.1 + LOST_AFTER - 0.1
    assert not feed(node, plan(1, round(early / DT), boot=RESTARTED), early)
    assert node.rejected == Counter({"boot_conflict": 1})
    on_time = 1.1 + LOST_AFTER
    assert feed(node, plan(2, round(on_time / DT), boot=RESTARTED), on_time)
    assert node._boots[2] == RESTARTED
    assert node._retired[2] == {REAL}
    # everything from the old boot is now rejected: replays and stragglers alike
    later = on_time + DT
    assert not feed(node, plan(3, round(later / DT)), later)
    assert not feed(node, plan(4, round(later / DT)), later, Channel.SLOW)
    assert node.rejected == Counter({"boot_conflict": 1, "old_boot": 2})
    # and the new boot's own sequence goes on
    assert feed(node, plan(3, round(later / DT) + 1, boot=RESTARTED), later + DT)


def test_replayed_seqs_are_rejected() -> None:
    node = node_at(20)
    captured = [plan(s, 20 + s) for s in range(1, 11)]  # steps 21..30
    for i, msg in enumerate(captured):
        assert feed(node, msg, 2.0 + i * DT)
        assert feed(node, msg, 2.0 + i * DT, Channel.SLOW)  # the same plan on the slow key
    # a replay of every captured plan, on both keys, right away
    for msg in captured:
        for ch in Channel:
            assert not feed(node, msg, 3.0, ch)
    assert node.rejected == Counter({"duplicate": 20})
    # much later the old plans are also beyond max_age: STALE comes first
    node._k = 21 + MAX_AGE + 5
    for msg in captured[:3]:
        assert not feed(node, msg, node._k * DT)
    assert node.rejected == Counter({"duplicate": 20, "stale": 3})
    assert all(p.seq == 10 for p in node._plans.values())


# -- closed loop in simulated time -------------------------------------------------------------


Forger = Callable[[int, dict[int, PlanMsg]], list[tuple[Channel, PlanMsg]]]


def fake_boot_forger(k: int, real: dict[int, PlanMsg]) -> list[tuple[Channel, PlanMsg]]:
    """Vehicle 2's real plan, 3 m closer to vehicle 1, under a fake boot with seqs ahead."""
    p = real[2]
    states = p.states.copy()
    states[:, 0] -= 3.0
    forged = PlanMsg(2, FAKE, p.seq + 50, p.step, p.sent_at, states, p.inputs)
    return [(Channel.FAST, forged), (Channel.SLOW, forged)]


def make_replay_forger() -> Forger:
    """Re-publish vehicle 2's plans of three steps ago (its live boot, old seqs)."""
    history: list[PlanMsg] = []

    def forger(k: int, real: dict[int, PlanMsg]) -> list[tuple[Channel, PlanMsg]]:
        history.append(real[2])
        if len(history) < 4:
            return []
        old = history[-4]
        return [(Channel.FAST, old), (Channel.SLOW, old)]

    return forger


def wrong_sender_forger(k: int, real: dict[int, PlanMsg]) -> list[tuple[Channel, PlanMsg]]:
    """Vehicle 3's real plan, published on vehicle 2's keys."""
    return [(Channel.FAST, real[3]), (Channel.SLOW, real[3])]


def fly_with_forger(
    scenario: Scenario,
    forger: Forger,
    until: int,
    faulty: dict[tuple[int, int], frozenset[int]] | None = None,
) -> tuple[np.ndarray, dict[int, Counter[str]], int]:
    """``orchestrator.sim.run_sim``'s loop (same order, same seeds) plus a forger that
    publishes on vehicle 2's keys after every step < ``until``. Returns the positions, each
    node's rejects and the number of forged messages published; fills ``faulty`` (if given)
    with each vehicle's ``V_F`` per ``(step, vehicle)``."""
    dt, ids = scenario.timing.dt, scenario.vehicle_ids
    keys = KeyBuilder(f"sim{scenario.seed}")
    bus = InMemoryBus()
    now = [0.0]
    fast, slow = channel_params(scenario)
    rngs = np.random.default_rng(scenario.seed).spawn(len(ids))
    channels: dict[int, DualChannel] = {}
    nodes: dict[int, VehicleNode] = {}
    states: dict[int, Any] = {}
    for n, vid in enumerate(ids):
        mission = mission_for(scenario, vid)
        channels[vid] = DualChannel(
            bus.transport(), keys, vid, mission.neighbours, fast, slow, lambda: now[0], rngs[n]
        )
        nodes[vid] = VehicleNode(mission, boot=1000 + vid)
        states[vid] = mission.initial_state()
    evil = bus.transport()
    positions = np.empty((scenario.steps + 1, len(ids), 2))
    script = FaultPlayer.of(scenario)
    forged = 0
    for k in range(scenario.steps):
        now[0] = k * dt
        for action in script.at_step(k):
            if isinstance(action, ChannelChange):
                channels[action.vehicle].apply(channel_command(action))
        for n, vid in enumerate(ids):
            positions[k, n] = states[vid][:2]
            for rx in channels[vid].poll():
                nodes[vid].on_payload(rx.channel, rx.sender, rx.payload, rx.released_at)
        outputs = {vid: nodes[vid].control(k, now[0], states[vid]) for vid in ids}
        if faulty is not None:
            faulty.update({(k, v): o.detector.faulty for v, o in outputs.items()})
        for vid in ids:
            channels[vid].send(encode(outputs[vid].plan))
            states[vid] = nodes[vid].mission.model.step(states[vid], outputs[vid].decision.applied)
        if 3 <= k < until:
            for ch, msg in forger(k, {v: o.plan for v, o in outputs.items()}):
                evil.publish(keys.plan(2, ch), encode(msg))
                forged += 1
    for n, vid in enumerate(ids):
        positions[scenario.steps, n] = states[vid][:2]
    return positions, {v: nodes[v].rejected for v in ids}, forged


def _min_distance(positions: np.ndarray) -> float:
    n = positions.shape[1]
    return min(
        float(np.linalg.norm(positions[:, a] - positions[:, b], axis=1).min())
        for a in range(n)
        for b in range(a + 1, n)
    )


@pytest.mark.parametrize(
    ("name", "make", "reason", "faults"),
    [
        ("fake-boot", lambda: fake_boot_forger, RejectReason.BOOT_CONFLICT, False),
        ("fake-boot", lambda: fake_boot_forger, RejectReason.BOOT_CONFLICT, True),
        ("wrong-sender", lambda: wrong_sender_forger, RejectReason.SENDER_MISMATCH, False),
        ("wrong-sender", lambda: wrong_sender_forger, RejectReason.SENDER_MISMATCH, True),
        ("replay", make_replay_forger, RejectReason.DUPLICATE, False),
    ],
    ids=[
        "fake-boot",
        "fake-boot-paper-fault",
        "wrong-sender",
        "wrong-sender-paper-fault",
        "replay",
    ],
)
def test_forger_changes_nothing_in_closed_loop(
    name: str, make: Callable[[], Forger], reason: RejectReason, faults: bool
) -> None:
    scenario = SCENARIO if faults else SCENARIO.without_faults()
    clean = run_sim(scenario)
    until = scenario.steps - 10  # every forged message is released and counted before the end
    positions, rejected, forged = fly_with_forger(scenario, make(), until)
    assert np.array_equal(positions, clean.positions), "a forged message changed a trajectory"
    assert clean.messages["rejected"] == 0
    # vehicle 2's neighbours (1 and 3) got every forged message and rejected each once
    assert rejected[2] == Counter()
    for vid in (1, 3):
        assert rejected[vid] == Counter({reason.value: forged}), (vid, rejected[vid])
    print(
        f"\n[spoof sim] {name} faults={faults}: {forged} forged messages on vehicle 2's keys,"
        f" rejected {reason.value} x{forged} at each of vehicles 1 and 3, trajectories identical"
    )


def test_replay_onto_a_failed_fast_key_cannot_hide_the_fault() -> None:
    """While vehicle 2's fast channel is failed, its real fast messages never reach anyone, so a
    replay of its own (authentic) plans of 3 steps ago on its fast key carries seqs never seen
    on that channel. Accepted as data (they are authentic), they are no evidence of a working
    fast link: their content is older than ``t_c``, so they do not refresh the fast timer and
    the neighbours detect the fault exactly as without the replay (the detector's freshness
    rule). A relay of fresh plans would be a working link, which is what it would then be."""
    clean = run_sim(SCENARIO)
    faulty: dict[tuple[int, int], frozenset[int]] = {}
    positions, rejected, forged = fly_with_forger(
        SCENARIO, make_replay_forger(), SCENARIO.steps, faulty
    )
    d_clean, d_replay = _min_distance(clean.positions), _min_distance(positions)
    clean_faulty = {
        (int(m.step), m.sender): frozenset(m.faulty_neighbours) for m in clean.telemetry
    }
    differ = sorted(key for key in clean_faulty if faulty[key] != clean_faulty[key])
    first = min(k for (k, v), f in faulty.items() if v == 1 and 2 in f)
    print(
        f"\n[spoof sim] replay on failed fast key: {forged} forged, rejected {dict(rejected)},"
        f" vehicle 1 puts 2 in V_F at step {first} as without the replay ({len(differ)} of"
        f" {len(clean_faulty)} (step, vehicle) V_F sets differ); min distance {d_clean:.3f} m"
        f" clean -> {d_replay:.3f} m with the replay (d_min {SCENARIO.safety.d_min} m)"
    )
    assert differ == []
    assert d_replay >= SCENARIO.safety.d_min


def test_a_forged_seq_far_ahead_cannot_block_the_real_plans() -> None:
    """Within a boot ``seq - step`` never increases; a plan with the live boot and a huge seq
    is rejected instead of making every later real plan look like a replay."""
    node = node_at(20)
    assert feed(node, plan(1, 21), 2.1)
    assert not feed(node, plan(2**53 - 1, 22), 2.2)  # forged: live boot, seq far ahead
    assert node.rejected == Counter({"future": 1})
    for s in range(2, 6):  # the real plans keep being accepted
        assert feed(node, plan(s, 20 + s), 2.0 + s * DT)
    assert node._plans[(2, Channel.FAST)].seq == 5
