"""Tests for the dashboard's fleet state (orchestrator/fleet_state.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agents.scenario import Scenario, load_scenario
from bus.messages import Channel, TelemetryMsg, VehicleMode
from orchestrator.fleet_state import EVENT_LOG_SIZE, SOLVE_WINDOW, FleetState, ProcessState

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="module")
def triangle() -> Scenario:
    return load_scenario(SCENARIOS / "paper_triangle.toml")


@pytest.fixture(scope="module")
def square() -> Scenario:
    return load_scenario(SCENARIOS / "lost_neighbour.toml")


@pytest.fixture(scope="module")
def hexagon() -> Scenario:
    return load_scenario(SCENARIOS / "hexagon_recovery.toml")


def tm(
    vid: int,
    step: int,
    pos: tuple[float, float],
    *,
    boot: int = 7,
    mode: VehicleMode = VehicleMode.NORMAL,
    vf: tuple[int, ...] = (),
    lost: tuple[int, ...] = (),
    fast_ok: bool = True,
    solve_ms: float = 1.0,
    dt: float = 0.1,
) -> TelemetryMsg:
    return TelemetryMsg(
        sender=vid,
        boot=boot,
        step=step,
        t=step * dt,
        state=np.array([pos[0], pos[1], 0.0, 0.0]),
        applied=np.zeros(2),
        mode=mode,
        faulty_neighbours=vf,
        lost_neighbours=lost,
        info_age={},
        solve_ms=solve_ms,
        qp_status="solved",
        fast_ok=fast_ok,
        slow_ok=True,
        deadline_misses=0,
        qp_failures=0,
    )


def texts(state: FleetState) -> list[str]:
    return [e.text for e in state.events]


def test_pairs_cover_all_pairs_with_links_flagged(triangle: Scenario, hexagon: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    assert sorted(s.pairs) == [(1, 2), (1, 3), (2, 3)]
    assert all(p.linked for p in s.pairs.values())
    assert s.pair(2, 1).key == "1-2"
    h = FleetState.from_scenario(hexagon)
    assert len(h.pairs) == 15
    linked = {k for k, p in h.pairs.items() if p.linked}
    assert linked == set(hexagon.edges)
    assert len(linked) == 9


def test_distances_and_minimum_so_far(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    s.on_telemetry(tm(1, 0, (0.0, 0.0)))
    assert s.pair(1, 2).distance is None  # vehicle 2 not heard yet
    s.on_telemetry(tm(2, 0, (10.0, 0.0)))
    s.on_telemetry(tm(3, 0, (5.0, 8.0)))
    assert s.pair(1, 2).distance == pytest.approx(10.0)
    assert s.pair(1, 3).distance == pytest.approx(math.hypot(5, 8))
    assert s.min_distance == pytest.approx(math.hypot(5, 8))
    assert s.min_pair == (1, 3)
    # Step 1: 1 and 2 close in to 6 m, 3 stays.
    s.on_telemetry(tm(1, 1, (2.0, 0.0)))
    # one step apart: current distance shown, but the minima only count same-step states
    assert s.pair(1, 2).distance == pytest.approx(8.0)
    assert s.pair(1, 2).min_distance == pytest.approx(10.0)
    s.on_telemetry(tm(2, 1, (8.0, 0.0)))
    assert s.pair(1, 2).distance == pytest.approx(6.0)
    assert s.pair(1, 2).min_distance == pytest.approx(6.0)
    assert s.pair(1, 2).min_t == pytest.approx(0.1)
    assert s.min_distance == pytest.approx(6.0)
    assert s.min_pair == (1, 2)
    assert s.min_t == pytest.approx(0.1)
    # They separate again: the minimum stays.
    s.on_telemetry(tm(1, 2, (0.0, 0.0)))
    s.on_telemetry(tm(2, 2, (10.0, 0.0)))
    assert s.pair(1, 2).distance == pytest.approx(10.0)
    assert s.pair(1, 2).min_distance == pytest.approx(6.0)
    assert s.min_distance == pytest.approx(6.0)
    assert s.t == pytest.approx(0.2)
    assert s.step == 2


def test_distance_unknown_when_steps_too_far_apart(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    s.on_telemetry(tm(3, 0, (5.0, 8.0)))
    for k in range(4):
        s.on_telemetry(tm(1, k, (0.0, 0.0)))
        s.on_telemetry(tm(2, k, (10.0, 0.0)))
    assert s.pair(1, 2).distance == pytest.approx(10.0)
    assert s.pair(1, 3).distance is None  # vehicle 3 silent since step 0
    assert s.pair(2, 3).distance is None


def test_desired_spacing_follows_the_formation(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    assert s.pair(1, 2).desired == pytest.approx(10.0)
    s.on_telemetry(tm(1, 25, (0.0, 0.0)))  # t = 2.5 s: the 5 m triangle
    assert s.pair(1, 2).desired == pytest.approx(5.0)
    assert s.pair(2, 3).desired == pytest.approx(5.0, abs=1e-5)


def test_unlinked_pairs_have_no_desired_spacing(hexagon: Scenario) -> None:
    s = FleetState.from_scenario(hexagon)
    assert any(not p.linked for p in s.pairs.values())
    for p in s.pairs.values():
        assert (p.desired is not None) == p.linked


def test_detections_and_recoveries_logged_from_vf_diffs(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    s.on_telemetry(tm(1, 0, (0, 0)))
    s.on_telemetry(tm(2, 0, (10, 0)))
    assert texts(s) == []
    s.on_telemetry(tm(1, 13, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(2,)))
    s.on_telemetry(tm(2, 13, (10, 0), mode=VehicleMode.FAULTY, vf=(1, 3), fast_ok=False))
    assert texts(s) == ["vehicle 1 detects vehicle 2 faulty", "vehicle 2: own fast channel failed"]
    assert s.events[0].format() == "t=1.30 s  vehicle 1 detects vehicle 2 faulty"
    assert s.events[0].kind == "detect"
    # no change -> no new event
    s.on_telemetry(tm(1, 14, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(2,)))
    assert len(s.events) == 2
    # recovery
    s.on_telemetry(tm(1, 70, (0, 0)))
    s.on_telemetry(tm(2, 70, (10, 0)))
    assert texts(s)[2:] == [
        "vehicle 1: vehicle 2 recovered",
        "vehicle 1 back to normal",
        "vehicle 2: own fast channel recovered",
        "vehicle 2 back to normal",
    ]
    assert {e.kind for e in list(s.events)[2:]} == {"recover"}
    assert all(e.t == pytest.approx(7.0) for e in list(s.events)[2:])


def test_a_neighbour_that_failed_while_the_vehicle_blamed_itself_is_reported_on_recovery(
    triangle: Scenario,
) -> None:
    # seen in a loaded CI run: vehicle 1's own fast channel timed out (a false alarm), vehicle 2
    # failed meanwhile, and the row of 1's recovery already holds 2 in V_F
    s = FleetState.from_scenario(triangle)
    s.on_telemetry(tm(1, 22, (0, 0)))
    s.on_telemetry(tm(1, 23, (0, 0), mode=VehicleMode.FAULTY, vf=(2, 3), fast_ok=False))
    s.on_telemetry(tm(1, 29, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(2,)))
    s.on_telemetry(tm(1, 30, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(2,)))
    assert texts(s) == [
        "vehicle 1: own fast channel failed",
        "vehicle 1: own fast channel recovered",
        "vehicle 1 detects vehicle 2 faulty",
    ]


def test_a_neighbour_still_faulty_after_an_own_fault_is_not_reported_again(
    triangle: Scenario,
) -> None:
    s = FleetState.from_scenario(triangle)
    s.on_telemetry(tm(1, 10, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(2,)))
    s.on_telemetry(tm(1, 11, (0, 0), mode=VehicleMode.FAULTY, vf=(2, 3), fast_ok=False))
    s.on_telemetry(tm(1, 12, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(2,)))
    s.on_telemetry(tm(1, 13, (0, 0)))
    assert texts(s) == [
        "vehicle 1 detects vehicle 2 faulty",
        "vehicle 1: own fast channel failed",
        "vehicle 1: own fast channel recovered",
        "vehicle 1: vehicle 2 recovered",
        "vehicle 1 back to normal",
    ]


def test_lost_failsafe_and_other_mode_changes_logged(square: Scenario) -> None:
    s = FleetState.from_scenario(square)
    s.on_telemetry(tm(3, 0, (8, 8)))
    s.on_telemetry(tm(1, 0, (0, 0)))
    s.on_telemetry(tm(1, 3, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(3,)))
    s.on_telemetry(tm(1, 16, (0, 0), mode=VehicleMode.LOST_NEIGHBOUR, vf=(3,), lost=(3,)))
    s.on_telemetry(tm(3, 3, (8, 8), mode=VehicleMode.FAULTY, vf=(1, 2, 4), fast_ok=False))
    s.on_telemetry(
        tm(3, 4, (8, 8), mode=VehicleMode.FAILSAFE, vf=(1, 2, 4), lost=(1, 2, 4), fast_ok=False)
    )
    assert texts(s) == [
        "vehicle 1 detects vehicle 3 faulty",
        "vehicle 1: vehicle 3 lost",
        "vehicle 3: own fast channel failed",
        "vehicle 3: vehicle 1 lost",
        "vehicle 3: vehicle 2 lost",
        "vehicle 3: vehicle 4 lost",
        "vehicle 3 failsafe: braking to rest",
    ]
    s.on_telemetry(tm(1, 30, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(3,)))
    assert texts(s)[-1] == "vehicle 1: vehicle 3 heard again"
    # a mode change with no membership change is logged as such
    s.on_telemetry(tm(1, 31, (0, 0), mode=VehicleMode.FAILSAFE, vf=(3,)))
    s.on_telemetry(tm(1, 32, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(3,)))
    assert texts(s)[-1] == "vehicle 1: mode failsafe -> neighbour_faulty"
    assert s.events[-1].kind == "mode"


def test_first_telemetry_is_diffed_with_a_normal_vehicle(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    s.on_telemetry(tm(1, 20, (0, 0), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(2,)))
    assert texts(s) == ["vehicle 1 detects vehicle 2 faulty"]
    s2 = FleetState.from_scenario(triangle)
    s2.on_telemetry(tm(1, 20, (0, 0)))
    assert texts(s2) == []


def test_old_boot_telemetry_ignored_after_a_new_boot(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    assert s.on_telemetry(tm(2, 10, (10, 0), boot=111, vf=(1,), mode=VehicleMode.NEIGHBOUR_FAULTY))
    # new boot (restarted at step 30): replaces the old one whatever the numbers
    assert s.on_telemetry(tm(2, 30, (12, 0), boot=5))
    assert s.vehicles[2].boot == 5
    assert "vehicle 2 restarted (new boot)" in texts(s)
    # the new boot is diffed with a fresh vehicle: no spurious "recovered"
    assert "vehicle 2: vehicle 1 recovered" not in texts(s)
    # a late message of the old boot, even with a newer step, is dropped and counted
    assert not s.on_telemetry(tm(2, 31, (99, 0), boot=111))
    assert not s.on_telemetry(tm(2, 32, (99, 0), boot=111))
    assert s.vehicles[2].old_boot_dropped == 2
    assert s.old_boot_dropped == 2
    latest = s.vehicles[2].telemetry
    assert latest is not None
    assert latest.boot == 5
    assert s.vehicles[2].position == (12.0, 0.0)
    # the current boot goes on
    assert s.on_telemetry(tm(2, 31, (13, 0), boot=5))
    assert s.vehicles[2].last_step == 31
    assert s.vehicles[2].boots_seen == 2


def test_stale_step_and_unknown_vehicle_dropped(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    assert s.on_telemetry(tm(1, 5, (0, 0)))
    assert not s.on_telemetry(tm(1, 5, (1, 0)))  # duplicate
    assert not s.on_telemetry(tm(1, 4, (1, 0)))  # reordered
    assert s.vehicles[1].stale_dropped == 2
    assert s.vehicles[1].last_step == 5
    assert not s.on_telemetry(tm(9, 5, (0, 0)))
    assert s.unknown_dropped == 1


def test_channel_state_set_and_logged(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    v = s.vehicles[2]
    assert not v.fast_failed and not v.slow_failed
    s.set_channel(2, Channel.FAST, True, 1.0)
    assert v.fast_failed and not v.slow_failed
    assert v.channel_failed(Channel.FAST)
    s.set_channel(2, Channel.SLOW, True, 1.5)
    s.set_channel(2, Channel.FAST, False, 6.0)
    assert not v.fast_failed and v.slow_failed
    assert [e.format() for e in s.events] == [
        "t=1.00 s  injected: vehicle 2 fast channel DOWN",
        "t=1.50 s  injected: vehicle 2 slow channel DOWN",
        "t=6.00 s  injected: vehicle 2 fast channel up",
    ]
    assert {e.kind for e in s.events} == {"inject"}


def test_process_state_and_running_on_new_boot(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    v = s.vehicles[3]

    def process() -> ProcessState:
        return v.process

    assert process() is ProcessState.STARTING
    s.set_process(3, ProcessState.STARTING, 0.0, "pid 42")
    assert texts(s) == ["vehicle 3 process starting (pid 42)"]
    s.on_telemetry(tm(3, 0, (5, 8), boot=1))
    assert process() is ProcessState.RUNNING
    s.set_process(3, ProcessState.KILLED, 2.0, "SIGKILL")
    assert (v.process, v.process_detail, v.process_since) == (ProcessState.KILLED, "SIGKILL", 2.0)
    s.on_telemetry(tm(3, 20, (5, 8), boot=1))  # in flight before the kill: accepted
    assert process() is ProcessState.KILLED
    s.set_process(3, ProcessState.RESTARTING, 2.5)
    s.on_telemetry(tm(3, 21, (5, 8), boot=1))  # still the old process
    assert process() is ProcessState.RESTARTING
    s.on_telemetry(tm(3, 30, (5, 8), boot=2))
    assert process() is ProcessState.RUNNING
    assert v.process_since == pytest.approx(3.0)
    s.set_process(3, ProcessState.EXITED, 12.0, "exit 0")
    assert texts(s)[-1] == "vehicle 3 process exited (exit 0)"


def test_rolling_solve_time_window(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    v = s.vehicles[1]
    assert v.solve_median is None and v.solve_p99 is None
    for k in range(SOLVE_WINDOW + 50):
        s.on_telemetry(tm(1, k, (0, 0), solve_ms=1000.0 if k < 50 else float(k % 10)))
    assert len(v.solve_window) == SOLVE_WINDOW  # the 50 slow early steps have left the window
    assert v.solve_median == pytest.approx(4.5)
    p99 = v.solve_p99
    assert p99 is not None and 8.9 <= p99 <= 9.0


def test_event_log_bounded_and_mode_counts(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    for n in range(EVENT_LOG_SIZE + 20):
        s.log(float(n), "info", f"event {n}")
    assert len(s.events) == EVENT_LOG_SIZE
    assert s.events[0].text == "event 20"
    assert s.mode_counts() == {}
    s.on_telemetry(tm(1, 0, (0, 0)))
    s.on_telemetry(tm(2, 0, (10, 0), mode=VehicleMode.FAULTY, vf=(1, 3), fast_ok=False))
    s.on_telemetry(tm(3, 0, (5, 8), mode=VehicleMode.NEIGHBOUR_FAULTY, vf=(2,)))
    assert s.mode_counts() == {
        VehicleMode.NORMAL: 1,
        VehicleMode.FAULTY: 1,
        VehicleMode.NEIGHBOUR_FAULTY: 1,
    }


def test_figures_stale_once_the_process_is_gone(triangle: Scenario) -> None:
    s = FleetState.from_scenario(triangle)
    last = triangle.steps - 1
    for vid in triangle.vehicle_ids:
        s.on_telemetry(tm(vid, 30 if vid == 1 else last, (float(vid), 0.0)))
        s.set_process(vid, ProcessState.RUNNING, 0.0)
    assert not any(s.figures_stale(v) for v in triangle.vehicle_ids)
    s.set_process(1, ProcessState.EXITED, 3.0, "code 1")  # before the last step
    s.set_process(2, ProcessState.KILLED, 3.0, "signal 9")
    s.set_process(3, ProcessState.EXITED, 12.0, "code 0")  # flew to the end
    assert [s.figures_stale(v) for v in (1, 2, 3)] == [True, True, False]
    s.set_process(2, ProcessState.RESTARTING, 4.0)
    assert s.figures_stale(2)  # the old boot's figures until the new boot reports
    s.on_telemetry(tm(2, 41, (2.0, 0.0), boot=8))
    assert s.vehicles[2].process == ProcessState.RUNNING and not s.figures_stale(2)
