"""Every shipped scenario shows what its README says, in the simulated runner."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import pytest

from bus.messages import VehicleMode
from orchestrator.metrics import detections, detector_series, distance_stats
from orchestrator.scenario import Scenario, load_scenario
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


def test_swap_crossing_the_tube_is_what_keeps_algorithm_2_safe(swap: Scenario) -> None:
    d_min = swap.safety.d_min
    no_tube = dataclasses.replace(
        swap, reconfiguration=dataclasses.replace(swap.reconfiguration, tube=False)
    )
    assert min_distance(run_sim(swap.without_faults())) >= d_min
    assert min_distance(run_sim(swap.with_algorithm("naive"))) < d_min
    assert min_distance(run_sim(swap.with_algorithm("reconfigurable"))) >= d_min
    assert min_distance(run_sim(no_tube.with_algorithm("reconfigurable"))) < d_min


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
    assert min_distance(record) >= sc.safety.d_min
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
