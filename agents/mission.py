"""What a vehicle knows a priori: its model, weights, neighbours and the formation schedule.

Built from the scenario (the one schema both the vehicles and the orchestrator read). Every
vehicle knows the fleet's reference trajectory and the slot schedule, so it can predict its own
and its neighbours' targets (paper section II: targets are assigned a priori).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from agents.controller import ControllerConfig
from agents.dynamics import NX, DiscreteModel, discretize, model_of_axis, terminal_weight
from agents.fault_detector import DetectorParams
from agents.model_setup import ModelSetup, cost_weights
from agents.planes import PlaneStart
from agents.qp_data import QpWeights
from agents.scenario import Formation, Scenario
from bus.channel import ChannelParams

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Mission:
    """The scenario seen from one vehicle."""

    scenario: Scenario
    vid: int
    model: DiscreteModel
    controller: ControllerConfig
    detector: DetectorParams
    # targets and offsets per formation segment, computed on first use (not part of the value)
    _schedule: _Schedule = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_schedule", _Schedule(self.scenario, self.vid, self.neighbours))

    @property
    def dt(self) -> float:
        return self.scenario.timing.dt

    @property
    def neighbours(self) -> tuple[int, ...]:
        return self.controller.neighbours

    def initial_state(self) -> FloatArray:
        v = self.scenario.vehicle_init(self.vid)
        return np.array([*v.position, *v.velocity], dtype=np.float64)

    def targets(self, vid: int, k: int, count: int) -> FloatArray:
        """Target states (m, m/s) of vehicle ``vid`` at steps ``k+1..k+count``, with the slot of
        the formation commanded at step ``k`` (a command is not known before it is given).
        A fresh, writeable array (:meth:`target_view` is the cached read-only one)."""
        return self._schedule.targets(vid, k, count).copy()

    def target_view(self, vid: int, k: int, count: int) -> FloatArray:
        """:meth:`targets` as a read-only view into the cache of the formation segment (the
        same values, bit for bit; no copy)."""
        return self._schedule.targets(vid, k, count)

    def offsets(self, k: int) -> dict[int, FloatArray]:
        """Desired ``x_me - x_j`` (4,) per neighbour at step ``k`` (fresh, writeable arrays;
        :meth:`offsets_view` is the cached read-only mapping)."""
        return {j: r.copy() for j, r in self._schedule.offsets(k).items()}

    def offsets_view(self, k: int) -> Mapping[int, FloatArray]:
        """:meth:`offsets` as the cached read-only mapping of the formation commanded at step
        ``k`` (read-only arrays, shared by every step of that formation)."""
        return self._schedule.offsets(k)

    def neighbour_targets(self, k: int, count: int) -> NeighbourTargets:
        """Every neighbour's :meth:`target_view` ``(k, count)``, computed when looked up."""
        return NeighbourTargets(self._schedule, self.neighbours, k, count)


class NeighbourTargets(Mapping[int, FloatArray]):
    """Neighbour -> its target states (``count``, 4) at steps ``k+1..k+count`` (read-only views,
    as :meth:`Mission.target_view`). Lazy: a neighbour's targets are only looked up when asked
    for (the controller needs them only for the neighbours it predicts a tail for)."""

    __slots__ = ("_count", "_k", "_keys", "_schedule")

    def __init__(self, schedule: _Schedule, keys: tuple[int, ...], k: int, count: int) -> None:
        self._schedule = schedule
        self._keys = keys
        self._k = k
        self._count = count

    def __getitem__(self, vid: int) -> FloatArray:
        if vid not in self._keys:
            raise KeyError(vid)
        return self._schedule.targets(vid, self._k, self._count)

    def __iter__(self) -> Iterator[int]:
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)

    def __contains__(self, vid: object) -> bool:
        return vid in self._keys


class _Schedule:
    """The formation schedule of one vehicle's mission, cached per formation segment.

    ``table[n]`` is the target state of a vehicle at step ``n`` for one formation:
    ``(p0 + v * (n * dt) + slot, v)``, computed with the same operations in the same order as
    the direct formula, so every slice is bit-identical to computing it for its ``k``. A table
    is a window of :data:`_MIN_ROWS` steps (or twice the horizon asked for) from the first step
    asked for; a step beyond it computes the next window, which replaces the old one in one
    assignment (a concurrent reader sees either; both hold the same values). Memory stays fixed
    however long the run."""

    __slots__ = (
        "_dt",
        "_last",
        "_neighbours",
        "_offsets",
        "_p0",
        "_scenario",
        "_tables",
        "_vel",
        "_vid",
    )

    _MIN_ROWS = 256

    def __init__(self, scenario: Scenario, vid: int, neighbours: tuple[int, ...]) -> None:
        self._scenario = scenario
        self._dt = scenario.timing.dt
        self._p0 = np.asarray(scenario.target.position, dtype=np.float64)
        self._vel = np.asarray(scenario.target.velocity, dtype=np.float64)
        self._neighbours = neighbours
        self._vid = vid
        self._last: tuple[int, Formation] | None = None  # (k, formation commanded at k)
        # (vid, id(formation)) -> (first step, (M, 4) targets of steps first..first+M-1)
        self._tables: dict[tuple[int, int], tuple[int, FloatArray]] = {}
        self._offsets: dict[int, tuple[Formation, Mapping[int, FloatArray]]] = {}

    def __reduce__(self) -> tuple[type[_Schedule], tuple[Scenario, int, tuple[int, ...]]]:
        return (_Schedule, (self._scenario, self._vid, self._neighbours))  # caches not pickled

    def formation(self, k: int) -> Formation:
        """The formation commanded at step ``k`` (the scenario's, at ``t = k * dt``)."""
        last = self._last
        if last is not None and last[0] == k:
            return last[1]
        f = self._scenario.formation_at(k * self._dt)
        self._last = (k, f)
        return f

    def targets(self, vid: int, k: int, count: int) -> FloatArray:
        f = self.formation(k)
        lo, hi = k + 1, k + 1 + count
        if lo < 0:  # before the run (not used by the nodes): the direct formula
            return _read_only(self._direct(f.offset(vid), lo, count))
        key = (vid, id(f))
        cached = self._tables.get(key)
        if cached is None or lo < cached[0] or hi > cached[0] + cached[1].shape[0]:
            rows = max(self._MIN_ROWS, 2 * count)
            cached = self._tables[key] = (lo, _read_only(self._direct(f.offset(vid), lo, rows)))
        first, table = cached
        return table[lo - first : hi - first]

    def _direct(self, slot: tuple[float, float], first: int, count: int) -> FloatArray:
        """Target states at steps ``first..first+count-1`` for ``slot`` (the original formula:
        ``p0 + v * t + slot``, ``t = step * dt``)."""
        t = (first + np.arange(count))[:, None] * self._dt
        out = np.empty((count, NX))
        out[:, :2] = self._p0 + self._vel * t + np.asarray(slot)
        out[:, 2:] = self._vel
        return out

    def offsets(self, k: int) -> Mapping[int, FloatArray]:
        f = self.formation(k)
        cached = self._offsets.get(id(f))
        if cached is not None and cached[0] is f:
            return cached[1]
        me = f.offset(self._vid)
        out = {}
        for j in self._neighbours:
            b = f.offset(j)
            out[j] = _read_only(np.array([me[0] - b[0], me[1] - b[1], 0.0, 0.0]))
        view: Mapping[int, FloatArray] = MappingProxyType(out)
        self._offsets[id(f)] = (f, view)
        return view


def _read_only(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def mission_for(scenario: Scenario, vid: int, setup: ModelSetup | None = None) -> Mission:
    """The mission of vehicle ``vid`` in ``scenario``; the model and terminal weight come from
    ``setup`` when it was computed from this scenario's inputs, else they are computed here
    (the same bits either way: agents/model_setup.py)."""
    t, v, w = scenario.timing, scenario.vehicle, scenario.weights
    Q, R = cost_weights(scenario)
    if setup is not None and setup.fits(v.damping, t.dt, Q, R):
        model = model_of_axis(setup.axis, v.damping, t.dt, v.u_max, v.v_max)
        P = np.array(setup.P)
    else:
        model = discretize(v.damping, t.dt, v.u_max, v.v_max)
        P = terminal_weight(model, Q, R)
    S = np.diag([w.s_position, w.s_position, w.s_velocity, w.s_velocity])
    weights = QpWeights(Q, R, P, S, w.slack_linear, w.slack_quadratic)
    rc = scenario.reconfiguration
    controller = ControllerConfig(
        model=model,
        weights=weights,
        horizon=t.horizon,
        neighbours=scenario.neighbours(vid),
        d_min=scenario.safety.d_min,
        mu=rc.mu,
        tail_length=min(rc.max_age, t.horizon),
        algorithm=scenario.algorithm,
        use_tube=rc.tube,
        lost_after=rc.lost_after,
        max_age=rc.max_age,
        planes=_plane_start(scenario, vid) if rc.planes else None,
    )
    detector = DetectorParams(
        t_c=scenario.channels.t_c, recovery_hold=rc.recovery_hold, lost_after=rc.lost_after
    )
    return Mission(scenario, vid, model, controller, detector)


def _plane_start(scenario: Scenario, vid: int) -> PlaneStart:
    """The initial positions the planes start from (m): ours and our neighbours'."""
    own = scenario.vehicle_init(vid).position
    others = {j: scenario.vehicle_init(j).position for j in scenario.neighbours(vid)}
    return PlaneStart((own[0], own[1]), {j: (p[0], p[1]) for j, p in others.items()})


def channel_params(scenario: Scenario) -> tuple[ChannelParams, ChannelParams]:
    """The nominal (fast, slow) channel behaviour of the scenario."""
    ch = scenario.channels
    return (
        ChannelParams(ch.fast_latency, ch.fast_jitter, ch.fast_loss),
        ChannelParams(ch.slow_latency, ch.slow_jitter, ch.slow_loss),
    )
