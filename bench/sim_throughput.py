"""Throughput of the simulated-time runner (``orchestrator.sim.run_sim``) on the paper scenario.

Three cases, as in the paper's comparison: fault-free, the scripted fault under Algorithm 1
(naive) and under Algorithm 2 (reconfigurable). Each is run ``runs`` times; the median wall time
gives vehicle-steps per second. The baseline is a bare loop of the plant integration only
(``x = A x + B u`` through ``DiscreteModel.step``, the same call the runner makes) over the same
number of vehicle-steps, timed in the same run: the ratio shows what everything else (controller,
fault detector, codec, in-memory bus) costs on top of integrating the plants.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from rich.table import Table

from agents.mission import mission_for
from agents.scenario import Algorithm, Scenario, load_scenario
from bench.stats import median
from orchestrator.sim import run_sim

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_triangle.toml"


@dataclass
class SimCase:
    name: str
    scenario: Scenario
    vehicle_steps: int
    wall_s: list[float] = field(default_factory=list)
    baseline_s: list[float] = field(default_factory=list)
    problems: Counter[str] = field(default_factory=Counter)  # of the last run

    @property
    def wall(self) -> float:
        return median(self.wall_s)

    @property
    def baseline(self) -> float:
        return median(self.baseline_s)

    @property
    def rate(self) -> float:
        """Vehicle-steps per second (median run)."""
        return self.vehicle_steps / self.wall

    @property
    def baseline_rate(self) -> float:
        return self.vehicle_steps / self.baseline

    @property
    def cost_ratio(self) -> float:
        """Runner wall time over the bare plant loop's for the same vehicle-steps."""
        return self.wall / self.baseline


def paper_cases(scenario: Scenario | None = None, duration: float | None = None) -> list[SimCase]:
    """The three cases of the paper's comparison; ``duration`` (s) shortens the runs."""
    sc = scenario if scenario is not None else load_scenario(SCENARIO)
    if duration is not None:
        sc = replace(sc, timing=replace(sc.timing, duration=duration))
    variants = [
        ("fault-free", sc.without_faults()),
        ("fault, Algorithm 1", sc.with_algorithm(Algorithm.NAIVE)),
        ("fault, Algorithm 2", sc.with_algorithm(Algorithm.RECONFIGURABLE)),
    ]
    return [SimCase(name, s, s.steps * len(s.vehicle_ids)) for name, s in variants]


def plant_loop(scenario: Scenario) -> float:
    """Wall time (s) of integrating every plant of ``scenario`` over its steps, nothing else."""
    ids = scenario.vehicle_ids
    missions = [mission_for(scenario, vid) for vid in ids]
    models = [m.model for m in missions]
    states = [m.initial_state() for m in missions]
    u = np.array([0.1, -0.1])
    t0 = time.perf_counter()
    for _ in range(scenario.steps):
        for n in range(len(ids)):
            states[n] = models[n].step(states[n], u)
    return time.perf_counter() - t0


def run_sim_bench(cases: list[SimCase], runs: int = 3, baseline_repeats: int = 5) -> list[SimCase]:
    """Run every case ``runs`` times, interleaving the plant-only baseline."""
    for _ in range(runs):
        for case in cases:
            record = run_sim(case.scenario)
            case.wall_s.append(record.wall_s)
            case.problems = Counter(record.problems)
            for _ in range(baseline_repeats):
                case.baseline_s.append(plant_loop(case.scenario))
    return cases


COLUMNS = (
    "case",
    "vehicle-\nsteps",
    "wall\nmedian s",
    "wall\nmin..max s",
    "vehicle-\nsteps/s",
    "ms per\nvehicle-step",
    "plant-only\nvehicle-steps/s",
    "cost vs\nplant-only",
    "problems (last run)",
)


def _problems(c: Counter[str]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items()))


def table_rows(cases: list[SimCase]) -> list[list[str]]:
    rows = []
    for c in cases:
        rows.append(
            [
                c.name,
                str(c.vehicle_steps),
                f"{c.wall:.3f}",
                f"{min(c.wall_s):.3f}..{max(c.wall_s):.3f}",
                f"{c.rate:,.0f}",
                f"{c.wall / c.vehicle_steps * 1e3:.3f}",
                f"{c.baseline_rate:,.0f}",
                f"{c.cost_ratio:,.0f}x",
                _problems(c.problems),
            ]
        )
    total_steps = sum(c.vehicle_steps for c in cases)
    total_wall = sum(c.wall for c in cases)
    total_base = sum(c.baseline for c in cases)
    rows.append(
        [
            "paper comparison (sum of 3)",
            str(total_steps),
            f"{total_wall:.3f}",
            "",
            f"{total_steps / total_wall:,.0f}",
            f"{total_wall / total_steps * 1e3:.3f}",
            f"{total_steps / total_base:,.0f}",
            f"{total_wall / total_base:,.0f}x",
            "",
        ]
    )
    return rows


def sim_table(cases: list[SimCase]) -> Table:
    runs = len(cases[0].wall_s) if cases else 0
    name = cases[0].scenario.name if cases else ""
    table = Table(
        title=f"3. Simulated-time runner throughput: {name} (median of {runs} runs each)",
        title_justify="left",
    )
    for i, col in enumerate(COLUMNS):
        table.add_column(col, justify="left" if i in (0, len(COLUMNS) - 1) else "right")
    for row in table_rows(cases):
        table.add_row(*row)
    return table
