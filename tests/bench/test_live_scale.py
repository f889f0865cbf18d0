"""bench/live_scale.py's baseline: the bare timing loop at the fleet's control phases."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from agents.runtime import control_phase
from bench import timing_loop
from bench.live_scale import grid_scenario


def test_the_loop_reports_every_phase_and_the_worst(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "loop.json"
    monkeypatch.setattr(sys, "argv", ["timing_loop", "0.05", "0.5", str(out), "0,0.25,0.5"])
    assert timing_loop.main() == 0
    result = json.loads(out.read_text())
    assert result["steps"] == 10 and result["phases"] == 3
    # phase 0's misses are among the phases the worst is taken over (counts, not timings)
    assert 0 <= result["misses"] <= result["worst_misses"] <= result["steps"]
    assert result["late_ms_p50"] <= result["late_ms_p99"] <= result["late_ms_max"]


@pytest.mark.parametrize("n", [8, 32])
def test_a_staggered_grid_spreads_its_phases_over_half_a_step(n: int) -> None:
    sc = grid_scenario(n, 10.0)
    phases = [control_phase(sc, v, 0.5) for v in sc.vehicle_ids]
    assert phases[0] == 0.0
    assert phases == sorted(phases) and len(set(phases)) == n
    assert phases[-1] == pytest.approx(0.5 * (n - 1) / n)
