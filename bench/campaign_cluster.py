"""Throughput of a campaign on a Dask cluster (``fleet campaign --scheduler``) against the local
pool, with 1, 2 and 4 worker processes.

The workload is the shipped family campaign cut to 4 s of flight with 3-5 vehicles and early
events (:mod:`bench.short_campaign`, the tests' short campaign too), so that a draw takes a
fraction of a second and the per-draw cost of the cluster shows. For each worker count the same
draws fly on the local pool (``--jobs N``; one: in this process) and on a ``LocalCluster`` of N
worker processes with one thread each, on 127.0.0.1 without a dashboard; the cluster's start
is timed apart from its campaign. Both give the same results (checked). A no-op task's round
trip through the scheduler is measured too: the overhead a draw pays for being its own task.

``python -m bench.campaign_cluster [RUNS] [WORKERS]`` (default 40 draws, workers ``1,2,4``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

from distributed import Client, LocalCluster
from rich.console import Console
from rich.table import Table

from agents.scenario import Scenario
from bench.short_campaign import short_family_scenario
from bench.stats import median
from orchestrator.campaign import CampaignResult, run_campaign
from orchestrator.campaign_dask import DaskRunner

HOST = "127.0.0.1"
FIRST = 1  # draws flown with all four algorithms
NOOP_TASKS = 50  # no-op round trips measured


@dataclass(frozen=True, slots=True)
class ClusterPoint:
    """One worker count: the campaign on the local pool and on the cluster."""

    workers: int
    pool: CampaignResult
    cluster: CampaignResult
    cluster_start_s: float  # s to start the LocalCluster and its workers
    identical: bool

    @property
    def ratio(self) -> float:
        """Cluster draws per second over the pool's."""
        return self.pool.wall_s / self.cluster.wall_s


@dataclass(frozen=True, slots=True)
class ClusterBench:
    runs: int
    points: list[ClusterPoint]
    noop_ms: float  # median round trip of a no-op task (submit to result), ms
    draw_median_s: float  # median wall time of one draw on the cluster


def _local_cluster(workers: int) -> LocalCluster:
    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host=HOST,
        dashboard_address=None,
    )


def _noop() -> None:
    return None


def noop_round_trip_ms(address: str, count: int = NOOP_TASKS) -> float:
    """Median ms from submitting a no-op task to holding its result, one after the other."""
    samples = []
    with Client(address, set_as_default=False) as client:
        client.submit(_noop, pure=False).result()  # the first one connects to the worker
        for _ in range(count):
            t0 = time.perf_counter()
            client.submit(_noop, pure=False).result()
            samples.append(time.perf_counter() - t0)
    return 1e3 * median(samples)


def run_cluster_bench(
    runs: int, workers: Sequence[int] = (1, 2, 4), scenario: Scenario | None = None, seed: int = 1
) -> ClusterBench:
    """For each worker count, the campaign on the pool, then on a new LocalCluster."""
    sc = scenario if scenario is not None else short_family_scenario()
    points = []
    noop_ms = float("nan")
    draws: list[float] = []
    for n in workers:
        pool = run_campaign(sc, runs, seed, jobs=n, first=FIRST)
        t0 = time.perf_counter()
        with _local_cluster(n) as cluster:
            started = time.perf_counter() - t0
            on_cluster = run_campaign(
                sc, runs, seed, first=FIRST, runner=DaskRunner(cluster.scheduler_address)
            )
            if n == workers[0]:
                noop_ms = noop_round_trip_ms(cluster.scheduler_address)
        draws.extend(on_cluster.run_wall_s)
        points.append(ClusterPoint(n, pool, on_cluster, started, pool.runs == on_cluster.runs))
    return ClusterBench(runs, points, noop_ms, median(draws))


def cluster_table(result: ClusterBench) -> Table:
    table = Table(
        title=f"6. Campaign on a Dask cluster ({result.runs} draws of the short family campaign,"
        f" all four algorithms on the first {FIRST})",
        title_justify="left",
        caption=f"baseline: the local pool of as many processes (1: in-process); a no-op task's"
        f" round trip {result.noop_ms:.1f} ms against a median draw of"
        f" {result.draw_median_s:.2f} s",
    )
    for name in (
        "workers",
        "baseline: local pool draws/s",
        "Dask LocalCluster draws/s",
        "ratio",
        "median draw, s: pool / cluster",
        "cluster start, s",
        "identical",
    ):
        table.add_column(name, justify="right")
    for p in result.points:
        table.add_row(
            str(p.workers),
            f"{result.runs / p.pool.wall_s:.2f}",
            f"{result.runs / p.cluster.wall_s:.2f}",
            f"{p.ratio:.2f}",
            f"{median(p.pool.run_wall_s):.2f} / {median(p.cluster.run_wall_s):.2f}",
            f"{p.cluster_start_s:.1f}",
            "yes" if p.identical else "NO",
        )
    return table


def main(argv: Sequence[str]) -> int:
    runs = int(argv[0]) if argv else 40
    workers = tuple(int(x) for x in argv[1].split(",")) if len(argv) > 1 else (1, 2, 4)
    Console(width=200).print(cluster_table(run_cluster_bench(runs, workers)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
