"""What the pictures mark on a run's time axis: fault spans, mode segments, detections.

Pure functions of a :class:`orchestrator.run_result.RunResult` (times in s on the shared axis).
A fault span runs from the event that starts it to the one that ends it, or to the end of the
run: ``fail_<channel>`` / ``degrade_<channel>`` to ``restore_<channel>`` of the same vehicle and
channel, ``kill`` to ``restart``, ``stop`` to ``cont``, ``hang`` to ``restart``. Events of a live
run injected from the keyboard (``"source": "key"``) count like scripted ones; events marked
``"skipped"`` (the process was not running) start nothing.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from orchestrator.run_result import RunResult

__all__ = ["Detected", "FaultSpan", "ModeSegment", "detections", "fault_spans", "mode_segments"]

_ENDS = {"kill": "restart", "stop": "cont", "hang": "restart"}


@dataclass(frozen=True, slots=True)
class FaultSpan:
    """One injected fault of ``vehicle`` from ``start`` to ``end`` (s)."""

    vehicle: int
    what: str  # "fail fast", "degrade slow", "kill", "stop", "hang", ...
    start: float
    end: float
    source: str  # "script" or "key"

    @property
    def channel(self) -> str | None:
        """``"fast"`` / ``"slow"`` for a channel fault, None for a process fault."""
        return self.what.split()[1] if " " in self.what else None


@dataclass(frozen=True, slots=True)
class ModeSegment:
    """Vehicle ``vehicle`` reported ``mode`` from ``start`` to ``end`` (s)."""

    vehicle: int
    mode: str
    start: float
    end: float


@dataclass(frozen=True, slots=True)
class Detected:
    """``vehicle`` noticed the fast-channel fault of ``suspect`` (itself: its own) at ``t``."""

    vehicle: int
    suspect: int
    t: float


def _key(kind: str, vehicle: int) -> tuple[str, int] | None:
    """What an event ``kind`` starts, as the key its ending event closes (None: nothing)."""
    action, _, channel = kind.partition("_")
    if channel and action in ("fail", "degrade"):
        return (f"restore_{channel}", vehicle)
    if kind in _ENDS:
        return (_ENDS[kind], vehicle)
    return None


def fault_spans(events: Iterable[Mapping[str, Any]], end: float) -> list[FaultSpan]:
    """The fault spans of ``events`` (event rows in time order), open ones closed at ``end``."""
    spans: list[FaultSpan] = []
    open_: dict[tuple[str, int], list[tuple[float, str, str]]] = {}
    for ev in events:
        kind, t, vid = ev.get("kind"), ev.get("t"), ev.get("vehicle")
        if not isinstance(kind, str) or not isinstance(t, int | float) or not isinstance(vid, int):
            continue
        if ev.get("skipped"):
            continue
        for start, what, source in open_.pop((kind, vid), []):
            spans.append(FaultSpan(vid, what, start, float(t), source))
        key = _key(kind, vid)
        if key is not None:
            what = kind.replace("_", " ")
            open_.setdefault(key, []).append((float(t), what, str(ev.get("source", "script"))))
    for (_, vid), starts in open_.items():
        spans += [FaultSpan(vid, what, start, end, source) for start, what, source in starts]
    return sorted(spans, key=lambda s: (s.start, s.vehicle, s.what))


def mode_segments(result: RunResult) -> list[ModeSegment]:
    """Per vehicle, the runs of equal reported mode; a step without a row ends a run."""
    out: list[ModeSegment] = []
    times = result.times
    dt = result.scenario.timing.dt
    for n, vid in enumerate(result.ids):
        column = result.modes[:, n]
        start = 0
        for k in range(1, len(column) + 1):
            if k < len(column) and column[k] == column[start]:
                continue
            if column[start]:
                t0, t1 = float(times[start]), float(times[k - 1]) + dt
                out.append(ModeSegment(vid, str(column[start]), t0, t1))
            start = k
    return out


def detections(result: RunResult) -> list[Detected]:
    """The detections of the run's summary (those that happened), in time order."""
    found = [
        Detected(int(d["vehicle"]), int(d["suspect"]), float(d["detected_at"]))
        for d in result.summary.get("detections", ())
        if d.get("detected_at") is not None
    ]
    return sorted(found, key=lambda d: (d.t, d.vehicle))
