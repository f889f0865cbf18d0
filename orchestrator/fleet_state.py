"""What the live dashboard shows: the fleet as seen from the orchestrator's telemetry.

Plain data, updated by small methods on one :class:`FleetState`; every time is passed in (s on
the fleet's shared time axis), nothing reads a clock or does I/O. The rules for boots, events,
distances (m) and process states: ``docs/orchestrator.md``, "The dashboard's state".
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from agents.scenario import Scenario
from bus.messages import Channel, TelemetryMsg, VehicleMode
from orchestrator.metrics import pair_key

__all__ = [
    "EVENT_LOG_SIZE",
    "SOLVE_WINDOW",
    "Event",
    "FleetState",
    "PairView",
    "ProcessState",
    "VehicleView",
]

EVENT_LOG_SIZE = 200
"""Events kept in :attr:`FleetState.events` (oldest dropped first)."""

SOLVE_WINDOW = 100
"""Steps of ``solve_ms`` kept per vehicle for the rolling median / p99."""

MAX_STEP_SKEW = 1
"""Steps: a pair's current distance needs the two latest states at most this far apart."""


class ProcessState(StrEnum):
    """State of a vehicle's process, as commanded / observed by the orchestrator."""

    STARTING = "starting"
    RUNNING = "running"
    EXITED = "exited"
    KILLED = "killed"
    RESTARTING = "restarting"


@dataclass(frozen=True, slots=True)
class Event:
    """One line of the event log: at time ``t`` (s, shared axis), of ``kind``."""

    t: float
    kind: str  # "detect", "recover", "lost", "mode", "failsafe", "inject", "process", "info"...
    text: str

    def format(self) -> str:
        return f"t={self.t:.2f} s  {self.text}"


@dataclass(slots=True)
class VehicleView:
    """Everything the dashboard knows about one vehicle."""

    vid: int
    neighbours: tuple[int, ...]
    telemetry: TelemetryMsg | None = None  # latest accepted
    boot: int | None = None  # current boot
    retired_boots: set[int] = field(default_factory=set)
    boots_seen: int = 0
    solve_window: deque[float] = field(default_factory=lambda: deque(maxlen=SOLVE_WINDOW))
    fast_failed: bool = False  # injected by the orchestrator
    slow_failed: bool = False
    process: ProcessState = ProcessState.STARTING
    process_detail: str = ""
    process_since: float = 0.0  # s
    boot_at_start_request: int | None = None  # boot current when (re)start was requested
    last_step: int | None = None
    received: int = 0  # accepted telemetry messages
    old_boot_dropped: int = 0
    stale_dropped: int = 0
    reported_faulty: frozenset[int] = frozenset()  # V_F as last reported in the events

    @property
    def mode(self) -> VehicleMode | None:
        return None if self.telemetry is None else self.telemetry.mode

    @property
    def position(self) -> tuple[float, float] | None:
        if self.telemetry is None:
            return None
        return (float(self.telemetry.state[0]), float(self.telemetry.state[1]))

    def channel_failed(self, channel: Channel) -> bool:
        return self.fast_failed if channel == Channel.FAST else self.slow_failed

    @property
    def solve_median(self) -> float | None:
        """ms, median of the last :data:`SOLVE_WINDOW` steps (None before any telemetry)."""
        if not self.solve_window:
            return None
        return float(np.percentile(np.fromiter(self.solve_window, dtype=np.float64), 50))

    @property
    def solve_p99(self) -> float | None:
        """ms, 99th percentile of the last :data:`SOLVE_WINDOW` steps."""
        if not self.solve_window:
            return None
        return float(np.percentile(np.fromiter(self.solve_window, dtype=np.float64), 99))


@dataclass(slots=True)
class PairView:
    """One pair of vehicles ``i < j`` (every pair, ``linked`` for interaction-graph edges)."""

    i: int
    j: int
    linked: bool
    distance: float | None = None  # m, current (None: no two states within one step)
    distance_step: int | None = None  # the newer of the two steps used
    min_distance: float = math.inf  # m, over same-step states so far
    min_t: float | None = None  # s, when the minimum occurred
    desired: float | None = None  # m, |r_ij(t)| at the fleet's current time, linked pairs only

    @property
    def key(self) -> str:
        return pair_key(self.i, self.j)


@dataclass(slots=True)
class FleetState:
    """The whole dashboard state. Build it with :meth:`from_scenario`."""

    scenario: Scenario
    vehicles: dict[int, VehicleView]
    pairs: dict[tuple[int, int], PairView]
    t: float = 0.0  # s, latest telemetry time seen
    step: int = 0  # latest telemetry step seen
    min_distance: float = math.inf  # m, fleet-wide over same-step states
    min_pair: tuple[int, int] | None = None
    min_t: float | None = None
    events: deque[Event] = field(default_factory=lambda: deque(maxlen=EVENT_LOG_SIZE))
    unknown_dropped: int = 0
    recorded: int = 0  # telemetry rows the orchestrator has written to disk (set by live runs)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> FleetState:
        ids = scenario.vehicle_ids
        edges = set(scenario.edges)
        vehicles = {vid: VehicleView(vid=vid, neighbours=scenario.neighbours(vid)) for vid in ids}
        pairs: dict[tuple[int, int], PairView] = {}
        for a, i in enumerate(ids):
            for j in ids[a + 1 :]:
                pairs[(i, j)] = PairView(i=i, j=j, linked=(i, j) in edges)
        state = cls(scenario=scenario, vehicles=vehicles, pairs=pairs)
        state._update_desired()
        return state

    # ---- queries ------------------------------------------------------------------------------

    def pair(self, i: int, j: int) -> PairView:
        return self.pairs[(min(i, j), max(i, j))]

    def mode_counts(self) -> dict[VehicleMode, int]:
        """How many vehicles report each mode (vehicles without telemetry are not counted)."""
        counts: dict[VehicleMode, int] = {}
        for view in self.vehicles.values():
            if view.mode is not None:
                counts[view.mode] = counts.get(view.mode, 0) + 1
        return counts

    def figures_stale(self, vid: int) -> bool:
        """Vehicle ``vid``'s telemetry figures no longer describe a flying vehicle: its process
        was killed, exited before the scenario's last step, or is restarting (the new boot
        not heard from yet). A vehicle that flew to the last step and exited is not stale."""
        view = self.vehicles[vid]
        if view.process in (ProcessState.KILLED, ProcessState.RESTARTING):
            return True
        if view.process == ProcessState.EXITED:
            return view.last_step is None or view.last_step < self.scenario.steps - 1
        return False

    @property
    def old_boot_dropped(self) -> int:
        return sum(v.old_boot_dropped for v in self.vehicles.values())

    # ---- updates ------------------------------------------------------------------------------

    def log(self, t: float, kind: str, text: str) -> Event:
        event = Event(t=t, kind=kind, text=text)
        self.events.append(event)
        return event

    def set_channel(self, vid: int, channel: Channel, failed: bool, t: float) -> None:
        """The orchestrator injected (``failed``) or restored ``vid``'s ``channel`` at ``t``."""
        view = self.vehicles[vid]
        if channel == Channel.FAST:
            view.fast_failed = failed
        else:
            view.slow_failed = failed
        what = "DOWN" if failed else "up"
        self.log(t, "inject", f"injected: vehicle {vid} {channel.value} channel {what}")

    def set_process(self, vid: int, state: ProcessState, t: float, detail: str = "") -> None:
        """Vehicle ``vid``'s process is now ``state`` (at ``t``), with an optional ``detail``
        (exit code, pid...)."""
        view = self.vehicles[vid]
        view.process = state
        view.process_detail = detail
        view.process_since = t
        if state in (ProcessState.STARTING, ProcessState.RESTARTING):
            view.boot_at_start_request = view.boot
        suffix = f" ({detail})" if detail else ""
        self.log(t, "process", f"vehicle {vid} process {state.value}{suffix}")

    def on_telemetry(self, msg: TelemetryMsg) -> bool:
        """Take one telemetry message; True when accepted, False when dropped (counted)."""
        view = self.vehicles.get(msg.sender)
        if view is None:
            self.unknown_dropped += 1
            return False
        previous = view.telemetry
        if view.boot is None or msg.boot != view.boot:
            if msg.boot in view.retired_boots:
                view.old_boot_dropped += 1
                return False
            if view.boot is not None:
                view.retired_boots.add(view.boot)
                self.log(msg.t, "process", f"vehicle {msg.sender} restarted (new boot)")
                view.solve_window.clear()
            view.boot = msg.boot
            view.boots_seen += 1
            view.last_step = None
            view.reported_faulty = frozenset()
            previous = None
        elif view.last_step is not None and msg.step <= view.last_step:
            view.stale_dropped += 1
            return False

        view.telemetry = msg
        view.last_step = msg.step
        view.received += 1
        view.solve_window.append(float(msg.solve_ms))
        if (
            view.process in (ProcessState.STARTING, ProcessState.RESTARTING)
            and msg.boot != view.boot_at_start_request
        ):
            view.process = ProcessState.RUNNING
            view.process_detail = ""
            view.process_since = msg.t
        if msg.t > self.t or msg.step > self.step:
            self.t = max(self.t, msg.t)
            self.step = max(self.step, msg.step)
            self._update_desired()
        self._diff(view, previous, msg)
        self._update_distances(msg.sender)
        return True

    # ---- internals ----------------------------------------------------------------------------

    def _diff(self, view: VehicleView, prev: TelemetryMsg | None, msg: TelemetryMsg) -> None:
        vid = msg.sender
        prev_mode = VehicleMode.NORMAL if prev is None else prev.mode
        prev_own = False if prev is None else not prev.fast_ok
        prev_lost = frozenset(() if prev is None else prev.lost_neighbours)
        own = not msg.fast_ok
        vf = frozenset(msg.faulty_neighbours)
        lost = frozenset(msg.lost_neighbours)
        found: list[tuple[str, str]] = []  # (kind, text)

        if own and not prev_own:
            found.append(("detect", f"vehicle {vid}: own fast channel failed"))
        elif prev_own and not own:
            found.append(("recover", f"vehicle {vid}: own fast channel recovered"))
        if not own:
            reported = view.reported_faulty
            found += [
                ("detect", f"vehicle {vid} detects vehicle {j} faulty")
                for j in sorted(vf - reported)
            ]
            found += [
                ("recover", f"vehicle {vid}: vehicle {j} recovered") for j in sorted(reported - vf)
            ]
            view.reported_faulty = vf
        found += [("lost", f"vehicle {vid}: vehicle {j} lost") for j in sorted(lost - prev_lost)]
        found += [
            ("recover", f"vehicle {vid}: vehicle {j} heard again") for j in sorted(prev_lost - lost)
        ]

        if msg.mode != prev_mode:
            if msg.mode == VehicleMode.FAILSAFE:
                found.append(("failsafe", f"vehicle {vid} failsafe: braking to rest"))
            elif msg.mode == VehicleMode.NORMAL:
                found.append(("recover", f"vehicle {vid} back to normal"))
            elif not found:
                found.append(("mode", f"vehicle {vid}: mode {prev_mode.value} -> {msg.mode.value}"))
        for kind, text in found:
            self.log(msg.t, kind, text)

    def _update_desired(self) -> None:
        for p in self.pairs.values():
            if p.linked:
                r = self.scenario.desired_offset(p.i, p.j, self.t)
                p.desired = math.hypot(r[0], r[1])

    def _update_distances(self, vid: int) -> None:
        me = self.vehicles[vid].telemetry
        if me is None:
            return
        for other_id, other_view in self.vehicles.items():
            if other_id == vid:
                continue
            pair = self.pair(vid, other_id)
            other = other_view.telemetry
            if other is None or abs(other.step - me.step) > MAX_STEP_SKEW:
                pair.distance = None
                pair.distance_step = None
                continue
            d = math.hypot(
                float(me.state[0]) - float(other.state[0]),
                float(me.state[1]) - float(other.state[1]),
            )
            pair.distance = d
            pair.distance_step = max(me.step, other.step)
            if other.step == me.step:
                if d < pair.min_distance:
                    pair.min_distance = d
                    pair.min_t = me.t
                if d < self.min_distance:
                    self.min_distance = d
                    self.min_pair = (pair.i, pair.j)
                    self.min_t = me.t
