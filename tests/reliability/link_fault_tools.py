"""Helpers of the link-fault reliability tests: fault scripts, an instrumented simulated run, and
the false-alarm rate the detector's timer predicts.

Nothing here changes the runner: :func:`run_instrumented` runs :func:`orchestrator.sim.run_sim`
unchanged and only records the channels and nodes it builds (by wrapping the two constructors it
looks up), so a test can read the channels' counters and the nodes' held plans at every step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any
from unittest import mock

import numpy as np

import orchestrator.sim as sim
import orchestrator.sim_fleet as sim_fleet
from agents.scenario import FaultEvent, Scenario, parse_scenario
from agents.vehicle import StepOutput, VehicleNode
from bus.channel import DualChannel
from bus.messages import Channel, FaultAction, VehicleMode
from orchestrator.metrics import distance_stats
from orchestrator.run_record import RunRecord

EPS = 1e-9  # s, the detector's tolerance of time comparisons


# -- scenarios and fault scripts -----------------------------------------------------------------


def validated(scenario: Scenario) -> Scenario:
    """``scenario`` after a round trip through the loader: raises ScenarioError if the edits
    made with ``dataclasses.replace`` produced something the loader would reject."""
    return parse_scenario(scenario.to_dict(), source=f"<{scenario.name} edited>")


def with_duration(scenario: Scenario, duration: float) -> Scenario:
    return replace(scenario, timing=replace(scenario.timing, duration=duration))


def with_fast_loss(scenario: Scenario, loss: float) -> Scenario:
    """Nominal Bernoulli loss ``loss`` on every vehicle's fast channel."""
    return replace(scenario, channels=replace(scenario.channels, fast_loss=loss))


def flapping_script(
    vehicle: int,
    duration: float,
    seed: int,
    low: float = 0.05,
    high: float = 0.5,
    channel: Channel = Channel.FAST,
) -> tuple[FaultEvent, ...]:
    """Random fail/restore of ``vehicle``'s ``channel`` over ``[0, duration]`` s: up for
    ``U(low, high)`` s, down for ``U(low, high)`` s, and so on (seeded)."""
    rng = np.random.default_rng(seed)
    events: list[FaultEvent] = []
    t = float(rng.uniform(low, high))
    up = True
    while t <= duration:
        action = FaultAction.FAIL if up else FaultAction.RESTORE
        events.append(FaultEvent(round(t, 6), vehicle, channel, action))
        up = not up
        t += float(rng.uniform(low, high))
    return tuple(events)


def degrade_all(
    scenario: Scenario, at: float, channels: Sequence[Channel], **params: float
) -> tuple[FaultEvent, ...]:
    """One ``degrade`` event per vehicle and channel at ``at`` s with ``params`` (latency, loss,
    duplicate, reorder)."""
    return tuple(
        FaultEvent(at, vid, ch, FaultAction.DEGRADE, **params)
        for vid in scenario.vehicle_ids
        for ch in channels
    )


# -- instrumented run ----------------------------------------------------------------------------


class _Discard(list[Any]):
    """A list that keeps nothing: stands in for the record's per-step lists (telemetry, problems,
    events) in memory tests, so that the recorder's own, intended, linear growth does not hide
    the fleet's."""

    def append(self, item: Any) -> None:
        pass


@dataclass
class Captured:
    """The channels and nodes a run built, by vehicle id."""

    channels: dict[int, DualChannel] = field(default_factory=dict)
    nodes: dict[int, VehicleNode] = field(default_factory=dict)


@contextmanager
def _capturing(keep_telemetry: bool) -> Iterator[Captured]:
    captured = Captured()

    def channel(*args: Any, **kwargs: Any) -> DualChannel:
        ch = DualChannel(*args, **kwargs)
        captured.channels[ch.me] = ch
        return ch

    def node(*args: Any, **kwargs: Any) -> VehicleNode:
        n = VehicleNode(*args, **kwargs)
        captured.nodes[n.vid] = n
        return n

    def record(*args: Any, **kwargs: Any) -> RunRecord:
        r = RunRecord(*args, **kwargs)
        if not keep_telemetry:  # the record's per-step lists grow by design: keep none of them
            r.telemetry = _Discard()
            r.problems = _Discard()
            r.events = _Discard()
        return r

    with (
        mock.patch.object(sim_fleet, "DualChannel", channel),
        mock.patch.object(sim_fleet, "VehicleNode", node),
        mock.patch.object(sim, "RunRecord", record),
    ):
        yield captured


def run_instrumented(
    scenario: Scenario,
    on_step: Callable[[int, list[StepOutput], Captured], None] | None = None,
    keep_telemetry: bool = True,
) -> tuple[RunRecord, Captured]:
    """:func:`orchestrator.sim.run_sim` with access to its channels and nodes at every step.
    ``keep_telemetry=False`` keeps none of the record's per-step lists (telemetry, problems,
    events): for memory measurements; the positions are still recorded."""
    with _capturing(keep_telemetry) as captured:

        def step(k: int, outputs: list[StepOutput]) -> None:
            if on_step is not None:
                on_step(k, outputs, captured)

        record = sim.run_sim(scenario, step)
    return record, captured


# -- per-run figures -----------------------------------------------------------------------------


@dataclass
class AlarmCounts:
    """Detector alarms of one run: onsets of a neighbour entering ``V_F`` per (vehicle,
    neighbour) link, and own-fault onsets per vehicle."""

    link: dict[tuple[int, int], int] = field(default_factory=dict)
    own: dict[int, int] = field(default_factory=dict)
    first_abnormal: float | None = None  # s, first step any detector left NORMAL
    own_recoveries: int = 0  # own-fault recoveries of all vehicles

    def on_step(self, k: int, outputs: Sequence[StepOutput], captured: Captured) -> None:
        """An ``on_step`` for :func:`run_instrumented`."""
        self.observe(outputs)

    def observe(self, outputs: Sequence[StepOutput]) -> None:
        for out in outputs:
            vid = out.plan.sender
            if self.first_abnormal is None and out.detector.mode is not VehicleMode.NORMAL:
                self.first_abnormal = out.telemetry.t
            for ev in out.detector.events:
                if ev.kind == "neighbour_fault" and ev.neighbour is not None:
                    key = (vid, ev.neighbour)
                    self.link[key] = self.link.get(key, 0) + 1
                elif ev.kind == "own_fault":
                    self.own[vid] = self.own.get(vid, 0) + 1
                elif ev.kind == "own_recovered":
                    self.own_recoveries += 1

    @property
    def link_total(self) -> int:
        return sum(self.link.values())

    @property
    def own_total(self) -> int:
        return sum(self.own.values())


def min_distance(record: RunRecord) -> float:
    d_min = record.scenario.safety.d_min
    return distance_stats(record.ids, record.positions, d_min).min_distance


def below_d_min(record: RunRecord) -> int:
    d_min = record.scenario.safety.d_min
    return distance_stats(record.ids, record.positions, d_min).steps_below_d_min


# -- what the timer predicts ---------------------------------------------------------------------


def losses_to_alarm(dt: float, t_c: float) -> int:
    """Consecutive lost fast messages that make a neighbour fast-silent, with one message every
    ``dt`` and the rule ``now - last > t_c``: after message j (heard at ``j dt``) and the losses
    of the next ``a``, the update at step ``j + a + 1`` sees ``(a + 1) dt`` of silence; the
    smallest ``a`` with ``(a + 1) dt > t_c`` is ``floor(t_c / dt)`` (``t_c / dt`` integer or
    not, up to the 1 ns tolerance)."""
    a = 0
    while (a + 1) * dt <= t_c + EPS:
        a += 1
    return a


def messages_to_recover(dt: float, recovery_hold: float) -> int:
    """Steps ``h`` a run of fast messages must span to recover: smallest ``h dt >= hold``."""
    return max(0, math.ceil(recovery_hold / dt - EPS))


def naive_link_alarm_rate(p: float, m: int) -> float:
    """Alarm onsets per link per step if every run of ``m`` losses after a received message
    raised one: ``(1 - p) p^m`` (ignores the hysteresis dead time)."""
    return (1.0 - p) * p**m


def expected_link_alarms(p: float, m: int, h: int, steps: int) -> float:
    """Exact expected number of alarm onsets of one link in a run of ``steps`` steps of the
    simulated runner, where each fast message is lost independently with probability ``p``:
    a Markov chain on (in V_F, consecutive losses capped at ``m``, span of the current run of
    messages capped at ``h``) implementing the detector's rules (a neighbour is silent after
    ``m`` losses; a message after ``m`` losses starts a new run; in ``V_F`` it stays until a run
    spans ``h`` steps while not silent). The own-fault coupling of the links does not change a
    link's membership of ``V_F`` (all silent means each is silent; the own fault clears exactly
    when one link qualifies, which then leaves ``V_F`` as it would alone), so this is exact per
    link. Message 0 arrives at the grace time and never matters; messages 1 .. steps-2 are
    heard at steps 2 .. steps-1."""
    State = tuple[bool, int, int]
    dist: dict[State, float] = {(False, 0, 0): 1.0}
    expected = 0.0
    for _ in range(max(0, steps - 2)):
        nxt: dict[State, float] = {}
        for (in_vf, a, r), prob in dist.items():
            for received, w in ((True, 1.0 - p), (False, p)):
                if w == 0.0:
                    continue
                if received:
                    r2 = 0 if a >= m else min(h, r + a + 1)
                    a2 = 0
                else:
                    r2, a2 = r, min(m, a + 1)
                silent = a2 >= m
                qualifying = not silent and r2 >= h
                vf2 = not qualifying if in_vf else silent
                if vf2 and not in_vf:
                    expected += prob * w
                key = (vf2, a2, r2)
                nxt[key] = nxt.get(key, 0.0) + prob * w
        dist = nxt
    return expected


def hysteresis_prediction(up: Sequence[bool], m: int, h: int) -> tuple[int, int]:
    """``(alarms, recoveries)`` the detector's rules predict for one fast link whose messages get
    through exactly at the steps ``k`` with ``up[k]`` (a message sent at step k is heard at step
    k + 1; the grace period counts as a message at step 0). Restated on integer steps: at the
    update of step j the link is silent when ``j - last >= m + 1``; a message after a gap of
    ``>= m + 1`` steps starts a new run; a link in ``V_F`` leaves it once its run spans ``h``
    steps while not silent."""
    steps = len(up)
    last = run_start = 0
    in_vf = False
    alarms = recoveries = 0
    for j in range(1, steps):
        k = j - 1  # the message heard at this step
        if k >= 1 and up[k]:
            if k - last >= m + 1:
                run_start = k
            last = k
        silent = j - last >= m + 1
        qualifying = not silent and last - run_start >= h
        vf = not qualifying if in_vf else silent
        if vf and not in_vf:
            alarms += 1
        elif in_vf and not vf:
            recoveries += 1
        in_vf = vf
    return alarms, recoveries
