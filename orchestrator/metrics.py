"""Run metrics, measured on the true states: pure functions of recorded arrays.

Positions are metres in the world frame; times are seconds on the shared time axis.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.scenario import Scenario
from bus.messages import TelemetryMsg

FloatArray = npt.NDArray[np.float64]


def pair_key(i: int, j: int) -> str:
    return f"{min(i, j)}-{max(i, j)}"


def pair_distances(positions: FloatArray) -> FloatArray:
    """``(T, N, 2)`` positions -> ``(T, N, N)`` distances (m)."""
    d = positions[:, :, None, :] - positions[:, None, :, :]
    return np.asarray(np.linalg.norm(d, axis=-1))


@dataclass(frozen=True, slots=True)
class DistanceStats:
    min_distance: float  # m, over all pairs and recorded steps
    min_distance_pairs: dict[str, float]  # "i-j" -> m
    steps_below_d_min: int  # steps at which some pair is closer than d_min


def distance_stats(ids: Sequence[int], positions: FloatArray, d_min: float) -> DistanceStats:
    dist = pair_distances(positions)
    n = len(ids)
    pairs: dict[str, float] = {}
    below = np.zeros(dist.shape[0], dtype=bool)
    for a in range(n):
        for b in range(a + 1, n):
            series = dist[:, a, b]
            pairs[pair_key(ids[a], ids[b])] = float(series.min())
            below |= series < d_min
    return DistanceStats(
        min_distance=min(pairs.values()) if pairs else float("inf"),
        min_distance_pairs=pairs,
        steps_below_d_min=int(below.sum()),
    )


@dataclass(frozen=True, slots=True)
class LinkedDistanceStats:
    """Distance figures of the linked pairs (the paper's safety claim) and of the others."""

    min_distance_linked: float  # m, over linked pairs and recorded steps; inf without links
    steps_below_d_min_linked: int  # steps at which some linked pair is closer than d_min
    min_distance_unlinked: float | None  # m, over the other pairs; None when all are linked


def linked_distance_stats(
    ids: Sequence[int],
    positions: FloatArray,
    d_min: float,
    links: Iterable[tuple[int, int]],
) -> LinkedDistanceStats:
    """Distance figures split by the interaction graph: ``links`` are the linked pairs
    (``(i, j)`` in either order), every other pair of ``ids`` is unlinked. ``positions`` is
    ``(T, N, 2)`` in m, in the order of ``ids``; ``d_min`` in m. ValueError for a link to an
    id not in ``ids`` or to itself."""
    index = {vid: n for n, vid in enumerate(ids)}
    linked: set[tuple[int, int]] = set()
    for i, j in links:
        if i not in index or j not in index or i == j:
            raise ValueError(f"link ({i}, {j}) is not a pair of the vehicles {list(ids)}")
        linked.add((min(index[i], index[j]), max(index[i], index[j])))
    dist = pair_distances(positions)
    below = np.zeros(dist.shape[0], dtype=bool)
    min_linked = float("inf")
    min_unlinked: float | None = None
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            series = dist[:, a, b]
            if (a, b) in linked:
                min_linked = min(min_linked, float(series.min()))
                below |= series < d_min
            else:
                low = float(series.min())
                min_unlinked = low if min_unlinked is None else min(min_unlinked, low)
    return LinkedDistanceStats(
        min_distance_linked=min_linked,
        steps_below_d_min_linked=int(below.sum()),
        min_distance_unlinked=min_unlinked,
    )


def formation_errors(
    scenario: Scenario, ids: Sequence[int], positions: FloatArray, times: FloatArray
) -> FloatArray:
    """``(T, E)`` formation errors (m): ``|p_i - p_j - r_ij(t)|`` per link per recorded step."""
    index = {v: n for n, v in enumerate(ids)}
    edges = scenario.edges
    out = np.empty((times.shape[0], len(edges)))
    for t_i, t in enumerate(times):
        for e, (i, j) in enumerate(edges):
            r = scenario.desired_offset(i, j, float(t))
            rel = positions[t_i, index[i]] - positions[t_i, index[j]]
            out[t_i, e] = float(np.hypot(rel[0] - r[0], rel[1] - r[1]))
    return out


def rms(values: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values.size else 0.0


def percentiles_ms(samples: Iterable[float]) -> dict[str, float]:
    arr = np.asarray(list(samples), dtype=np.float64)
    if arr.size == 0:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0}
    return {
        "p50": round(float(np.percentile(arr, 50)), 4),
        "p99": round(float(np.percentile(arr, 99)), 4),
        "max": round(float(arr.max()), 4),
    }


@dataclass(frozen=True, slots=True)
class Detection:
    vehicle: int
    suspect: int  # the vehicle whose channel failed (== vehicle for its own fault)
    injected_at: float  # s
    detected_at: float | None  # s; None = never detected
    latency_s: float | None
    restored_at: float | None = None  # s, when the script restored the channel (None: never)
    expected: bool = True  # the fault lasted the detector's bound T_c + dt (or was not undone)

    @property
    def missed(self) -> bool:
        """Not detected though the fault lasted long enough to be (a fault undone sooner is
        not a miss)."""
        return self.detected_at is None and self.expected

    def to_dict(self) -> dict[str, object]:
        return {
            "vehicle": self.vehicle,
            "suspect": self.suspect,
            "injected_at": round(self.injected_at, 9),
            "detected_at": None if self.detected_at is None else round(self.detected_at, 9),
            "latency_s": None if self.latency_s is None else round(self.latency_s, 9),
            "restored_at": None if self.restored_at is None else round(self.restored_at, 9),
            "expected": self.expected,
        }


def detection_missed(row: Mapping[str, object]) -> bool:
    """Whether a detection row of a summary (:meth:`Detection.to_dict`) is a miss."""
    return row.get("detected_at") is None and row.get("expected", True) is True


DetectorSeries = dict[int, list[tuple[float, frozenset[int], bool]]]


def detector_series(telemetry: Iterable[TelemetryMsg]) -> DetectorSeries:
    """Per vehicle, in time order: ``(t, V_F, own fast-channel fault)`` from its telemetry."""
    series: DetectorSeries = {}
    for row in telemetry:
        series.setdefault(row.sender, []).append(
            (float(row.t), frozenset(row.faulty_neighbours), not row.fast_ok)
        )
    for rows in series.values():
        rows.sort(key=lambda item: item[0])
    return series


def _fast_spans(scenario: Scenario) -> list[tuple[int, float, float | None, float | None]]:
    """Every scripted fast-channel failure: ``(vehicle, failed at, restored at, next failure
    at)`` (s; None: never)."""
    events = sorted(
        (ev for ev in scenario.faults if ev.channel.value == "fast"), key=lambda ev: ev.at
    )
    spans = []
    for n, ev in enumerate(events):
        if ev.action.value != "fail":
            continue
        later = [e for e in events[n + 1 :] if e.vehicle == ev.vehicle]
        restored = next((e.at for e in later if e.action.value == "restore"), None)
        again = next((e.at for e in later if e.action.value == "fail"), None)
        spans.append((ev.vehicle, ev.at, restored, again))
    return spans


def detections(
    scenario: Scenario,
    vf_series: Mapping[int, Sequence[tuple[float, frozenset[int], bool]]],
) -> list[Detection]:
    """For every scripted fast-channel failure of vehicle ``f`` at ``t_f``: when the vehicles
    involved noticed it. ``vf_series[v]`` lists ``(t, V_F, own_fault)`` per step of vehicle
    ``v``. ``f`` detects when it declares its own fault; a neighbour ``j`` when ``f`` enters
    its ``V_F``; both the first step at or after ``t_f``, and no later than ``T_c + dt`` after
    the channel's restore or the next failure of ``f`` (a later fault's detection is its own).
    A failure restored within ``T_c + dt`` need not be detected (``expected`` false)."""
    bound = scenario.channels.t_c + scenario.timing.dt
    out: list[Detection] = []
    for f, at, restored, again in _fast_spans(scenario):
        ends = [t for t in (None if restored is None else restored + bound, again) if t is not None]
        until = min(ends) if ends else float("inf")
        expected = restored is None or restored - at >= bound - 1e-9
        involved = [(f, f), *((j, f) for j in scenario.neighbours(f))]
        for vehicle, suspect in involved:
            found = None
            for t, vf, own in vf_series.get(vehicle, ()):
                if t + 1e-9 < at:
                    continue
                if t >= until - 1e-9:
                    break
                hit = own if vehicle == suspect else (suspect in vf and not own)
                if hit:
                    found = t
                    break
            latency = None if found is None else found - at
            out.append(Detection(vehicle, suspect, at, found, latency, restored, expected))
    return out
