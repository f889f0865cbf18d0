"""Monte Carlo safety campaign: ``fleet campaign SCENARIO --runs N --seed S [--jobs J]``.

Two kinds of campaign, by the scenario's ``[campaign]`` table (``scenarios/README.md``):

* **triangle-style** (ranges only): each run varies the scenario's own fleet
  (:mod:`orchestrator.campaign_draws`) and flies it with Algorithm 1 and Algorithm 2;
  aggregated per slow-channel delay (:mod:`orchestrator.campaign_report`);
* **families** (``[campaign.families]``): each run builds a new fleet, graph, formations and
  fault script of one family (:mod:`orchestrator.families`) and flies it fault-free and with
  Algorithm 2, plus Algorithm 1 and the paper variant on the first ``all_algorithms_first``
  draws; aggregated per family (:mod:`orchestrator.family_report`).

A draw depends only on ``(campaign table, seed, index)``, so a campaign is reproducible run by
run and the runs can be spread over ``spawn``-started worker processes in any order; each worker
gets the scenario as a plain dict (:meth:`Scenario.to_dict`, validated again). Results are
sorted by index, so ``campaign.json`` is byte-identical whatever ``--jobs`` is. A run that
raises is recorded with ``error`` (not collision-free). Wall-clock figures go to
``campaign_timing.json``. Per-run figures: :func:`orchestrator.campaign_metrics.run_metrics`.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from agents.scenario import Scenario, parse_scenario
from orchestrator.campaign_draws import DRAW_DECIMALS, Draw, campaign_of, draw_run, draw_scenario
from orchestrator.campaign_metrics import count_false_alarms, false_alarms, run_metrics
from orchestrator.campaign_report import (
    ALGORITHMS,
    CAMPAIGN_FILE,
    TIMING_FILE,
    CampaignResult,
    aggregate,
    campaign_report,
    render_campaign_table,
    write_campaign,
)
from orchestrator.families import FamilyDraw, draw_family, family_scenario
from orchestrator.family_report import FAMILY_CASES, family_labels
from orchestrator.sim import RunRecord, run_sim

__all__ = [
    "ALGORITHMS",
    "CAMPAIGN_FILE",
    "DRAW_DECIMALS",
    "TIMING_FILE",
    "CampaignResult",
    "Draw",
    "aggregate",
    "all_algorithms_first",
    "campaign_of",
    "campaign_report",
    "count_false_alarms",
    "default_jobs",
    "draw_run",
    "draw_scenario",
    "false_alarms",
    "family_case_scenarios",
    "render_campaign_table",
    "run_campaign",
    "run_draw",
    "run_draw_records",
    "run_family_draw",
    "run_index",
    "run_metrics",
    "run_with_progress",
    "write_campaign",
]


def default_jobs() -> int:
    """Worker processes by default: one per CPU."""
    return os.cpu_count() or 1


def all_algorithms_first(scenario: Scenario, override: int | None = None) -> int:
    """How many first draws of a family campaign fly Algorithm 1 and the paper variant too:
    ``override`` (``--all-algorithms-first``) or the campaign file's key."""
    if override is not None:
        return override
    families = campaign_of(scenario).families
    return families.all_algorithms_first if families is not None else 0


# ---- one run ----------------------------------------------------------------------------------


def run_draw_records(scenario: Scenario, draw: Draw) -> dict[str, RunRecord]:
    """Fly a triangle-style ``draw`` with both algorithms (labels of :data:`ALGORITHMS`)."""
    variant = draw_scenario(scenario, draw)
    return {label: run_sim(variant.with_algorithm(alg)) for label, alg in ALGORITHMS.items()}


def _figures(case: Scenario) -> dict[str, Any]:
    try:
        return run_metrics(run_sim(case))
    except Exception as exc:  # a crash is a finding, not a reason to lose the campaign
        return {"collision_free": False, "error": f"{type(exc).__name__}: {exc}"}


def run_draw(scenario: Scenario, draw: Draw) -> dict[str, Any]:
    """One triangle-style run: the draw and both algorithms' figures."""
    out: dict[str, Any] = {"index": draw.index, "draw": draw.to_dict()}
    variant = draw_scenario(scenario, draw)
    for label, alg in ALGORITHMS.items():
        out[label] = _figures(variant.with_algorithm(alg))
    return out


def family_case_scenarios(variant: Scenario, labels: tuple[str, ...]) -> dict[str, Scenario]:
    """The scenario of each label (:data:`FAMILY_CASES`) for a drawn family scenario."""
    out = {}
    for label in labels:
        algorithm, faults = FAMILY_CASES[label]
        out[label] = (variant if faults else variant.without_faults()).with_algorithm(algorithm)
    return out


def run_family_draw(scenario: Scenario, draw: FamilyDraw, first: int) -> dict[str, Any]:
    """One family run: the draw, the labels flown (:func:`family_labels`) and each label's
    figures. A draw without faults flies Algorithm 2 once: its fault-free run is the same."""
    labels = family_labels(draw.index, first)
    out: dict[str, Any] = {
        "index": draw.index,
        "family": draw.family,
        "draw": draw.to_dict(),
        "algorithms": list(labels),
    }
    try:
        cases = family_case_scenarios(family_scenario(scenario, draw), labels)
    except Exception as exc:  # a draw the loader rejects is a finding of the generator
        for label in labels:
            out[label] = {"collision_free": False, "error": f"{type(exc).__name__}: {exc}"}
        return out
    for label, case in cases.items():
        same = label == "algorithm 2" and case == cases["fault-free"]
        out[label] = dict(out["fault-free"]) if same else _figures(case)
    return out


def run_index(scenario: Scenario, seed: int, index: int, first: int) -> dict[str, Any]:
    """Run ``index`` of the campaign with ``seed`` (a family campaign when the ``[campaign]``
    table has ``families``; ``first`` is its ``all_algorithms_first``)."""
    if campaign_of(scenario).families is not None:
        return run_family_draw(scenario, draw_family(scenario, seed, index), first)
    return run_draw(scenario, draw_run(scenario, seed, index))


# ---- running ----------------------------------------------------------------------------------

_WORKER: tuple[Scenario, int, int] | None = None
ORPHAN_POLL_S = 0.5  # s between two checks of a worker's parent pid


def _init_worker(
    scenario_dict: dict[str, Any], source: str, seed: int, first: int, parent_pid: int
) -> None:
    global _WORKER
    threading.Thread(
        target=_exit_when_orphaned, args=(parent_pid,), name="orphan-watch", daemon=True
    ).start()
    _WORKER = (parse_scenario(scenario_dict, source), seed, first)


def _exit_when_orphaned(parent_pid: int) -> None:
    """A worker whose campaign process died (SIGKILL, SIGTERM: no cleanup ran) has nobody to
    give its draws to: it ends within ``ORPHAN_POLL_S`` instead of finishing its draw."""
    while os.getppid() == parent_pid:
        time.sleep(ORPHAN_POLL_S)
    os._exit(1)


def _work(index: int) -> tuple[dict[str, Any], float]:
    if _WORKER is None:
        raise RuntimeError("campaign worker was not initialised")
    scenario, seed, first = _WORKER
    t0 = time.perf_counter()
    result = run_index(scenario, seed, index, first)
    return result, time.perf_counter() - t0


def run_campaign(
    scenario: Scenario,
    runs: int,
    seed: int,
    jobs: int | None = None,
    on_result: Callable[[dict[str, Any]], None] | None = None,
    first: int | None = None,
) -> CampaignResult:
    """Run draws ``0 .. runs-1`` on ``jobs`` spawn-started worker processes (``jobs = 1``: in
    this process). ``on_result`` is called in completion order; the result is sorted. ``first``
    overrides a family campaign's ``all_algorithms_first``."""
    campaign_of(scenario)
    if runs < 1:
        raise ValueError(f"runs must be >= 1 (got {runs})")
    k = all_algorithms_first(scenario, first)
    jobs = max(1, min(jobs if jobs is not None else default_jobs(), runs))
    t0 = time.perf_counter()
    results: dict[int, dict[str, Any]] = {}
    walls: dict[int, float] = {}

    def collect(result: dict[str, Any], wall: float) -> None:
        results[result["index"]] = result
        walls[result["index"]] = wall
        if on_result is not None:
            on_result(result)

    if jobs == 1:
        for index in range(runs):
            start = time.perf_counter()
            collect(run_index(scenario, seed, index, k), time.perf_counter() - start)
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(scenario.to_dict(), scenario.name, seed, k, os.getpid()),
        ) as pool:
            pending: set[Future[tuple[dict[str, Any], float]]] = {
                pool.submit(_work, index) for index in range(runs)
            }
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for future in done:
                        collect(*future.result())
            except BaseException:
                for future in pending:
                    future.cancel()
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    order = sorted(results)
    return CampaignResult(
        runs=[results[i] for i in order],
        wall_s=time.perf_counter() - t0,
        run_wall_s=[walls[i] for i in order],
        jobs=jobs,
    )


def run_with_progress(
    scenario: Scenario,
    runs: int,
    seed: int,
    jobs: int | None,
    console: Console,
    first: int | None = None,
) -> CampaignResult:
    """:func:`run_campaign` with a rich progress bar (counting the runs where each algorithm
    was not collision-free so far)."""
    families = campaign_of(scenario).families is not None
    labels = list(FAMILY_CASES) if families else list(ALGORITHMS)
    unsafe = dict.fromkeys(labels, 0)

    def status() -> str:
        shown = (f"{label.replace('algorithm ', 'Alg. ')} {n}" for label, n in unsafe.items())
        return "not collision-free: " + ", ".join(shown)

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
    ) as progress:
        task = progress.add_task(scenario.name, total=runs, status=status())

        def on_result(result: dict[str, Any]) -> None:
            for label in labels:
                if label in result and not result[label]["collision_free"]:
                    unsafe[label] += 1
            progress.update(task, advance=1, status=status())

        return run_campaign(scenario, runs, seed, jobs, on_result, first)
