"""Process faults without processes: the scenario loader, the actuator's watchdog, the
node's stall rule, the orchestrator's ground truth for a dead vehicle, and kill / hang /
stop-cont / restart in the deterministic simulated runner (fast, exact)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from agents.actuator import Actuator
from agents.dynamics import braking_input, discretize
from agents.mission import mission_for
from agents.runtime import initial_state_at
from agents.scenario import (
    ProcessAction,
    ProcessFault,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
)
from agents.vehicle import VehicleNode
from bus.codec import decode, encode
from bus.messages import Channel, HangCmd, PlanMsg, VehicleMode
from orchestrator.live_record import ground_truth
from orchestrator.results import summarize
from orchestrator.sim import RunRecord, run_sim
from tests.reliability.process_fault_tools import SCENARIOS

BASE = SCENARIOS / "process_kill_restart.toml"
EPS = 1e-9


def _base() -> Scenario:
    return load_scenario(BASE).without_faults()


def _with(*faults: tuple[float, int, str], duration: float = 8.0) -> Scenario:
    sc = _base()
    return replace(
        sc,
        timing=replace(sc.timing, duration=duration),
        process_faults=tuple(ProcessFault(at, v, ProcessAction(a)) for at, v, a in faults),
    )


def _rows(record: RunRecord, vid: int) -> list[Any]:
    return sorted((m for m in record.telemetry if m.sender == vid), key=lambda m: m.step)


# ------------------------------------------------------------------ loader


def _parse(faults: list[dict[str, Any]]) -> Scenario:
    data = _base().to_dict()
    data["faults"] = faults
    return parse_scenario(data)


def test_process_faults_parse_and_round_trip() -> None:
    sc = _parse(
        [
            {"at": 1.0, "vehicle": 2, "channel": "fast", "action": "fail"},
            {"at": 2.0, "vehicle": 1, "action": "stop"},
            {"at": 2.5, "vehicle": 2, "action": "kill"},
            {"at": 3.0, "vehicle": 1, "action": "cont"},
            {"at": 3.0, "vehicle": 2, "action": "restart"},
            {"at": 4.0, "vehicle": 3, "action": "hang"},
        ]
    )
    assert [f.action.value for f in sc.process_faults] == [
        "stop",
        "kill",
        "cont",
        "restart",
        "hang",
    ]
    assert [f.channel for f in sc.faults] == [Channel.FAST]
    assert parse_scenario(sc.to_dict()) == sc
    assert sc.without_faults().process_faults == ()
    for name in ("process_kill_restart", "process_stop", "process_hang", "process_shutdown"):
        load_scenario(SCENARIOS / f"{name}.toml")


@pytest.mark.parametrize(
    ("faults", "path", "reason"),
    [
        (
            [{"at": 1.0, "vehicle": 2, "channel": "fast", "action": "kill"}],
            "faults[0].channel",
            'not allowed with action = "kill"',
        ),
        ([{"at": 1.0, "vehicle": 2, "action": "fail"}], "faults[0].channel", "missing required"),
        (
            [{"at": 1.0, "vehicle": 2, "action": "reboot"}],
            "faults[0].action",
            '"kill", "stop", "cont", "hang", "restart"',
        ),
        ([{"at": 1.0, "vehicle": 2, "action": "cont"}], "faults[0].action", "stopped"),
        ([{"at": 1.0, "vehicle": 2, "action": "restart"}], "faults[0].action", "dead at"),
        (
            [
                {"at": 2.0, "vehicle": 2, "action": "kill"},
                {"at": 1.0, "vehicle": 2, "action": "kill"},
            ],
            "faults[0].action",  # time order: the second entry happens first
            "dead then",
        ),
        ([{"at": 1.0, "vehicle": 7, "action": "kill"}], "faults[0].vehicle", "not defined"),
        ([{"at": 99.0, "vehicle": 2, "action": "kill"}], "faults[0].at", "timing.duration"),
        (
            [{"at": 1.0, "vehicle": 2, "action": "kill", "loss": 0.1}],
            "faults[0].loss",
            'only allowed with action = "degrade" (got action "kill")',
        ),
    ],
)
def test_process_faults_rejected(faults: list[dict[str, Any]], path: str, reason: str) -> None:
    with pytest.raises(ScenarioError) as info:
        _parse(faults)
    assert info.value.path == path and reason in info.value.reason, str(info.value)


def test_hang_command_round_trips() -> None:
    assert decode(encode(HangCmd(3))) == HangCmd(3)


# ------------------------------------------------------------------ actuator watchdog


def test_watchdog_holds_one_step_then_brakes_until_a_fresh_command() -> None:
    sc = _base()
    model = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
    act = Actuator(model)
    x = np.array([0.0, 0.0, 2.0, -1.0])
    plan = np.arange(40.0).reshape(20, 2) * 0.01
    u, src = act.input_for(0, x)  # never commanded: brake
    assert src == "brake" and act.brake_from == 0
    act.command(5, plan)
    assert act.input_for(5, x)[1] == "command" and not act.braking
    u, src = act.input_for(6, x)  # the control loop missed step 6: the plan's next input
    assert src == "hold" and np.array_equal(u, plan[1])
    u, src = act.input_for(7, x)  # two steps without a fresh command: brake
    assert src == "brake" and act.brake_from == 7
    np.testing.assert_array_equal(u, braking_input(model, x[2:]))
    assert act.input_for(8, x)[1] == "brake" and act.brake_from == 7
    act.command(9, plan)
    assert act.input_for(9, x)[1] == "command" and not act.braking
    act.command(4, plan)  # an older plan never replaces a newer one
    assert act.command_step == 9
    assert act.watchdog_steps == 4 and act.brake_steps == 3


# ------------------------------------------------------------------ node stall rule


def _plan(sc: Scenario, sender: int, seq: int, step: int, sent_at: float) -> PlanMsg:
    """A plan of ``sender`` hovering where it starts."""
    x = mission_for(sc, sender).initial_state()
    x[2:] = 0.0
    H = sc.timing.horizon
    return PlanMsg(
        sender=sender,
        boot=7,
        seq=seq,
        step=step,
        sent_at=sent_at,
        states=np.tile(x, (H + 1, 1)),
        inputs=np.zeros((H, 2)),
    )


def test_a_stall_latches_the_failsafe_and_rejects_what_queued_up() -> None:
    sc = _base()
    m = mission_for(sc, 1)
    node = VehicleNode(m, boot=1)
    dt = sc.timing.dt
    x = m.initial_state()
    x[2:] = 0.0
    base = 100  # a real sender's seq runs one per step: seq - step stays constant
    for k in range(5):  # normal steps, plans from both neighbours
        for j in m.neighbours:
            node.on_plan(Channel.FAST, j, _plan(sc, j, base + k - 1, k - 1, (k - 1) * dt), k * dt)
        out = node.control(k, k * dt, x)
    assert out.telemetry.mode == VehicleMode.NORMAL
    k = 35  # the host stalled 3 s
    assert node.begin_step(k, k * dt) and node.stalls == 1
    for j in m.neighbours:  # the queue: plans sent during the stall, and one fresh plan
        for old in range(20, k):
            assert not node.on_plan(
                Channel.FAST, j, _plan(sc, j, base + old, old, old * dt), k * dt
            )
    out = node.control(k, k * dt, x)
    assert out.decision.problem.value == "failsafe" and out.telemetry.mode == VehicleMode.FAILSAFE
    assert out.telemetry.info_age == {}  # the plans held before the stall were dropped
    assert out.detector.own_fast_failed
    assert node.rejected["stale"] == 2 * 15
    # fresh fast plans flow: back to normal after the detector's hysteresis
    normal_at = None
    for k in range(36, 50):
        for j in m.neighbours:
            fresh = _plan(sc, j, base + k - 1, k - 1, (k - 1) * dt + 1e-3)
            node.on_plan(Channel.FAST, j, fresh, k * dt)
        out = node.control(k, k * dt, x)
        assert all(a <= sc.reconfiguration.max_age for a in out.telemetry.info_age.values())
        if out.telemetry.mode == VehicleMode.NORMAL:
            normal_at = k
            break
    assert normal_at is not None
    assert (normal_at - 35) * dt <= sc.reconfiguration.recovery_hold + 4 * sc.channels.t_c


# ------------------------------------------------------------------ ground truth of the live run


def test_ground_truth_coasts_a_dead_vehicle_with_zero_input() -> None:
    sc = _base()
    model = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
    x1 = np.array([1.0, 2.0, 1.0, -2.0])
    reported = {(1, k): x1 for k in range(2, 4)} | {(2, k): np.zeros(4) for k in range(6)}
    reported[(1, 5)] = np.array([9.0, 9.0, 0.0, 0.0])  # restarted there
    pos = ground_truth((1, 2, 3), 6, reported, model.A)
    assert np.array_equal(pos[0, 0], x1[:2]) and np.array_equal(pos[1, 0], x1[:2])  # before
    np.testing.assert_allclose(pos[4, 0], (model.A @ x1)[:2])  # dead: coasting, not frozen
    assert not np.allclose(pos[4, 0], x1[:2])
    np.testing.assert_array_equal(pos[5, 0], [9.0, 9.0])
    assert np.isnan(pos[:, 2]).all()  # never reported
    np.testing.assert_allclose(
        initial_state_at(model, x1, 3, 5), model.A @ (model.A @ x1), atol=0.0
    )


# ------------------------------------------------------------------ the simulated runner


def _detect_step(record: RunRecord, observer: int, suspect: int, after: int) -> int:
    for m in _rows(record, observer):
        if m.step >= after and suspect in m.faulty_neighbours:
            return int(m.step)
    raise AssertionError(f"{observer} never detects {suspect}")


def _lost_step(record: RunRecord, observer: int, suspect: int, after: int) -> int:
    for m in _rows(record, observer):
        if m.step >= after and suspect in m.lost_neighbours:
            return int(m.step)
    raise AssertionError(f"{observer} never declares {suspect} lost")


def test_sim_kill_coasts_the_dead_vehicle_and_the_neighbours_detect_it() -> None:
    sc = _with((4.0, 2, "kill"))
    record = run_sim(sc)
    t_c, dt = sc.channels.t_c, sc.timing.dt
    k_kill = sc.first_step_at(4.0)
    rows = _rows(record, 2)
    assert rows[-1].step == k_kill - 1  # nothing after its death
    model = mission_for(sc, 2).model
    last = rows[-1]
    x = model.step(np.asarray(last.state), np.asarray(last.applied))
    for k in range(k_kill, sc.steps):  # motors off: zero input from its last applied step
        np.testing.assert_allclose(record.positions[k, 1], x[:2], atol=1e-12)
        x = model.A @ x
    for j in (1, 3):
        lat = (_detect_step(record, j, 2, k_kill) - k_kill) * dt
        assert lat <= t_c + dt + EPS, (j, lat)
        # its token is withdrawn with its socket: lost at the first step after the kill
        assert _lost_step(record, j, 2, k_kill) == k_kill, j
    s = summarize(record)
    assert s["min_distance_pairs"]["1-3"] >= sc.safety.d_min
    assert summarize(run_sim(sc)) == s  # deterministic
    print(
        f"\n[sim kill] detection {(_detect_step(record, 1, 2, k_kill) - k_kill) * dt:.2f} s,"
        f" survivors 1-3 {s['min_distance_pairs']['1-3']} m, all {s['min_distance_pairs']}"
    )


def test_sim_kill_during_the_closing_manoeuvre_keeps_the_survivors_apart() -> None:
    """A vehicle killed 0.5 s into the closing manoeuvre: its neighbours see its token go and
    treat it as lost at once (full-range tube), instead of as a rate-limited faulty neighbour for
    ``lost_after`` (which once squeezed the survivors to 4.000001 m)."""
    sc = _with((2.5, 2, "kill"))
    s = summarize(run_sim(sc))
    print(f"\n[sim kill at 2.5 s] survivors 1-3 {s['min_distance_pairs']['1-3']} m")
    assert s["min_distance_pairs"]["1-3"] >= sc.safety.d_min


def test_sim_hang_brakes_within_two_steps() -> None:
    sc = _with((2.0, 3, "hang"))
    record = run_sim(sc)
    k_hang = sc.first_step_at(2.0)
    rows = _rows(record, 3)
    assert [m.step for m in rows] == list(range(sc.steps))  # the actuator reports every step
    wd = [m for m in rows if m.problem == "watchdog"]
    assert wd[0].step == k_hang and wd[0].qp_status == "watchdog:hold"
    assert all(m.qp_status == "watchdog:brake" for m in wd[1:])
    assert wd[1].step == k_hang + 1 and wd[-1].counters["watchdog_brake_from"] == k_hang + 1
    assert all(m.mode == VehicleMode.FAILSAFE for m in wd[1:])
    assert abs(wd[-1].state[2]) < 1e-9 and abs(wd[-1].state[3]) < 1e-9  # at rest
    for j in (1, 2):
        assert (_detect_step(record, j, 3, k_hang) - k_hang) * sc.timing.dt <= (
            sc.channels.t_c + sc.timing.dt + EPS
        )


def test_sim_stop_cont_failsafe_first_then_normal() -> None:
    sc = _with((2.0, 1, "stop"), (4.0, 1, "cont"))
    record = run_sim(sc)
    k_cont = sc.first_step_at(4.0)
    rows = _rows(record, 1)
    assert [m.step for m in rows] == list(range(sc.steps))
    after = [m for m in rows if m.step >= k_cont]
    assert after[0].problem == "failsafe" and after[0].counters["stalls"] == 1
    normal = next(m for m in after if m.mode == VehicleMode.NORMAL)
    recovery = (normal.step - k_cont) * sc.timing.dt
    assert recovery <= sc.reconfiguration.recovery_hold + 4 * sc.channels.t_c
    assert all(m.mode == VehicleMode.FAILSAFE for m in after if m.step < normal.step)
    max_age = sc.reconfiguration.max_age
    assert all(a <= max_age for m in after for a in m.info_age.values())
    assert record.rejected_by_reason.get("stale", 0) > 0
    print(f"\n[sim stop] back to normal {recovery:.2f} s after the resume")


def test_sim_restart_gets_a_new_boot_that_the_neighbours_adopt() -> None:
    sc = _with((4.0, 2, "kill"), (4.5, 2, "restart"), duration=10.0)
    record = run_sim(sc)
    rows = _rows(record, 2)
    boots = list(dict.fromkeys(m.boot for m in rows))
    assert len(boots) == 2
    first_new = next(m for m in rows if m.boot == boots[1])
    assert first_new.step == sc.first_step_at(4.5)
    for j in (1, 3):
        later = [m for m in _rows(record, j) if m.step > first_new.step + 25]
        assert later and all(2 not in m.faulty_neighbours for m in later[-5:])
    # until the old boot has been silent for lost_after, the new one is a boot conflict
    assert record.rejected_by_reason.get("boot_conflict", 0) > 0
    assert summarize(record)["min_distance"] >= sc.safety.d_min
