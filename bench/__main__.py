"""``python -m bench [--quick]``: print the machine and the benchmark tables."""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from collections.abc import Sequence

from rich.console import Console
from rich.table import Table

from bench.campaign import campaign_table, run_campaign_bench
from bench.controller import (
    controller_table,
    default_cases,
    run_controller_bench,
    unsolved_notes,
)
from bench.live_scale import run_scale_bench, scale_table
from bench.machine import machine_info
from bench.sim_throughput import paper_cases, run_sim_bench, sim_table
from bench.solvers import run_solver_bench, solver_table, verdict_lines

GAP_LIMIT = 1e-6  # the objective gap PIQP vs the reference that counts as agreement


def machine_table() -> Table:
    table = Table(title="Machine", title_justify="left", show_header=False)
    table.add_column("what")
    table.add_column("value")
    for key, value in machine_info().items():
        table.add_row(key, value)
    return table


SECTIONS = ("controller", "solvers", "sim", "campaign", "scale", "cluster")
"""The six tables, in the order they print; ``--only`` picks some (``cluster`` needs the
cluster extra, dask.distributed)."""


def _sections(text: str) -> tuple[str, ...]:
    chosen = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [c for c in chosen if c not in SECTIONS]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f"unknown section(s) {unknown}; choose from {SECTIONS}")
    return chosen


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="reduced run (fewer steps and runs)")
    parser.add_argument("--steps", type=int, default=None, help="closed-loop steps per QP case")
    parser.add_argument("--runs", type=int, default=3, help="simulator runs per case")
    parser.add_argument(
        "--only", type=_sections, default=SECTIONS, help=f"comma-separated subset of {SECTIONS}"
    )
    parser.add_argument(
        "--campaign-runs", type=int, default=None, help="campaign draws (default 100, quick 12)"
    )
    parser.add_argument(
        "--cluster-runs",
        type=int,
        default=None,
        help="draws of the short family campaign per cluster size (default 40, quick 8)",
    )
    parser.add_argument(
        "--scale-sizes",
        default=None,
        help="live fleet sizes, comma-separated (default 8,16,24,32; quick 8)",
    )
    parser.add_argument(
        "--scale-duration", type=float, default=None, help="s per live run (default 60, quick 15)"
    )
    args = parser.parse_args(argv)
    steps = args.steps if args.steps is not None else (40 if args.quick else 200)

    console = Console(width=None if sys.stdout.isatty() else 200)
    t0 = time.perf_counter()
    console.print(machine_table())
    console.print(f"mode: {'quick' if args.quick else 'full'}; timings are wall clock on a shared")
    console.print("machine: read medians and ratios measured in this run, not absolute numbers.\n")

    if "controller" in args.only:
        results = run_controller_bench(default_cases(), steps)
        console.print(controller_table(results))
        for note in unsolved_notes(results):
            console.print(f"  note: {note}")
        gap = max((r.max_gap for r in results if r.gaps), default=float("nan"))
        verdict = "agrees" if gap < GAP_LIMIT else "DISAGREES"
        console.print(f"max objective gap over all cases: {gap:.1e} (PIQP {verdict} with the")
        console.print(f"reference at {GAP_LIMIT:.0e}; compared on steps both solved)\n")

    if "solvers" in args.only:
        solver_results = run_solver_bench(args.quick)
        console.print(solver_table(solver_results))
        for line in verdict_lines(solver_results):
            console.print(f"  {line}")

    if "sim" in args.only:
        console.print(sim_table(run_sim_bench(paper_cases(), runs=args.runs)))

    if "campaign" in args.only:
        runs = args.campaign_runs if args.campaign_runs is not None else (12 if args.quick else 100)
        console.print(campaign_table(run_campaign_bench(runs)))

    if "scale" in args.only:
        text = (
            args.scale_sizes
            if args.scale_sizes is not None
            else ("8" if args.quick else "8,16,24,32")
        )
        sizes = [int(x) for x in text.split(",")]
        duration = args.scale_duration or (15.0 if args.quick else 60.0)
        console.print(scale_table(run_scale_bench(sizes, duration)))

    if "cluster" in args.only:
        if importlib.util.find_spec("distributed") is None:
            console.print("6. campaign on a Dask cluster: skipped (needs the cluster extra)")
        else:
            from bench.campaign_cluster import cluster_table, run_cluster_bench

            runs = args.cluster_runs if args.cluster_runs is not None else (8 if args.quick else 40)
            console.print(cluster_table(run_cluster_bench(runs)))
    console.print(f"\ntotal benchmark wall time: {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
