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
sorted by index, so ``campaign.json`` is byte-identical whatever ``--jobs`` is. Wall-clock
figures go to ``campaign_timing.json``.

The parts: the draws (:mod:`orchestrator.campaign_draws`, :mod:`orchestrator.families`), one
draw flown (:mod:`orchestrator.campaign_runs`), its figures
(:mod:`orchestrator.campaign_metrics`), the report (:mod:`orchestrator.campaign_report`,
:mod:`orchestrator.family_report`), its tables (:mod:`orchestrator.campaign_tables`), per-draw
CSV (:mod:`orchestrator.campaign_csv`) and picture (:mod:`orchestrator.plot_campaign`) and the
command (:mod:`orchestrator.campaign_cli`); this module spreads the draws over the worker
processes (:func:`run_campaign`) and names the campaign's public functions.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from agents.scenario import Scenario, parse_scenario
from orchestrator.campaign_draws import DRAW_DECIMALS, Draw, campaign_of, draw_run, draw_scenario
from orchestrator.campaign_log import LoggedDraw
from orchestrator.campaign_metrics import count_false_alarms, false_alarms, run_metrics
from orchestrator.campaign_report import (
    ALGORITHMS,
    CAMPAIGN_FILE,
    TIMING_FILE,
    CampaignResult,
    aggregate,
    campaign_report,
    write_campaign,
)
from orchestrator.campaign_runs import (
    all_algorithms_first,
    family_case_scenarios,
    run_draw,
    run_draw_records,
    run_family_draw,
    run_index,
)
from orchestrator.campaign_tables import render_campaign_table

__all__ = [
    "ALGORITHMS",
    "CAMPAIGN_FILE",
    "DRAW_DECIMALS",
    "TIMING_FILE",
    "CampaignResult",
    "ClusterError",
    "Draw",
    "DrawRunner",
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
    "write_campaign",
]


def default_jobs() -> int:
    """Worker processes by default: one per CPU."""
    return os.cpu_count() or 1


# ---- running ----------------------------------------------------------------------------------

OnResult = Callable[[dict[str, Any], float], None]
"""Called with each flown draw's result and its wall time (s), in completion order."""


class ClusterError(RuntimeError):
    """A cluster that cannot fly the campaign's draws: unreachable, without workers, running
    other code, or losing a draw on every worker it was given to."""


class DrawRunner(Protocol):
    """Flies draws ``todo`` somewhere other than this machine's pool (``--scheduler``:
    :class:`orchestrator.campaign_dask.DaskRunner`), handing each result to ``collect`` as
    it arrives; returns how many draws it flew at once (the cluster's worker threads)."""

    def __call__(
        self, scenario: Scenario, seed: int, first: int, todo: Sequence[int], collect: OnResult
    ) -> int: ...


_WORKER: tuple[Scenario, int, int] | None = None
ORPHAN_POLL_S = 0.5  # s between two checks of a worker's parent pid
WORKER_END_S = 5.0  # s for a worker to end after SIGTERM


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


WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""What a pool worker's environment has, unless this process's sets it otherwise: one BLAS
(OpenMP) thread, since the pool is the parallelism (``--jobs`` workers each with a BLAS thread
per core oversubscribe the CPUs). numpy reads it when it is imported, which a spawned worker
does before any initializer runs, so it is the environment the worker starts with."""


@contextlib.contextmanager
def _spawning_workers() -> Iterator[None]:
    """While the pool spawns its workers (on submit): :data:`WORKER_ENV` in this process's
    environment, and SIGINT ignored, a disposition they inherit and keep (Python installs no
    KeyboardInterrupt handler then), so that a Ctrl-C at the terminal, which reaches the whole
    process group, stops the campaign process alone and it ends them (:func:`_end_workers`).
    A SIGINT in these few milliseconds is lost. Outside the main thread (which alone sets
    handlers) SIGINT is left alone."""
    added = {name: value for name, value in WORKER_ENV.items() if name not in os.environ}
    os.environ.update(added)
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, old)
        for name in added:
            os.environ.pop(name, None)


def _end_workers(pool: ProcessPoolExecutor) -> None:
    """End the pool at once: the queued draws cancelled, the workers' draws cut (SIGTERM),
    instead of waiting for the draws they fly."""
    processes = list((pool._processes or {}).values())  # no public way before Python 3.14
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(WORKER_END_S)
    pool.shutdown(wait=True, cancel_futures=True)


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
    on_result: OnResult | None = None,
    first: int | None = None,
    done: Mapping[int, LoggedDraw] | None = None,
    runner: DrawRunner | None = None,
) -> CampaignResult:
    """Run draws ``0 .. runs-1`` on ``jobs`` spawn-started worker processes (``jobs = 1``: in
    this process; ``runner``: on it instead), except those in ``done`` (a resumed log's,
    taken as they are). ``on_result(result, wall_s)`` is called for each draw flown, in
    completion order; the result is sorted. ``first`` overrides a family campaign's
    ``all_algorithms_first``. An exception out of the loop (``on_result``'s, or a signal's:
    :mod:`orchestrator.campaign_signals`) ends the workers at once, their draws cut."""
    campaign_of(scenario)
    if runs < 1:
        raise ValueError(f"runs must be >= 1 (got {runs})")
    k = all_algorithms_first(scenario, first)
    jobs = max(1, min(jobs if jobs is not None else default_jobs(), runs))
    t0 = time.perf_counter()
    earlier = {i: d for i, d in (done or {}).items() if 0 <= i < runs}
    results = {i: d.result for i, d in earlier.items()}
    walls = {i: d.wall_s for i, d in earlier.items()}
    todo = [i for i in range(runs) if i not in earlier]
    jobs = max(1, min(jobs, len(todo)))

    def collect(result: dict[str, Any], wall: float) -> None:
        results[result["index"]] = result
        walls[result["index"]] = wall
        if on_result is not None:
            on_result(result, wall)

    if runner is not None:
        jobs = runner(scenario, seed, k, todo, collect) if todo else 1
    elif jobs == 1:
        for index in todo:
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
            try:
                pending: set[Future[tuple[dict[str, Any], float]]]
                with _spawning_workers():
                    pending = {pool.submit(_work, index) for index in todo}
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for future in finished:
                        collect(*future.result())
            except BaseException:
                _end_workers(pool)
                raise
    order = sorted(results)
    return CampaignResult(
        runs=[results[i] for i in order],
        wall_s=time.perf_counter() - t0,
        run_wall_s=[walls[i] for i in order],
        jobs=jobs,
        resumed=len(earlier),
    )
