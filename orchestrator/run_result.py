"""One run as numpy arrays: what :class:`orchestrator.sim.RunRecord` recorded, by step and vehicle.

Axes: ``T`` recorded times (``times[k] = k dt``, s; a simulated run also records the state after
its last step, so ``T = steps + 1``), ``N`` vehicles in id order (:attr:`RunResult.ids`), ``P``
vehicle pairs ``(i, j)``, ``i < j``, in id order. Positions (m) and velocities (m/s) are in the
world frame (the scenario's ``x``, ``y`` axes); inputs are accelerations (m/s^2) in the same
frame. Positions are the true plant states of the record (complete: a dead vehicle's coast
included); everything else comes from the telemetry rows (one per vehicle and step), so a time
at which a vehicle reported no row holds NaN, ``""`` or ``False``. Nothing is recomputed: the
arrays are the record's, laid out (see docs/api.md).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from agents.scenario import Scenario
from bus.messages import TelemetryMsg
from orchestrator.metrics import pair_distances
from orchestrator.run_record import RunRecord

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "RunFrames",
    "RunResult",
    "TelemetryFields",
    "result_of_record",
    "result_of_rows",
    "run_frames",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
StrArray = npt.NDArray[np.str_]


@dataclass(frozen=True, slots=True)
class TelemetryFields:
    """What one telemetry row says of one vehicle at one step (a record's row or a file's)."""

    step: int
    vehicle: int
    state: Sequence[float]  # (4,) px, py (m), vx, vy (m/s), world frame, at t_step
    applied: Sequence[float]  # (2,) m/s^2 over [t_step, t_step+1)
    mode: str  # bus.messages.VehicleMode value
    problem: str  # P1, P3, fallback, failsafe, watchdog...
    faulty: Sequence[int]  # V_F: the neighbours it believes faulty
    lost: Sequence[int]  # the neighbours silent on both channels
    info_age: Mapping[int, int]  # neighbour -> age (steps) of the plan it used


@dataclass(frozen=True)
class RunResult:
    """A run's arrays (see the module docstring for the axes, units and frames)."""

    scenario: Scenario
    mode: str  # "sim" or "live"
    ids: tuple[int, ...]
    times: FloatArray  # (T,) s
    positions: FloatArray  # (T, N, 2) m, world frame, true states
    velocities: FloatArray  # (T, N, 2) m/s, world frame; NaN without a telemetry row
    inputs: FloatArray  # (T, N, 2) m/s^2 applied over [t_k, t_k+1); NaN without a row
    modes: StrArray  # (T, N) VehicleMode values ("normal", "faulty", ...); "" without a row
    problems: StrArray  # (T, N) P1 / P3 / fallback / failsafe / watchdog; "" without a row
    info_ages: FloatArray  # (T, N, N) steps: age of the plan of j that i used; NaN if none
    faulty: BoolArray  # (T, N, N) j is in i's V_F (i believes j's fast channel failed)
    lost: BoolArray  # (T, N, N) i holds j lost (silent on both channels)
    pairs: tuple[tuple[int, int], ...]  # (P,) vehicle id pairs, i < j
    linked: BoolArray  # (P,) the pair is a link of the interaction graph
    distances: FloatArray  # (T, P) m, true distance of each pair
    summary: dict[str, Any]  # orchestrator.results.summarize of the run (summary.json)
    events: tuple[dict[str, Any], ...] = ()  # injected faults: {"t", "kind", "vehicle", ...}
    record: RunRecord | None = field(default=None, repr=False)  # None when read from files

    @property
    def d_min(self) -> float:
        """The safety distance (m) of the scenario."""
        return self.scenario.safety.d_min

    def index(self, vehicle: int) -> int:
        """Position of vehicle id ``vehicle`` on the ``N`` axis; KeyError when absent."""
        try:
            return self.ids.index(vehicle)
        except ValueError:
            raise KeyError(f"no vehicle {vehicle} in {list(self.ids)}") from None

    def pair_index(self, i: int, j: int) -> int:
        """Position of the pair ``{i, j}`` on the ``P`` axis; KeyError when absent."""
        try:
            return self.pairs.index((min(i, j), max(i, j)))
        except ValueError:
            raise KeyError(f"no pair {i}-{j}") from None

    @property
    def safe(self) -> bool:
        """Every pair stayed at or above ``d_min`` at every recorded time."""
        value = self.summary.get("min_distance")
        return value is not None and value >= self.d_min

    def to_pandas(self) -> RunFrames:
        """The arrays as tidy pandas frames (ImportError without pandas: the ``api`` extra)."""
        return run_frames(self)


def _fields_of(row: TelemetryMsg, problem: str) -> TelemetryFields:
    return TelemetryFields(
        step=row.step,
        vehicle=row.sender,
        state=np.asarray(row.state, dtype=np.float64).tolist(),
        applied=np.asarray(row.applied, dtype=np.float64).tolist(),
        mode=row.mode.value,
        problem=problem,
        faulty=row.faulty_neighbours,
        lost=row.lost_neighbours,
        info_age=row.info_age,
    )


def result_of_record(record: RunRecord, summary: Mapping[str, Any] | None = None) -> RunResult:
    """The arrays of ``record``; ``summary`` defaults to
    :func:`orchestrator.results.summarize` of it."""
    if summary is None:
        from orchestrator.results import summarize

        summary = summarize(record)
    problems = list(record.problems)
    rows = [
        _fields_of(row, problems[n] if n < len(problems) else row.problem)
        for n, row in enumerate(record.telemetry)
    ]
    return result_of_rows(
        record.scenario,
        record.mode,
        record.ids,
        record.times,
        record.positions,
        rows,
        summary,
        record.events,
        record,
    )


def result_of_rows(
    scenario: Scenario,
    mode: str,
    ids: Sequence[int],
    times: FloatArray,
    positions: FloatArray,
    rows: Iterable[TelemetryFields],
    summary: Mapping[str, Any],
    events: Iterable[Mapping[str, Any]] = (),
    record: RunRecord | None = None,
) -> RunResult:
    """Lay telemetry ``rows`` out on the ``(T, N)`` grid of ``times`` and ``ids``; rows of
    other vehicles or of steps outside ``0 <= step < T`` are left out, a later row for the same
    (vehicle, step) wins."""
    ids = tuple(ids)
    n_t, n_v = times.shape[0], len(ids)
    index = {vid: n for n, vid in enumerate(ids)}
    velocities = np.full((n_t, n_v, 2), np.nan)
    inputs = np.full((n_t, n_v, 2), np.nan)
    modes = [[""] * n_v for _ in range(n_t)]
    problems = [[""] * n_v for _ in range(n_t)]
    ages = np.full((n_t, n_v, n_v), np.nan)
    faulty = np.zeros((n_t, n_v, n_v), dtype=bool)
    lost = np.zeros((n_t, n_v, n_v), dtype=bool)
    for row in rows:
        n = index.get(row.vehicle)
        k = row.step
        if n is None or not 0 <= k < n_t:
            continue
        velocities[k, n] = _floats(row.state[2:4])
        inputs[k, n] = _floats(row.applied[:2])
        modes[k][n] = row.mode
        problems[k][n] = row.problem
        ages[k, n] = np.nan
        faulty[k, n] = False
        lost[k, n] = False
        for j, age in row.info_age.items():
            if j in index:
                ages[k, n, index[j]] = float(age)
        for j in row.faulty:
            if j in index:
                faulty[k, n, index[j]] = True
        for j in row.lost:
            if j in index:
                lost[k, n, index[j]] = True
    pairs = tuple((a, b) for n, a in enumerate(ids) for b in ids[n + 1 :])
    links = set(scenario.edges)
    dist = pair_distances(positions)
    distances = np.empty((n_t, len(pairs)))
    for p, (a, b) in enumerate(pairs):
        distances[:, p] = dist[:, index[a], index[b]]
    return RunResult(
        scenario=scenario,
        mode=mode,
        ids=ids,
        times=np.asarray(times, dtype=np.float64),
        positions=np.asarray(positions, dtype=np.float64),
        velocities=velocities,
        inputs=inputs,
        modes=_strings(modes, n_v),
        problems=_strings(problems, n_v),
        info_ages=ages,
        faulty=faulty,
        lost=lost,
        pairs=pairs,
        linked=np.array([p in links for p in pairs], dtype=bool),
        distances=distances,
        summary=dict(summary),
        events=tuple(dict(ev) for ev in events),
        record=record,
    )


def _floats(values: Sequence[float | None]) -> list[float]:
    return [np.nan if v is None else float(v) for v in values]


def _strings(table: list[list[str]], columns: int) -> StrArray:
    width = max((len(s) for row in table for s in row), default=1)
    return np.array(table, dtype=f"<U{max(width, 1)}").reshape(len(table), columns)


@dataclass(frozen=True)
class RunFrames:
    """The tidy frames of one run (their columns and units: docs/api.md)."""

    vehicles: pd.DataFrame
    pairs: pd.DataFrame
    neighbours: pd.DataFrame
    events: pd.DataFrame


def run_frames(result: RunResult) -> RunFrames:
    """The frames of ``result``; ImportError (with the install hint) without pandas."""
    try:
        import pandas as pd
    except ImportError as exc:
        raise ImportError("to_pandas needs pandas: pip install -e '.[api]'") from exc
    n_t, n_v = result.times.shape[0], len(result.ids)
    steps = np.arange(n_t)
    vehicles = pd.DataFrame(
        {
            "t": np.repeat(result.times, n_v),
            "step": np.repeat(steps, n_v),
            "vehicle": np.tile(np.array(result.ids), n_t),
            "x": result.positions[:, :, 0].ravel(),
            "y": result.positions[:, :, 1].ravel(),
            "vx": result.velocities[:, :, 0].ravel(),
            "vy": result.velocities[:, :, 1].ravel(),
            "ux": result.inputs[:, :, 0].ravel(),
            "uy": result.inputs[:, :, 1].ravel(),
            "mode": result.modes.ravel(),
            "problem": result.problems.ravel(),
        }
    )
    n_p = len(result.pairs)
    pair_i = np.array([i for i, _ in result.pairs], dtype=np.int64)
    pair_j = np.array([j for _, j in result.pairs], dtype=np.int64)
    pairs = pd.DataFrame(
        {
            "t": np.repeat(result.times, n_p),
            "step": np.repeat(steps, n_p),
            "i": np.tile(pair_i, n_t),
            "j": np.tile(pair_j, n_t),
            "linked": np.tile(result.linked, n_t),
            "distance": result.distances.ravel(),
        }
    )
    edges = [
        (result.index(a), result.index(b))
        for i, j in result.scenario.edges
        for a, b in ((i, j), (j, i))
    ]
    rows = np.array(edges, dtype=np.int64).reshape(-1, 2)
    n_e = rows.shape[0]
    ids = np.array(result.ids)
    neighbours = pd.DataFrame(
        {
            "t": np.repeat(result.times, n_e),
            "step": np.repeat(steps, n_e),
            "vehicle": np.tile(ids[rows[:, 0]], n_t),
            "neighbour": np.tile(ids[rows[:, 1]], n_t),
            "info_age": result.info_ages[:, rows[:, 0], rows[:, 1]].ravel(),
            "faulty": result.faulty[:, rows[:, 0], rows[:, 1]].ravel(),
            "lost": result.lost[:, rows[:, 0], rows[:, 1]].ravel(),
        }
    )
    events = pd.DataFrame(
        list(result.events), columns=None if result.events else ["t", "kind", "vehicle"]
    )
    return RunFrames(vehicles, pairs, neighbours, events)
