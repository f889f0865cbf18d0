"""Both channels of one vehicle fail, in the simulated runner.

Defined behaviour: the vehicle hears nobody, declares its own fast channel failed, then every
neighbour lost, and latches the failsafe: it brakes (the contract its neighbours rely on). Each
neighbour declares it lost after ``lost_after`` and latches the failsafe QP (stop, keep clear of
the lost vehicle's bounded tube); vehicles further away keep flying. Nobody goes below d_min; the
latched vehicles come to rest; the latch is released only when the detector is normal again
(after the recovery hysteresis), and then they fly their formation again.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from agents.dynamics import discretize
from agents.scenario import FaultEvent, Scenario, load_scenario, parse_scenario
from agents.tube import latch_offset, lost_reach
from bus.messages import Channel, FaultAction, TelemetryMsg, VehicleMode
from orchestrator.metrics import distance_stats
from orchestrator.sim import RunRecord, run_sim
from tests import figures

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
FIGURE_TABLE = "both channels of one vehicle fail (sim, Algorithm 2)"
FIGURE_HEAD = (
    "run",
    "min distance m",
    "steps < d_min",
    "fallbacks",
    "braking steps (survivors)",
    "max survivor travel while latched m",
)


def both_channels_fail(
    scenario: Scenario, vid: int, at: float, restore: float | None = None
) -> Scenario:
    events = [FaultEvent(at, vid, ch, FaultAction.FAIL) for ch in (Channel.FAST, Channel.SLOW)]
    if restore is not None:
        events += [
            FaultEvent(restore, vid, ch, FaultAction.RESTORE) for ch in (Channel.FAST, Channel.SLOW)
        ]
    edited = dataclasses.replace(scenario, faults=tuple(events))
    return parse_scenario(edited.to_dict(), source=f"<{scenario.name}: {vid} silent>")


def rows_by_vehicle(record: RunRecord) -> dict[int, list[tuple[TelemetryMsg, str]]]:
    out: dict[int, list[tuple[TelemetryMsg, str]]] = {vid: [] for vid in record.ids}
    for row, problem in zip(record.telemetry, record.problems, strict=True):
        out[row.sender].append((row, problem))
    return out


def check_silent_run(
    name: str, sc: Scenario, silent: int, record: RunRecord, restored: bool
) -> dict[int, list[tuple[TelemetryMsg, str]]]:
    stats = distance_stats(record.ids, record.positions, sc.safety.d_min)
    assert stats.steps_below_d_min == 0 and stats.min_distance >= sc.safety.d_min
    by = rows_by_vehicle(record)
    neighbours = set(sc.neighbours(silent))
    model = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
    offset = latch_offset(sc.reconfiguration.lost_after, sc.timing.dt)
    own = [row for row, _ in by[silent]]
    latched_at = next(r.step for r in own if r.mode == VehicleMode.FAILSAFE)
    fallback = Counter[int]()
    for vid, rows in by.items():
        modes = [r.mode for r, _ in rows]
        fallback[vid] = sum(p == "fallback" for _, p in rows)
        if vid == silent or vid in neighbours:
            assert VehicleMode.FAILSAFE in modes, vid
            first = modes.index(VehicleMode.FAILSAFE)
            run = modes[first:]
            if not restored:
                assert all(m == VehicleMode.FAILSAFE for m in run), vid  # latched
                final = rows[-1][0]
                assert np.hypot(*final.state[2:]) < 0.01, vid
        else:
            assert VehicleMode.FAILSAFE not in modes, vid  # further away: keeps flying
        if vid in neighbours:
            # latched exactly when it declared the silent vehicle lost
            declared = next(i for i, (r, _) in enumerate(rows) if silent in r.lost_neighbours)
            assert (
                modes[declared] == VehicleMode.FAILSAFE
                and modes[declared - 1] != VehicleMode.FAILSAFE
            )
            row = rows[declared][0]
            m = row.step - row.info_age[silent]
            assert latched_at <= m + offset, vid  # the bound its tube assumes
            lo, hi = lost_reach(model, own[m].state, offset, len(own) - m)
            end = next(
                (
                    i
                    for i, (r, _) in enumerate(rows)
                    if i > declared and silent not in r.lost_neighbours
                ),
                len(rows),
            )
            true = np.array([r.state[:2] for r in own[m:end]])
            assert np.all(true >= lo[: len(true)] - 1e-9) and np.all(true <= hi[: len(true)] + 1e-9)
    assert sum(fallback.values()) == 0
    survivors = sorted(neighbours)
    # how far a survivor moved between its latch and its release (or the end): no flight
    disp = 0.0
    for v in survivors:
        modes = [r.mode for r, _ in by[v]]
        first = modes.index(VehicleMode.FAILSAFE)
        last = max(i for i, mode in enumerate(modes) if mode == VehicleMode.FAILSAFE)
        path = np.array([r.state[:2] for r, _ in by[v][first : last + 1]])
        disp = max(disp, float(np.max(np.linalg.norm(path - path[0], axis=1))))
    braking = sum(1 for v in survivors for r, _ in by[v] if r.qp_status.startswith("braking"))
    row = [f"{stats.min_distance:.3f}", str(stats.steps_below_d_min), str(sum(fallback.values()))]
    figures.record(FIGURE_TABLE, FIGURE_HEAD, [name, *row, str(braking), f"{disp:.2f}"])
    return by


def test_lost_neighbour_square() -> None:
    sc = load_scenario(SCENARIOS / "lost_neighbour.toml")
    check_silent_run("lost_neighbour (4, all linked)", sc, 3, run_sim(sc), restored=False)


@pytest.mark.parametrize(
    ("file", "silent"),
    [("paper_triangle.toml", 2), ("swap_crossing.toml", 2), ("hexagon_recovery.toml", 4)],
)
def test_one_vehicle_loses_both_channels(file: str, silent: int) -> None:
    sc = both_channels_fail(load_scenario(SCENARIOS / file), silent, 1.0)
    check_silent_run(f"{sc.name}, vehicle {silent} silent from 1 s", sc, silent, run_sim(sc), False)


def test_the_latch_is_released_after_the_hysteresis_and_the_fleet_flies_again() -> None:
    base = load_scenario(SCENARIOS / "lost_neighbour.toml")
    sc = both_channels_fail(
        dataclasses.replace(base, timing=dataclasses.replace(base.timing, duration=16.0)),
        3,
        1.0,
        restore=6.0,
    )
    record = run_sim(sc)
    by = check_silent_run("lost_neighbour, restored at 6 s (16 s)", sc, 3, record, restored=True)
    hold = sc.reconfiguration.recovery_hold
    for vid, rows in by.items():
        modes = [r.mode for r, _ in rows]
        times = [r.t for r, _ in rows]
        last = max(i for i, m in enumerate(modes) if m == VehicleMode.FAILSAFE)
        # never released before the channel was back and heard for the recovery hold
        assert times[last] >= 6.0 + hold - 1e-9, vid
        # released once: normal Problem 1 from then on, and the formation is reached again
        assert all(
            m == VehicleMode.NORMAL and p == "P1"
            for (_, p), m in zip(rows[last + 1 :], modes[last + 1 :], strict=True)
        ), vid
    final = record.positions[-1]
    slots = np.array([sc.slot(v, sc.timing.duration) for v in record.ids])
    error = (final - final.mean(axis=0)) - (slots - slots.mean(axis=0))
    assert float(np.max(np.linalg.norm(error, axis=1))) < 0.1
