"""``fleet campaign``: run a campaign with a progress bar and print its table, or replay one
draw (``--index I``).

A full campaign writes ``campaign.json``, ``campaign_timing.json``, ``campaign.csv`` (one row
per draw and algorithm) and ``campaign.png`` (with matplotlib) into ``--out``, besides the draw
log ``draws.jsonl``; its draws fly on local worker processes (``--jobs``) or on a Dask cluster
(``--scheduler``, :mod:`orchestrator.campaign_dask`, imported only then); ``--index I`` flies
draw ``I`` again in this process with the same
``--seed`` and writes every case's run files, ``compare.json``, ``distances.png``,
``draw.json`` and the draw's ``scenario.json`` into ``OUT/run-I``.

The console's width is left alone: the tables fit 100 columns
(:mod:`orchestrator.campaign_tables`) and wrap their cells on a narrower console; the other
lines are printed whole (``soft_wrap``), so that a log holds one line per message.
"""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path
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

from agents.scenario import Scenario, load_scenario
from orchestrator.campaign import ClusterError, DrawRunner, default_jobs, run_campaign
from orchestrator.campaign_csv import write_campaign_csv
from orchestrator.campaign_draws import campaign_of, draw_run, draw_scenario
from orchestrator.campaign_log import LOG_FILE, DrawLog, log_header
from orchestrator.campaign_report import (
    ALGORITHMS,
    CAMPAIGN_FILE,
    CampaignResult,
    campaign_report,
    write_campaign,
)
from orchestrator.campaign_runs import (
    all_algorithms_first,
    family_case_scenarios,
    run_draw_records,
)
from orchestrator.campaign_signals import CampaignInterrupted, StopOnSignal
from orchestrator.campaign_tables import render_campaign_table, render_family_table
from orchestrator.cli_output import EXIT_INVALID, EXIT_IO, error, violation_exit
from orchestrator.families import draw_family, family_scenario
from orchestrator.family_report import FAMILY_CASES, family_labels, family_report
from orchestrator.pictures import write_campaign_picture
from orchestrator.results import write_json
from orchestrator.run_dirs import latest_run_dir, new_run_dir
from orchestrator.sim import RunRecord, run_sim

__all__ = ["PROGRESS_LINES", "campaign_command"]

PROGRESS_LINES = 100  # off a terminal: a progress line per hundredth of the campaign


def run_with_progress(
    scenario: Scenario,
    runs: int,
    seed: int,
    jobs: int | None,
    console: Console,
    first: int | None = None,
    log: DrawLog | None = None,
    runner: DrawRunner | None = None,
    stop: StopOnSignal | None = None,
) -> CampaignResult:
    """:func:`run_campaign` (on ``runner``, if given) with a progress bar (counting the runs
    where each algorithm was not collision-free so far), appending every draw to ``log`` as it
    arrives and skipping the draws it already holds. Off a terminal the progress is a line per
    ``PROGRESS_LINES``th of the campaign. ``stop``: a signal does not cut a draw's logging."""
    families = campaign_of(scenario).families is not None
    labels = list(FAMILY_CASES) if families else list(ALGORITHMS)
    unsafe = dict.fromkeys(labels, 0)
    done = {i: d for i, d in (log.done if log is not None else {}).items() if i < runs}
    for logged in done.values():
        _count_unsafe(logged.result, labels, unsafe)

    def status() -> str:
        shown = (f"{label.replace('algorithm ', 'Alg. ')} {n}" for label, n in unsafe.items())
        return "not collision-free: " + ", ".join(shown)

    if done:
        console.print(
            f"resumed: {len(done)} of {runs} draws from {log.path if log else ''}", soft_wrap=True
        )
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=not console.is_terminal,
    ) as progress:
        task = progress.add_task(scenario.name, total=runs, completed=len(done), status=status())
        every = max(1, runs // PROGRESS_LINES)
        t0 = time.monotonic()

        def on_result(result: dict[str, Any], wall_s: float) -> None:
            with stop.held() if stop is not None else contextlib.nullcontext():
                record(result, wall_s)

        def record(result: dict[str, Any], wall_s: float) -> None:
            if log is not None:
                log.append(result, wall_s)
            _count_unsafe(result, labels, unsafe)
            progress.update(task, advance=1, status=status())
            count = int(progress.tasks[0].completed)
            if not console.is_terminal and (count % every == 0 or count == runs):
                minutes = (time.monotonic() - t0) / 60.0
                console.print(
                    f"{count}/{runs} draws, {minutes:.1f} min, {status()}", soft_wrap=True
                )

        return run_campaign(scenario, runs, seed, jobs, on_result, first, done, runner)


def _count_unsafe(result: dict[str, Any], labels: list[str], unsafe: dict[str, int]) -> None:
    for label in labels:
        if label in result and not result[label]["collision_free"]:
            unsafe[label] += 1


def _replay(
    scenario: Scenario,
    seed: int,
    index: int,
    first: int,
    out: Path,
    console: Console,
    pictures: bool = True,
) -> None:
    from orchestrator.compare import compare_records, render_compare_table

    records: dict[str, RunRecord]
    if campaign_of(scenario).families is not None:
        fdraw = draw_family(scenario, seed, index)
        flown = family_scenario(scenario, fdraw)
        cases = family_case_scenarios(flown, family_labels(index, first))
        records = {label: run_sim(case) for label, case in cases.items()}
        drawn = fdraw.to_dict()
    else:
        draw = draw_run(scenario, seed, index)
        flown = draw_scenario(scenario, draw)
        records = run_draw_records(scenario, draw)
        drawn = draw.to_dict()
    run_dir = out / f"run-{index}"
    result = compare_records(records, run_dir, pictures=pictures)
    write_json(run_dir / "draw.json", drawn)
    write_json(run_dir / "scenario.json", flown.to_dict())
    console.print(f"draw {index}: {drawn}", soft_wrap=True)
    console.print(render_compare_table(result))
    console.print(f"results: {run_dir}", soft_wrap=True)


def _cluster_runner(args: Any) -> DrawRunner | None:
    """The Dask runner of ``--scheduler`` (None without it, or, with an error line, when
    dask.distributed is not installed)."""
    if args.scheduler is None:
        return None
    try:
        from orchestrator.campaign_dask import DaskRunner, TlsFiles
    except ImportError as exc:
        if exc.name is None or exc.name.split(".")[0] not in ("dask", "distributed"):
            raise
        error("--scheduler needs dask.distributed: pip install 'drhc-fleet[cluster]'")
        return None
    files = (args.tls_ca_file, args.tls_cert, args.tls_key)
    tls = TlsFiles(*files) if all(f is not None for f in files) else None
    return DaskRunner(args.scheduler, tls)


def _default_folder(name: str, resume: bool) -> Path:
    """A new campaign folder, or with ``--resume`` the latest one (a new one if none)."""
    latest = latest_run_dir("campaign", name) if resume else None
    return latest if latest is not None else new_run_dir("campaign", name)


def campaign_command(args: Any, console: Console) -> int:
    """``fleet campaign`` (arguments from :mod:`orchestrator.cli`); returns the exit code."""
    scenario = load_scenario(args.scenario)
    c = campaign_of(scenario, str(args.scenario))
    seed = scenario.seed if args.seed is None else args.seed
    out = args.out if args.out is not None else _default_folder(scenario.name, args.resume)
    first = all_algorithms_first(scenario, args.all_algorithms_first)
    if args.index is not None:
        _replay(scenario, seed, args.index, first, out, console, not args.no_pictures)
        return 0
    jobs = args.jobs if args.jobs is not None else default_jobs()
    runner = _cluster_runner(args)
    if runner is None and args.scheduler is not None:
        return EXIT_INVALID
    what = (
        f"family draws (fault-free and algorithm 2; algorithm 1 and paper on the first {first})"
        if c.families is not None
        else "runs x 2 algorithms"
    )
    where = (
        f"on the Dask cluster of {args.scheduler}"
        if runner is not None
        else f"{min(jobs, args.runs)} worker process(es)"
    )
    console.print(
        f"campaign {scenario.name}: {args.runs} {what}, seed {seed}, {where}", soft_wrap=True
    )
    header = log_header(scenario.to_dict(), seed, first)
    log: DrawLog | None = None
    with StopOnSignal() as stop:
        try:
            with DrawLog(out, header, resume=args.resume) as log:
                result = run_with_progress(
                    scenario, args.runs, seed, jobs, console, first, log, runner, stop
                )
                report = _write_report(
                    scenario, seed, first, result, out, console, not args.no_pictures
                )
        except ClusterError as exc:
            error(f"{exc} (draws so far: {out / LOG_FILE})")
            return EXIT_IO
        except CampaignInterrupted as exc:
            logged = sum(1 for i in log.indices if i < args.runs) if log is not None else 0
            print(
                f"interrupted ({exc.name}) after {logged} of {args.runs} draws, logged in"
                f" {out / LOG_FILE}; resume with --resume",
                file=sys.stderr,
            )
            return exc.exit_code
    claimed = [label for label in SAFE_LABELS if report["not_collision_free"].get(label)]
    return violation_exit(args, [f"{label} draws" for label in claimed])


def _write_report(
    scenario: Scenario,
    seed: int,
    first: int,
    result: CampaignResult,
    out: Path,
    console: Console,
    pictures: bool = True,
) -> dict[str, Any]:
    """Write the campaign's files into ``out`` (``campaign.png`` unless ``pictures`` is
    false), print its table and lines; returns the report."""
    if campaign_of(scenario).families is not None:
        report = family_report(scenario, seed, first, result.runs)
        table = render_family_table(report)
    else:
        report = campaign_report(scenario, seed, result.runs)
        table = render_campaign_table(report)
    write_campaign(out, report, result)
    per_draw = write_campaign_csv(out, report)
    picture = write_campaign_picture(report, out) if pictures else None
    console.print(table)
    for label, indices in report["not_collision_free"].items():
        if indices:
            shown = ", ".join(map(str, indices[:20])) + (" ..." if len(indices) > 20 else "")
            console.print(f"{label}: not collision-free in runs {shown}", soft_wrap=True)
    console.print(
        f"wall time {result.wall_s:.1f} s on {result.jobs} worker(s)"
        f" ({len(result.runs) / result.wall_s:.2f} runs/s); replay a run with --index I",
        soft_wrap=True,
    )
    console.print(f"results: {out / CAMPAIGN_FILE}", soft_wrap=True)
    files = f"per draw: {per_draw}" + (f"; picture: {picture}" if picture else "")
    console.print(files, soft_wrap=True)
    return report


SAFE_LABELS = ("fault-free", "algorithm 2")  # the campaign's cases that claim d_min
