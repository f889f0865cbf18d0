"""Link faults beyond the paper, in the simulated runner: duplicates and reordering,
a flapping fast channel, loss and delay sweeps. Every test prints its figure (run with ``-s``);
the assertions are about safety, exact counts and memory, never about wall-clock time.

The ``long`` variants (``make test-long``) repeat the sweeps with 200 seeds per point.
"""

from __future__ import annotations

import gc
import json
import math
import tracemalloc
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.fault_detector import SEQ_WINDOW, DetectorParams, FaultDetector
from agents.mission import mission_for
from agents.scenario import (
    Algorithm,
    FaultEvent,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
)
from agents.vehicle import StepOutput, VehicleNode
from bus.codec import RejectReason
from bus.messages import Channel, FaultAction, PlanMsg, VehicleMode
from orchestrator.cli import main as fleet_main
from orchestrator.fault_player import ChannelChange, FaultPlayer, channel_command
from orchestrator.results import summarize
from orchestrator.sim import run_sim
from tests.reliability.link_fault_tools import (
    AlarmCounts,
    Captured,
    below_d_min,
    degrade_all,
    expected_link_alarms,
    flapping_script,
    hysteresis_prediction,
    losses_to_alarm,
    messages_to_recover,
    min_distance,
    naive_link_alarm_rate,
    run_instrumented,
    validated,
    with_duration,
    with_fast_loss,
)

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "scenarios" / "paper_triangle.toml"
FAST, SLOW = Channel.FAST, Channel.SLOW
BOTH = (FAST, SLOW)
LOSS_RATES = (0.01, 0.05, 0.2)
DELAY_STEPS = (0, 1, 2, 3, 4, 5)
GC_EVERY = 20  # steps, full collections in the memory test


@pytest.fixture(scope="module")
def paper() -> Scenario:
    sc = load_scenario(PAPER)
    assert sc.algorithm is Algorithm.RECONFIGURABLE
    return sc


def table(title: str, header: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
    print(f"\n{title}")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(str(c) for c in row) + " |")


# -- the scenario's degrade action -----------------------------------------------------------------


def test_degrade_takes_duplicate_and_reorder(paper: Scenario) -> None:
    data = paper.to_dict()
    data["faults"] = [
        *data["faults"],
        {"at": 2.0, "vehicle": 1, "channel": "fast", "action": "degrade", "duplicate": 0.1},
        {"at": 2.0, "vehicle": 1, "channel": "slow", "action": "degrade", "reorder": 1.0},
    ]
    sc = parse_scenario(data)
    dup, ro = sc.faults[1], sc.faults[2]
    assert (dup.duplicate, dup.reorder, dup.latency, dup.loss) == (0.1, None, None, None)
    assert (ro.duplicate, ro.reorder) == (None, 1.0)
    commands = [
        channel_command(a) for a in FaultPlayer.of(sc).at_time(2.0) if isinstance(a, ChannelChange)
    ]
    assert commands[2].reorder == 1.0 and commands[1].duplicate == 0.1
    assert parse_scenario(sc.to_dict()) == sc


@pytest.mark.parametrize(
    ("entry", "path", "reason"),
    [
        (
            {"action": "degrade", "duplicate": 1.5},
            "faults[1].duplicate",
            "must be in [0, 1] (got 1.5)",
        ),
        (
            {"action": "degrade", "duplicate": -0.1},
            "faults[1].duplicate",
            "must be in [0, 1] (got -0.1)",
        ),
        ({"action": "degrade", "reorder": 2}, "faults[1].reorder", "must be in [0, 1] (got 2)"),
        ({"action": "degrade", "reorder": "often"}, "faults[1].reorder", "must be a number"),
        ({"action": "fail", "duplicate": 0.1}, "faults[1].duplicate", "only allowed with"),
        ({"action": "restore", "reorder": 0.1}, "faults[1].reorder", "only allowed with"),
        ({"action": "degrade"}, "faults[1]", "needs at least one of latency, loss, duplicate"),
    ],
)
def test_degrade_rejects_bad_duplicate_and_reorder(
    paper: Scenario, entry: dict[str, object], path: str, reason: str
) -> None:
    data = paper.to_dict()
    data["faults"] = [*data["faults"], {"at": 2.0, "vehicle": 1, "channel": "fast", **entry}]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    assert info.value.path == path
    assert reason in info.value.reason


# -- receiver semantics: duplicates vs late (reordered) messages ---------------------------------


@settings(max_examples=200, deadline=None)
@given(
    order=st.lists(st.integers(1, 40), min_size=1, max_size=120),
)
def test_detector_tells_duplicates_from_late_messages(order: list[int]) -> None:
    """Whatever order seqs arrive in (repeats allowed): the first arrival of a seq above every
    earlier one is accepted, the first arrival of a seq below the newest is late, every repeat
    is a duplicate; the counters equal those exact counts; lost packets are the seqs skipped
    that never arrived."""
    det = FaultDetector(1, [2, 3], DetectorParams(t_c=0.25, recovery_hold=0.5, lost_after=1.5), 0.0)
    seen: set[int] = set()
    newest = 0
    dup = late = 0
    for i, seq in enumerate(order):
        r = det.heard(2, FAST, boot=9, seq=seq, now=0.001 * i)
        if seq in seen:
            assert r.duplicate and not r.accepted and not r.late
            dup += 1
        elif seq < newest:
            assert r.late and not r.accepted and not r.duplicate
            late += 1
        else:
            assert r.accepted and not r.late and not r.duplicate
            assert r.gap == (seq - newest - 1 if newest else 0)
        seen.add(seq)
        newest = max(newest, seq)
    s = det.update(0.2)
    assert (s.duplicates, s.late) == (dup, late)
    first = order[0]
    never = [q for q in range(first + 1, newest) if q not in seen]
    assert s.lost_packets[(2, FAST)] == len(never)
    assert max(order) - min(order) < SEQ_WINDOW  # the window covers every case drawn here


def test_older_than_the_window_is_late_not_duplicate() -> None:
    det = FaultDetector(1, [2, 3], DetectorParams(t_c=0.25, recovery_hold=0.5, lost_after=1.5), 0.0)
    for seq in range(1, SEQ_WINDOW + 11):
        det.heard(2, FAST, boot=1, seq=seq, now=0.0)
    r = det.heard(2, FAST, boot=1, seq=5, now=0.0)  # seen, but fell out of the window
    assert r.late and not r.duplicate and not r.accepted


def _plan(sender: int, boot: int, seq: int, step: int) -> PlanMsg:
    return PlanMsg(sender, boot, seq, step, step * 0.1, np.zeros((21, 4)), np.zeros((20, 2)))


def test_node_rejects_duplicates_and_late_plans_and_holds_only_newer(paper: Scenario) -> None:
    node = VehicleNode(mission_for(paper, 1), boot=1)
    node.control(5, 0.5, np.array([0.0, 0.0, 1.0, 0.0]))
    assert node.on_plan(FAST, 2, _plan(2, 7, 4, 4), 0.45)
    assert node.on_plan(FAST, 2, _plan(2, 7, 4, 4), 0.46) is False  # duplicate
    assert node.on_plan(FAST, 2, _plan(2, 7, 2, 2), 0.47) is False  # late (reordered)
    assert node.on_plan(FAST, 2, _plan(2, 7, 2, 2), 0.48) is False  # now a duplicate
    assert node.on_plan(SLOW, 2, _plan(2, 7, 2, 2), 0.49)  # other channel: first time there
    assert node.rejected == {"duplicate": 2, "stale": 1}
    held = node._plans  # the plans the controller takes its freshest from
    assert (held[(2, FAST)].seq, held[(2, SLOW)].seq) == (4, 2)


@dataclass
class PlanSequences:
    """The (step, seq) sequence of the plans each node holds, per (node, sender, channel) and of
    the freshest it would use per (node, sender); recorded every step when it changes."""

    held: dict[tuple[int, int, Channel], list[tuple[int, int]]]
    freshest: dict[tuple[int, int], list[tuple[int, int]]]

    @classmethod
    def empty(cls) -> PlanSequences:
        return cls({}, {})

    def observe(self, captured: Captured) -> None:
        for vid, node in captured.nodes.items():
            plans = node._plans
            for j in node.mission.neighbours:
                best: PlanMsg | None = None
                for ch in Channel:
                    p = plans.get((j, ch))
                    if p is None:
                        continue
                    _append_changed(self.held.setdefault((vid, j, ch), []), (p.step, p.seq))
                    if best is None or p.step > best.step:
                        best = p
                if best is not None:
                    _append_changed(self.freshest.setdefault((vid, j), []), (best.step, best.seq))

    def strictly_increasing(self) -> bool:
        for seqs in [*self.held.values(), *self.freshest.values()]:
            for (s0, q0), (s1, q1) in pairwise(seqs):
                if not (s1 > s0 and q1 > q0):
                    return False
        return True


def _append_changed(seq: list[tuple[int, int]], value: tuple[int, int]) -> None:
    if not seq or seq[-1] != value:
        seq.append(value)


def test_duplicates_and_reordering_paper_triangle(paper: Scenario) -> None:
    """10 % duplicates and 10 % reordering on both channels of every vehicle from the moment
    vehicle 2's fast channel fails (t = 1 s) until 1 s before the end (so that every injected
    copy is delivered within the run, and none is lost in flight by the failure itself)."""
    end = paper.timing.duration - 1.0
    faults = (
        *paper.faults,
        *degrade_all(paper, 1.0, BOTH, duplicate=0.1, reorder=0.1),
        *degrade_all(paper, end, BOTH, duplicate=0.0, reorder=0.0),
    )
    sc = validated(replace(paper, faults=faults))
    plans = PlanSequences.empty()

    def on_step(k: int, outputs: list[StepOutput], captured: Captured) -> None:
        plans.observe(captured)

    record, captured = run_instrumented(sc, on_step)
    injected_dup = sum(ch.stats()[c].duplicated for ch in captured.channels.values() for c in BOTH)
    injected_ro = sum(ch.stats()[c].reordered for ch in captured.channels.values() for c in BOTH)
    counted_dup = sum(n.rejected[RejectReason.DUPLICATE.value] for n in captured.nodes.values())
    counted_late = sum(n.rejected[RejectReason.STALE.value] for n in captured.nodes.values())
    detector_late = sum(n.detector.state.late for n in captured.nodes.values())
    detector_dup = sum(n.detector.state.duplicates for n in captured.nodes.values())
    dist = min_distance(record)
    table(
        "duplicates and reordering, paper_triangle, Algorithm 2, 10 % + 10 % on both channels",
        [
            "injected duplicates",
            "counted DUPLICATE",
            "injected reordered copies",
            "counted late (STALE)",
            "held-plan changes checked",
            "strictly increasing",
            "min distance m",
            "steps below d_min",
        ],
        [
            [
                injected_dup,
                counted_dup,
                injected_ro,
                counted_late,
                sum(len(v) for v in plans.held.values()),
                plans.strictly_increasing(),
                f"{dist:.3f}",
                below_d_min(record),
            ]
        ],
    )
    assert injected_dup > 50 and injected_ro > 50  # the fault really happened
    assert counted_dup == detector_dup == injected_dup  # exact
    assert counted_late == detector_late
    assert 0 < counted_late <= injected_ro  # a late message is a reordered copy overtaken
    assert set(record.rejected_by_reason) <= {"duplicate", "stale"}
    assert plans.strictly_increasing()
    assert below_d_min(record) == 0 and dist >= sc.safety.d_min


# -- flapping fast channel ---------------------------------------------------------------------------


@pytest.mark.parametrize("duration", [20.0, pytest.param(60.0, marks=pytest.mark.long)])
def test_flapping_fast_channel(paper: Scenario, duration: float) -> None:
    """Vehicle 2's fast channel randomly fails and comes back (on/off durations U(50, 500) ms)
    for ``duration`` s (the 60 s soak in ``make test-long``), the formation change at 2 s kept.
    Mode changes are bounded by the hysteresis, no pair goes below d_min, and memory does not
    grow over the second half of the run.

    Memory: tracemalloc over the whole run (the record's per-step lists are not kept, they grow
    by design), current and peak of the second half against the first. A full collection every
    ``GC_EVERY`` steps in both halves: CPython's free lists (tuples, floats...) hold freed memory
    that tracemalloc still counts until a full collection clears them, so without it the
    figures would measure when the interpreter last ran one (a full collection finds no
    unreachable object here: nothing of the fleet's is garbage waiting for the cycle collector).
    """
    script = flapping_script(vehicle=2, duration=duration, seed=4)
    sc = validated(replace(with_duration(paper, duration), faults=script))
    ids = sc.vehicle_ids
    steps = sc.steps
    half = steps // 2
    modes: dict[int, list[VehicleMode]] = {vid: [] for vid in ids}
    up: list[bool] = []
    memory: dict[str, tuple[int, int]] = {}

    def on_step(k: int, outputs: list[StepOutput], captured: Captured) -> None:
        for out in outputs:
            modes[out.plan.sender].append(out.detector.mode)
        up.append(not captured.channels[2].is_failed(FAST))  # as it was when plans were sent
        if k % GC_EVERY == GC_EVERY - 1:
            gc.collect()
        if k == half - 1:
            memory["first"] = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()

    tracemalloc.start()
    try:
        record, _ = run_instrumented(sc, on_step, keep_telemetry=False)
        gc.collect()
        memory["second"] = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()

    hold = sc.reconfiguration.recovery_hold
    bound = math.floor(duration / hold) + 1
    m = losses_to_alarm(sc.timing.dt, sc.channels.t_c)
    alarms, recoveries = hysteresis_prediction(up, m, messages_to_recover(sc.timing.dt, hold))
    down_steps = up.count(False)
    rows = []
    cycles_by_vehicle: dict[int, int] = {}
    changes_by_vehicle: dict[int, int] = {}
    for vid in ids:
        series = modes[vid]
        changes = sum(1 for a, b in pairwise(series) if a != b)
        cycles = sum(
            1 for a, b in pairwise(series) if a != VehicleMode.NORMAL and b == VehicleMode.NORMAL
        )
        cycles_by_vehicle[vid] = cycles
        changes_by_vehicle[vid] = changes
        normal = sum(m == VehicleMode.NORMAL for m in series) / len(series)
        rows.append([vid, changes, cycles, recoveries, bound, f"{100 * normal:.1f} %"])
    fails = sum(1 for e in script if e.action is FaultAction.FAIL)
    table(
        f"flapping fast channel of vehicle 2, {duration:.0f} s, {fails} fail events (U(50, 500) ms on/off),"
        f" down at {100 * down_steps / steps:.1f} % of the {steps} steps; predicted {alarms} alarms,"
        f" {recoveries} recoveries",
        [
            "vehicle",
            "detector mode changes",
            "returns to normal",
            "predicted from the link's on/off steps",
            "bound T/hold + 1",
            "time normal",
        ],
        rows,
    )
    (cur1, peak1), (cur2, peak2) = memory["first"], memory["second"]
    dist = min_distance(record)
    table(
        "flapping: safety and memory (tracemalloc, Python allocations of the whole run)",
        [
            "min distance m",
            "steps below d_min",
            "current 1st half",
            "current 2nd half",
            "peak 1st half",
            "peak 2nd half",
        ],
        [
            [
                f"{dist:.3f}",
                below_d_min(record),
                f"{cur1 / 1e6:.3f} MB",
                f"{cur2 / 1e6:.3f} MB ({100 * (cur2 / cur1 - 1):+.2f} %)",
                f"{peak1 / 1e6:.3f} MB",
                f"{peak2 / 1e6:.3f} MB ({100 * (peak2 / peak1 - 1):+.2f} %)",
            ]
        ],
    )
    assert fails >= 1.5 * duration  # U(50, 500) ms on and off: about one cycle per 0.55 s
    assert all(c <= bound for c in cycles_by_vehicle.values())
    # vehicle 2 hears both neighbours exactly when they hear it (latency 0): each detector
    # follows the hysteresis exactly (normal -> fault -> normal, two mode changes per cycle)
    assert all(c == recoveries for c in cycles_by_vehicle.values())
    assert all(n == alarms + recoveries for n in changes_by_vehicle.values())
    assert sum(cycles_by_vehicle.values()) > 0  # the detector really flapped with the link
    assert below_d_min(record) == 0 and dist >= sc.safety.d_min
    assert cur2 <= 1.10 * cur1
    assert peak2 <= 1.10 * peak1


# -- loss sweep ----------------------------------------------------------------------------------


@dataclass
class LossPoint:
    p: float
    runs: int = 0
    runs_below: int = 0
    min_distance: float = math.inf
    link_steps: int = 0
    vehicle_seconds: float = 0.0
    link_alarms: int = 0
    own_alarms: int = 0
    expected: float = 0.0  # link alarm onsets the detector's rules predict (exact chain)
    naive: float = 0.0  # (1 - p) p^m per link-step
    fault_runs: int = 0
    fault_runs_below: int = 0
    fault_min_distance: float = math.inf


def loss_point(
    paper: Scenario, p: float, seeds: Sequence[int], fault_seeds: Sequence[int]
) -> LossPoint:
    point = LossPoint(p)
    base = with_fast_loss(paper, p)
    free = base.without_faults()
    m = losses_to_alarm(paper.timing.dt, paper.channels.t_c)
    h = messages_to_recover(paper.timing.dt, paper.reconfiguration.recovery_hold)
    links = sum(len(free.neighbours(v)) for v in free.vehicle_ids)
    per_link = expected_link_alarms(p, m, h, free.steps)
    for seed in seeds:
        alarms = AlarmCounts()
        record, _ = run_instrumented(free.with_seed(seed), alarms.on_step)
        point.runs += 1
        point.runs_below += below_d_min(record) > 0
        point.min_distance = min(point.min_distance, min_distance(record))
        point.link_alarms += alarms.link_total
        point.own_alarms += alarms.own_total
        point.link_steps += links * free.steps
        point.vehicle_seconds += len(free.vehicle_ids) * free.steps * free.timing.dt
        point.expected += links * per_link
        point.naive += links * free.steps * naive_link_alarm_rate(p, m)
    for seed in fault_seeds:
        record = run_sim(base.with_seed(seed))
        point.fault_runs += 1
        point.fault_runs_below += below_d_min(record) > 0
        point.fault_min_distance = min(point.fault_min_distance, min_distance(record))
    return point


def report_loss(points: Sequence[LossPoint], m: int, dt: float) -> None:
    table(
        f"loss sweep, paper_triangle, Algorithm 2: false alarms (no scripted fault; m = {m}"
        " consecutive losses trigger an alarm)",
        [
            "fast loss",
            "runs",
            "link-steps",
            "alarm onsets measured",
            "predicted (exact chain)",
            "predicted (1-p)p^m",
            "measured / vehicle-s",
            "predicted / vehicle-s",
            "own-fault alarms",
            "runs below d_min",
            "min distance m",
        ],
        [
            [
                f"{100 * pt.p:g} %",
                pt.runs,
                pt.link_steps,
                pt.link_alarms,
                f"{pt.expected:.1f}",
                f"{pt.naive:.1f}",
                f"{pt.link_alarms / pt.vehicle_seconds:.4f}",
                f"{pt.expected / pt.vehicle_seconds:.4f}",
                pt.own_alarms,
                pt.runs_below,
                f"{pt.min_distance:.3f}",
            ]
            for pt in points
        ],
    )
    table(
        "loss sweep with the scripted fault (vehicle 2's fast channel fails at 1 s)",
        ["fast loss", "runs", "runs below d_min", "min distance m"],
        [
            [
                f"{100 * pt.p:g} %",
                pt.fault_runs,
                pt.fault_runs_below,
                f"{pt.fault_min_distance:.3f}",
            ]
            for pt in points
        ],
    )


def check_loss(pt: LossPoint) -> None:
    assert pt.runs_below == 0 and pt.fault_runs_below == 0
    if pt.expected >= 20:  # enough expected alarms for a statistical comparison
        tolerance = 4.0 * math.sqrt(pt.expected) + 0.05 * pt.expected
        assert abs(pt.link_alarms - pt.expected) <= tolerance, (pt.link_alarms, pt.expected)
    if pt.naive >= 20:  # the naive rate ignores the hysteresis dead time: an upper estimate
        assert pt.link_alarms <= pt.naive + 4.0 * math.sqrt(pt.naive)


def test_losses_to_alarm_is_floor_t_c_over_dt() -> None:
    assert losses_to_alarm(0.1, 0.25) == 2
    assert losses_to_alarm(0.1, 0.3) == 3  # t_c / dt integer: (a + 1) dt must exceed t_c
    assert losses_to_alarm(0.1, 0.05) == 0
    for t_c in (0.05, 0.15, 0.25, 0.3, 0.45, 0.5, 1.0):
        assert losses_to_alarm(0.1, t_c) == math.floor(t_c / 0.1 + 1e-6)
    # the chain without hysteresis dead time (h = 0) approaches the naive rate for small p
    assert expected_link_alarms(0.01, 2, 0, 10_002) == pytest.approx(
        1e4 * naive_link_alarm_rate(0.01, 2), rel=0.01
    )


@pytest.mark.long  # a sweep: its twin test_loss_sweep_long runs every rate on 200 seeds
def test_loss_sweep(paper: Scenario) -> None:
    points = [loss_point(paper, p, range(8), range(100, 102)) for p in LOSS_RATES]
    report_loss(points, losses_to_alarm(paper.timing.dt, paper.channels.t_c), paper.timing.dt)
    for pt in points:
        check_loss(pt)
    assert points[-1].link_alarms > 0


@pytest.mark.long
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("p", LOSS_RATES)
def test_loss_sweep_long(paper: Scenario, p: float) -> None:
    pt = loss_point(paper, p, range(1000, 1200), range(2000, 2200))
    report_loss([pt], losses_to_alarm(paper.timing.dt, paper.channels.t_c), paper.timing.dt)
    check_loss(pt)


# -- delay sweep ---------------------------------------------------------------------------------


@dataclass
class DelayPoint:
    d: int
    latency: float
    runs: int = 0
    runs_below: int = 0
    min_distance: float = math.inf
    startup_alarm_runs: int = 0
    ages: dict[int, int] = field(default_factory=dict)  # info age before the fault -> count
    max_detection: float = 0.0  # s, after the step the fault took effect
    undetected: int = 0
    recovered_runs: int = 0  # runs in which some vehicle's own fast fault cleared

    @property
    def typical_age(self) -> int:
        return max(self.ages, key=lambda a: self.ages[a]) if self.ages else 0


def delay_point(paper: Scenario, d: int, seeds: Sequence[int]) -> DelayPoint:
    """``d`` steps of fast-channel latency above the nominal (0) on every vehicle: a ``degrade``
    at t = 0 to ``d dt + 1 us`` (the microsecond keeps release times off the step grid, so that
    float rounding never decides the step: a plan sent at step j is first used at step
    j + 1 + d), and a fast-channel failure of a seeded random vehicle at a seeded random time
    in [0.5, 1.5] s (never restored)."""
    dt = paper.timing.dt
    latency = round(d * dt + 1e-6, 9)
    point = DelayPoint(d, latency)
    for seed in seeds:
        rng = np.random.default_rng(seed)
        victim = int(rng.choice(paper.vehicle_ids))
        t_f = round(float(rng.uniform(0.5, 1.5)), 2)
        faults = (
            *degrade_all(paper, 0.0, (FAST,), latency=latency),
            FaultEvent(t_f, victim, FAST, FaultAction.FAIL),
        )
        sc = validated(replace(paper, faults=faults)).with_seed(seed)
        effective = sc.first_step_at(t_f) * dt
        alarms = AlarmCounts()
        record, _ = run_instrumented(sc, alarms.on_step)
        point.runs += 1
        point.runs_below += below_d_min(record) > 0
        point.min_distance = min(point.min_distance, min_distance(record))
        first = alarms.first_abnormal
        point.startup_alarm_runs += first is not None and first < effective - 1e-9
        point.recovered_runs += alarms.own_recoveries > 0
        for row in record.telemetry:
            if row.t < effective - 1e-9:
                for age in row.info_age.values():
                    point.ages[age] = point.ages.get(age, 0) + 1
        for det in summarize(record)["detections"]:
            if det["detected_at"] is None:
                point.undetected += 1
            else:
                point.max_detection = max(point.max_detection, det["detected_at"] - effective)
    return point


def report_delay(points: Sequence[DelayPoint], t_c: float) -> None:
    table(
        "delay sweep, paper_triangle geometry, Algorithm 2, a random vehicle's fast channel fails"
        f" at U(0.5, 1.5) s (t_c = {t_c} s)",
        [
            "added steps d",
            "fast latency s",
            "runs",
            "runs below d_min",
            "min distance m",
            "typical info age before the fault",
            "runs with an alarm at start",
            "max detection after the fault step s",
            "undetected",
            "runs with a recovery",
        ],
        [
            [
                pt.d,
                pt.latency,
                pt.runs,
                pt.runs_below,
                f"{pt.min_distance:.3f}",
                pt.typical_age,
                pt.startup_alarm_runs,
                f"{pt.max_detection:.2f}",
                pt.undetected,
                pt.recovered_runs,
            ]
            for pt in points
        ],
    )


def check_delay(pt: DelayPoint, scenario: Scenario) -> None:
    dt = scenario.timing.dt
    m = losses_to_alarm(dt, scenario.channels.t_c)
    assert pt.runs_below == 0
    # the age a vehicle works with is the freshest of the two channels
    assert pt.typical_age == min(1 + pt.d, scenario.slow_delay_steps)
    if pt.d > m:
        # a fast plan arrives older than t_c: no evidence of a working fast link (the detector's
        # freshness rule). Every vehicle's own fast channel counts as failed from the first
        # timeout after the grace period and never recovers; the injected failure then changes
        # nothing the detectors could see, so there is no detection of it to time.
        assert pt.startup_alarm_runs == pt.runs
        assert pt.recovered_runs == 0
        return
    assert pt.undetected == 0
    # the neighbours' last fast message from the failed vehicle left one step before the fault
    # step and arrives d steps late; m + 1 steps of silence after it trigger: m + d steps after
    # the fault step (the failed vehicle itself: m steps, what it had in flight is lost)
    assert pt.max_detection <= (m + pt.d) * dt + 1e-9
    # the grace period counts every neighbour as heard at t = 0: no alarm at start
    assert pt.startup_alarm_runs == 0


@pytest.mark.long  # a sweep: its twin test_delay_sweep_long runs every delay on 200 seeds
def test_delay_sweep(paper: Scenario) -> None:
    points = [delay_point(paper, d, range(4)) for d in DELAY_STEPS]
    report_delay(points, paper.channels.t_c)
    for pt in points:
        check_delay(pt, paper)


@pytest.mark.long
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("d", DELAY_STEPS)
def test_delay_sweep_long(paper: Scenario, d: int) -> None:
    pt = delay_point(paper, d, range(3000, 3200))
    report_delay([pt], paper.channels.t_c)
    check_delay(pt, paper)


# -- reproducibility -----------------------------------------------------------------------------


def test_same_seed_same_summary(paper: Scenario) -> None:
    sc = with_duration(with_fast_loss(paper, 0.2), 6.0)
    first = json.dumps(summarize(run_sim(sc.with_seed(7))), sort_keys=True)
    again = json.dumps(summarize(run_sim(sc.with_seed(7))), sort_keys=True)
    other = json.dumps(summarize(run_sim(sc.with_seed(8))), sort_keys=True)
    assert first == again
    assert first != other


def test_cli_seed_flag_is_reproducible(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 3 s of the scenario (its fault at 1 s, the command at 2 s): reproducibility of the flag
    # needs no longer run than test_same_seed_same_summary's
    text = PAPER.read_text()
    assert "t_c = 0.25\n" in text and "duration = 12.0\n" in text
    text = text.replace("duration = 12.0\n", "duration = 3.0\n", 1)
    lossy = tmp_path / "lossy.toml"
    lossy.write_text(text.replace("t_c = 0.25\n", "t_c = 0.25\nfast_loss = 0.2\n", 1))
    outs = []
    for n, seed in enumerate(("5", "5", "6")):
        out = tmp_path / f"run{n}"
        assert (
            fleet_main(["sim", str(lossy), "--seed", seed, "--no-pictures", "--out", str(out)]) == 0
        )
        outs.append((out / "summary.json").read_bytes())
    capsys.readouterr()
    assert outs[0] == outs[1]
    assert outs[0] != outs[2]
