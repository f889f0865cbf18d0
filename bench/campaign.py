"""Throughput of the Monte Carlo safety campaign (``fleet campaign``).

A campaign of ``runs`` draws of ``scenarios/campaign_triangle.toml`` is flown twice in the same
benchmark run: on ``jobs`` spawn-started worker processes (the command's default, one per CPU)
and, as the baseline, in this process one run after the other (``--jobs 1``). Both give the
same results (checked); the table shows the wall times, the speed-up, the median wall time of
one draw (both algorithms) and the extrapolated wall time of 1,000 runs. The parallel figure
includes the workers' start-up (spawn and imports), which a short campaign does not amortise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rich.table import Table

from agents.scenario import Scenario, load_scenario
from bench.stats import median
from orchestrator.campaign import CampaignResult, default_jobs, run_campaign

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "campaign_triangle.toml"


@dataclass(frozen=True, slots=True)
class CampaignBench:
    runs: int
    jobs: int
    parallel: CampaignResult
    serial: CampaignResult
    identical: bool  # the two campaigns gave the same per-run results

    @property
    def speedup(self) -> float:
        return self.serial.wall_s / self.parallel.wall_s

    @property
    def run_median_s(self) -> float:
        return median(self.serial.run_wall_s)

    @property
    def per_1000_s(self) -> float:
        """Extrapolated wall time (s) of 1,000 runs at the parallel rate."""
        return 1000.0 * self.parallel.wall_s / self.runs


def run_campaign_bench(
    runs: int, jobs: int | None = None, scenario: Scenario | None = None, seed: int = 1
) -> CampaignBench:
    sc = scenario if scenario is not None else load_scenario(SCENARIO)
    jobs = jobs if jobs is not None else default_jobs()
    parallel = run_campaign(sc, runs, seed, jobs)
    serial = run_campaign(sc, runs, seed, 1)
    return CampaignBench(runs, parallel.jobs, parallel, serial, parallel.runs == serial.runs)


def campaign_table(result: CampaignBench) -> Table:
    table = Table(
        title=f"4. Monte Carlo campaign throughput ({result.runs} runs of campaign_triangle, both"
        " algorithms per run)",
        title_justify="left",
        caption="baseline: the same campaign in-process, one run after the other",
    )
    table.add_column("figure")
    table.add_column(f"{result.jobs} workers", justify="right")
    table.add_column("baseline: in-process", justify="right")
    table.add_column("ratio", justify="right")
    table.add_row(
        "wall time [s]",
        f"{result.parallel.wall_s:.1f}",
        f"{result.serial.wall_s:.1f}",
        f"{result.speedup:.2f}x faster",
    )
    table.add_row(
        "runs per s",
        f"{result.runs / result.parallel.wall_s:.2f}",
        f"{result.runs / result.serial.wall_s:.2f}",
        "",
    )
    table.add_row("median run (both algorithms) [s]", "", f"{result.run_median_s:.2f}", "")
    table.add_row(
        "1,000 runs, extrapolated [min]",
        f"{result.per_1000_s / 60:.1f}",
        f"{1000.0 * result.serial.wall_s / result.runs / 60:.1f}",
        "",
    )
    table.add_row("identical results", "yes" if result.identical else "NO", "", "")
    return table
