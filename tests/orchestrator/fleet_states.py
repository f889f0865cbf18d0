"""Fleet states for the dashboard tests: telemetry rows and a fleet flying its scenario."""

from __future__ import annotations

import numpy as np

from agents.scenario import Scenario
from bus.messages import Channel, TelemetryMsg, VehicleMode
from orchestrator.fleet_state import FleetState, ProcessState


def tm(
    vid: int,
    step: int,
    pos: tuple[float, float],
    *,
    mode: VehicleMode = VehicleMode.NORMAL,
    vf: tuple[int, ...] = (),
    lost: tuple[int, ...] = (),
    ages: dict[int, int] | None = None,
    fast_ok: bool = True,
    solve_ms: float = 0.5,
    qp_failures: int = 0,
    misses: int = 0,
) -> TelemetryMsg:
    return TelemetryMsg(
        sender=vid,
        boot=100 + vid,
        step=step,
        t=step * 0.1,
        state=np.array([pos[0], pos[1], 1.0, 0.0]),
        applied=np.zeros(2),
        mode=mode,
        faulty_neighbours=vf,
        lost_neighbours=lost,
        info_age=ages if ages is not None else {},
        solve_ms=solve_ms,
        qp_status="solved",
        fast_ok=fast_ok,
        slow_ok=True,
        deadline_misses=misses,
        qp_failures=qp_failures,
    )


def flying(scenario: Scenario, steps: int, *, events: int = 0) -> FleetState:
    """``scenario``'s fleet after ``steps`` steps on its target slots (vehicle 1 a little
    off), every process running, the first vehicle's fast channel failed at 1 s, and
    ``events`` more event lines of the kinds a run logs."""
    s = FleetState.from_scenario(scenario)
    for vid in scenario.vehicle_ids:
        s.set_process(vid, ProcessState.STARTING, -1.0)
        s.set_process(vid, ProcessState.RUNNING, -1.0)
    s.log(-1.0, "start", f"start epoch broadcast to {len(scenario.vehicle_ids)} vehicles")
    first = scenario.vehicle_ids[0]
    for step in sorted({*range(0, steps + 1, 5), steps}):
        if step >= 10 and not s.vehicles[first].fast_failed:
            s.set_channel(first, Channel.FAST, True, 1.0)
        for vid in scenario.vehicle_ids:
            x, y = scenario.target_position(vid, step * scenario.timing.dt)
            faulty = step >= 10 and vid != first and first in scenario.neighbours(vid)
            s.on_telemetry(
                tm(
                    vid,
                    step,
                    (x + (0.3 if vid == first else 0.0), y),
                    mode=VehicleMode.NEIGHBOUR_FAULTY if faulty else VehicleMode.NORMAL,
                    vf=(first,) if faulty else (),
                    ages={j: 1 for j in scenario.neighbours(vid)},
                )
            )
    kinds = ("detect", "recover", "inject", "process", "refused")
    for n in range(events):
        s.log(1.0 + 0.1 * n, kinds[n % len(kinds)], f"vehicle {first}: note number {n:03d}")
    return s


def argv_of(vid: int) -> tuple[str, ...]:
    """A vehicle's command line as long as a real one in a test's folder."""
    folder = "/tmp/pytest-of-someone/pytest-12/test_external0"
    return (
        "/work/repo/.venv/bin/python", "-m", "agents", f"{folder}/paper_triangle.toml",
        "--vehicle", str(vid), "--namespace", "f0123456789", "--run-id", "0123456789abcdef",
        "--algorithm", "reconfigurable", "--speed", "1.0", "--stagger", "0.5",
        "--connect", "tcp/127.0.0.1:40123", "--credentials", f"{folder}/creds/vehicle-{vid}.json",
    )  # fmt: skip
