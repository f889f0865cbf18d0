"""The ``fleet live`` subcommand: its options checked, the run (dashboard or headless) in its
locked folder, and its results written and printed with the exit code
(``docs/orchestrator.md``). The options are :mod:`orchestrator.cli_live_args`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console

from agents.scenario import load_scenario
from orchestrator.cli_live_args import INSECURE_WARNING
from orchestrator.cli_live_checks import live_credentials, tls_files
from orchestrator.cli_output import (
    EXIT_INTERRUPTED,
    EXIT_INVALID,
    EXIT_IO,
    error,
    linked_violation,
    print_summary,
    sim_variant,
    violation_exit,
)
from orchestrator.run_dirs import new_run_dir

if TYPE_CHECKING:
    from orchestrator.live import LiveRun

__all__ = ["run_live"]


def run_live(args: argparse.Namespace, console: Console) -> int:
    from agents.runtime import MAX_STAGGER
    from orchestrator.live_context import DEFAULT_STAGGER, LiveError, LiveOptions
    from orchestrator.live_ui import run_live

    stagger = DEFAULT_STAGGER if args.stagger is None else args.stagger
    if not 0.0 <= stagger <= MAX_STAGGER:
        error(f"--stagger must be in [0, {MAX_STAGGER}] (got {stagger})")
        return EXIT_INVALID
    scenario = sim_variant(load_scenario(args.scenario), args)
    try:
        credentials = live_credentials(args, scenario)
        tls = tls_files(args, "client" if args.connect else "router")
    except ValueError as exc:
        error(str(exc))
        return EXIT_INVALID
    if tls is not None and not args.connect and tls.ca is None:
        error("the vehicles connecting to a tls/ router need --tls-ca (the CA of --tls-cert)")
        return EXIT_INVALID
    if args.insecure:
        print(f"warning: {INSECURE_WARNING}", file=sys.stderr, flush=True)
    out = args.out if args.out is not None else new_run_dir("live", scenario.name)
    opts = LiveOptions(
        scenario_path=args.scenario,
        headless=args.headless,
        exit_at_end=args.exit_at_end,
        speed=args.speed,
        stagger=stagger,
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        allow_remote=args.allow_remote,
        namespace=args.namespace,
        log_dir=out / "logs",
        pid_file=out / "processes.json",
        secure=not args.insecure,
        secrets_dir=out / "secrets" if credentials is None and not args.insecure else None,
        credentials=credentials,
        tls=tls,
        external=tuple(args.external_vehicles),
        record=args.record,
    )
    from orchestrator.folder_lock import FolderInUse, locked_folder

    try:
        with locked_folder(out):
            run, summary = run_live(scenario, opts, out, faults=not args.no_faults, console=console)
            return _live_results(run, summary, out, console, args)
    except FolderInUse as exc:
        error(str(exc))
        return EXIT_INVALID
    except LiveError as exc:
        error(str(exc))
        return EXIT_IO
    except KeyboardInterrupt:  # before the run's own handlers were installed, or after
        console.print("interrupted: no safety verdict")
        return EXIT_INTERRUPTED


def _live_results(
    run: LiveRun, summary: dict[str, Any], out: Path, console: Console, args: argparse.Namespace
) -> int:
    """Write the live run's summary and plot, print them; the exit code."""
    import signal

    from orchestrator.pictures import save_run_pictures
    from orchestrator.results import write_json

    write_json(out / "summary.json", summary)
    if summary["stop_reason"] == "interrupted":
        by = summary["interrupted_by"]
        console.print(f"interrupted ({by}) before the fleet flew: no safety verdict")
        console.print(f"results: {out}")
        return 128 + signal.Signals[by].value
    draw = not args.no_pictures
    save_run_pictures(run.record, out, scenario=run.scenario, summary=summary, draw=draw)
    print_summary(console, summary, out)
    if not summary["complete"]:
        console.print(f"incomplete run: {summary['stop_reason']}")
    for ex in run.exits:
        console.print(f"vehicle {ex['vehicle']} exited at t={ex['t']} s (code {ex['returncode']})")
    cut = summary.get("interrupted")
    if cut:
        console.print(
            f"interrupted ({cut['by']}) at step {cut['steps_flown']} of {cut['of_steps']}:"
            " the verdict covers the steps flown"
        )
        return 128 + signal.Signals[cut["by"]].value
    return violation_exit(args, ["the run"] if linked_violation(summary) else [])
