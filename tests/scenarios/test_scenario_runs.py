"""Every shipped scenario shows what its README says, in the simulated runner."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agents.dynamics import discretize
from agents.scenario import Scenario, load_scenario
from agents.tube import latch_offset, lost_reach
from bus.messages import VehicleMode
from orchestrator.metrics import detections, detector_series, distance_stats
from orchestrator.sim import RunRecord, run_sim

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def min_distance(record: RunRecord) -> float:
    return distance_stats(record.ids, record.positions, record.scenario.safety.d_min).min_distance


def rows_of(record: RunRecord, vid: int) -> Iterator[tuple[float, VehicleMode, str]]:
    for row, problem in zip(record.telemetry, record.problems, strict=True):
        if row.sender == vid:
            yield row.t, row.mode, problem


@pytest.fixture(scope="module")
def swap() -> Scenario:
    return load_scenario(SCENARIOS / "swap_crossing.toml")


def test_swap_crossing_is_safe_with_and_without_the_tube(swap: Scenario) -> None:
    """The crossing keeps d_min fault-free, with Algorithm 2, and with its tube ablated (rate
    limit, hardened rows and plans that end at rest then carry it); the tube keeps the wider
    berth around the faulty vehicle."""
    d_min = swap.safety.d_min
    no_tube = dataclasses.replace(
        swap, reconfiguration=dataclasses.replace(swap.reconfiguration, tube=False)
    )
    assert min_distance(run_sim(swap.without_faults())) >= d_min
    with_tube = min_distance(run_sim(swap.with_algorithm("reconfigurable")))
    ablated = min_distance(run_sim(no_tube.with_algorithm("reconfigurable")))
    assert with_tube >= d_min and ablated >= d_min
    assert with_tube > ablated + 1.0


@pytest.fixture(scope="module")
def hexagon() -> tuple[Scenario, RunRecord]:
    sc = load_scenario(SCENARIOS / "hexagon_recovery.toml")
    return sc, run_sim(sc)


def test_hexagon_has_six_vehicles_with_at_least_two_neighbours(
    hexagon: tuple[Scenario, RunRecord],
) -> None:
    sc, _ = hexagon
    assert len(sc.vehicle_ids) >= 6
    assert all(len(sc.neighbours(v)) >= 2 for v in sc.vehicle_ids)


def test_hexagon_stays_safe_and_detects_within_t_c_plus_one_step(
    hexagon: tuple[Scenario, RunRecord],
) -> None:
    sc, record = hexagon
    assert min_distance(record) >= sc.safety.d_min
    found = detections(sc, detector_series(record.telemetry))
    assert {d.vehicle for d in found} == {4, *sc.neighbours(4)}
    for d in found:
        assert d.latency_s is not None
        assert d.latency_s <= sc.channels.t_c + sc.timing.dt + 1e-9


def test_hexagon_recovers_to_problem_1_after_the_restore(
    hexagon: tuple[Scenario, RunRecord],
) -> None:
    sc, record = hexagon
    restore = next(ev.at for ev in sc.faults if ev.action.value == "restore")
    settle = restore + sc.reconfiguration.recovery_hold + sc.channels.t_c + 2 * sc.timing.dt
    for vid in sc.vehicle_ids:
        rows = list(rows_of(record, vid))
        involved = vid == 4 or vid in sc.neighbours(4)
        during = [p for t, _, p in rows if 1.5 <= t < restore]
        after = [(m, p) for t, m, p in rows if t >= settle]
        if involved:
            assert set(during) == {"P3"}, vid
        else:
            assert set(during) == {"P1"}, vid
        assert after and all(m == VehicleMode.NORMAL and p == "P1" for m, p in after), vid
        # no vehicle returns to normal before the hysteresis allows
        early = [p for t, _, p in rows if restore <= t < restore + sc.reconfiguration.recovery_hold]
        if involved:
            assert set(early) == {"P3"}, vid


@pytest.fixture(scope="module")
def lost() -> tuple[Scenario, RunRecord]:
    sc = load_scenario(SCENARIOS / "lost_neighbour.toml")
    return sc, run_sim(sc)


def test_lost_neighbour_is_declared_lost_and_brakes_and_nobody_collides(
    lost: tuple[Scenario, RunRecord],
) -> None:
    sc, record = lost
    stats = distance_stats(record.ids, record.positions, sc.safety.d_min)
    assert stats.min_distance >= sc.safety.d_min and stats.steps_below_d_min == 0
    fault_at = sc.faults[0].at
    silent = 3
    lost_after = sc.reconfiguration.lost_after
    # its last slow message was in flight for slow_latency after the fault
    deadline = fault_at + sc.channels.slow_latency + lost_after + 2 * sc.timing.dt
    for vid in sc.neighbours(silent):
        declared = [
            row.t for row in record.telemetry if row.sender == vid and silent in row.lost_neighbours
        ]
        assert declared and fault_at + lost_after < declared[0] <= deadline, vid
    # the silent vehicle latches the failsafe and comes to rest
    modes = [m for _, m, _ in rows_of(record, silent)]
    assert VehicleMode.FAILSAFE in modes
    first = modes.index(VehicleMode.FAILSAFE)
    assert all(m == VehicleMode.FAILSAFE for m in modes[first:])
    final = [row for row in record.telemetry if row.sender == silent][-1]
    assert abs(final.state[2]) < 1e-3 and abs(final.state[3]) < 1e-3


def test_lost_neighbour_survivors_latch_the_failsafe_and_come_to_rest(
    lost: tuple[Scenario, RunRecord],
) -> None:
    """The neighbours of the lost vehicle latch the failsafe QP as soon as they declare
    it lost, keep clear of its bounded tube and come to rest close to where they were (with the
    unbounded full-range tube they fled 7-9 m and 91 of their 120 QPs each fell back)."""
    sc, record = lost
    silent, dt = 3, sc.timing.dt
    survivors = [v for v in sc.vehicle_ids if v != silent]
    for vid in survivors:
        rows = [
            (row, p)
            for row, p in zip(record.telemetry, record.problems, strict=True)
            if row.sender == vid
        ]
        declared = next(i for i, (row, _) in enumerate(rows) if silent in row.lost_neighbours)
        assert rows[declared - 1][1] != "failsafe"
        assert all(p == "failsafe" and r.mode == VehicleMode.FAILSAFE for r, p in rows[declared:])
        # the failsafe QP solved every step: no fallback, no braking for want of a solution
        # (a retreat from the growing box is a solve: under 19f the brake is gradual)
        assert sum(p == "fallback" for _, p in rows) == 0, vid
        assert all(r.qp_status in ("solved", "solved:retreat") for r, _ in rows), vid
        final = rows[-1][0]
        assert np.hypot(*final.state[2:]) < 0.01, vid  # at rest
        two_s_ago = rows[-1 - round(2.0 / dt)][0]
        assert np.linalg.norm(final.state[:2] - two_s_ago.state[:2]) < 0.05, vid
        start = np.asarray(sc.vehicle_init(vid).position)
        # a short retreat (2.7 m measured: the silent neighbour's whole tube is kept for
        # max_age steps, until its plans count as stopped), no flight
        assert np.linalg.norm(final.state[:2] - start) < 3.5, vid


def test_lost_neighbour_latched_within_the_bound_its_neighbours_assume(
    lost: tuple[Scenario, RunRecord],
) -> None:
    """The silent vehicle latched by m + latch_offset (m: the stamp of its last plan the others
    hold) and never left the bounded tube (agents/tube.py: lost_reach) they kept clear of."""
    sc, record = lost
    silent = 3
    own = [row for row in record.telemetry if row.sender == silent]
    latched_at = next(row.step for row in own if row.mode == VehicleMode.FAILSAFE)
    model = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
    offset = latch_offset(sc.reconfiguration.lost_after, sc.timing.dt)
    for vid in sc.neighbours(silent):
        row = next(r for r in record.telemetry if r.sender == vid and silent in r.lost_neighbours)
        m = row.step - row.info_age[silent]
        assert latched_at <= m + offset, vid
        lo, hi = lost_reach(model, own[m].state, offset, len(own) - m)
        true = np.array([r.state[:2] for r in own[m:]])
        assert np.all(true >= lo[: len(true)] - 1e-9) and np.all(true <= hi[: len(true)] + 1e-9)
