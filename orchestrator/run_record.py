"""What a run produced, simulated or live: the record that metrics and result files read
(times in s, true positions in m, the telemetry rows, message counters, injected events).
Data only: the live orchestrator builds one without importing the vehicle code."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.scenario import Scenario
from bus.messages import TelemetryMsg

FloatArray = npt.NDArray[np.float64]


@dataclass
class RunRecord:
    """Everything a run produced, for metrics and result files."""

    scenario: Scenario
    mode: str  # "sim" or "live"
    ids: tuple[int, ...]
    times: FloatArray  # (T,) s, step times plus the final time
    positions: FloatArray  # (T, N, 2) true positions, m
    telemetry: list[TelemetryMsg] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)  # per telemetry row: P1/P3/fallback/...
    messages: dict[str, int] = field(default_factory=dict)
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    events: list[dict[str, object]] = field(default_factory=list)
