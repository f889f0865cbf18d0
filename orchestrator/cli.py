"""The ``fleet`` command line: ``sim``, ``compare``, ``check``, ``schema``, ``campaign``,
``live``, ``router``, ``plot``, ``animate``.

Each subcommand is one :class:`Command` (a function adding its arguments and a function running
it) registered in :data:`COMMANDS`; ``live`` and ``router`` are in :mod:`orchestrator.cli_live`,
``plot`` and ``animate`` in :mod:`orchestrator.cli_pictures`. Exit codes
(:mod:`orchestrator.cli_output`): 0 when the run completed, whatever its verdict; 2 for an
invalid scenario or usage; 1 when a result cannot be written or a live run cannot start; 128 +
the signal for a live run interrupted before it flew. See ``docs/orchestrator.md``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console

from agents.scenario import ScenarioError, load_scenario
from orchestrator import cli_live, cli_pictures, cli_types
from orchestrator.cli_output import (
    EXIT_INVALID,
    EXIT_IO,
    EXIT_OK,
    configure_run,
    error,
    print_summary,
    sim_variant,
)

__all__ = ["COMMANDS", "Command", "build_parser", "main"]


@dataclass(frozen=True, slots=True)
class Command:
    """One subcommand: ``configure`` adds its arguments, ``run`` executes it and returns the
    exit code (it may raise :class:`ScenarioError`, reported by :func:`main`)."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, Console], int]


# ---- sim --------------------------------------------------------------------------------------


def _run_sim(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.pictures import save_run_pictures
    from orchestrator.results import write_run
    from orchestrator.sim import run_sim

    scenario = sim_variant(load_scenario(args.scenario), args)
    out = args.out if args.out is not None else Path("runs") / "sim" / scenario.name
    record = run_sim(scenario)
    summary = write_run(record, out)
    save_run_pictures(record, out, summary=summary)
    print_summary(console, summary, out)
    return EXIT_OK


# ---- compare ----------------------------------------------------------------------------------


def _configure_compare(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario TOML file (with a fault script)")
    p.add_argument("--out", type=Path, help="output folder (default: runs/compare/<name>)")


def _run_compare(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.compare import compare, render_compare_table

    scenario = load_scenario(args.scenario)
    out = args.out if args.out is not None else Path("runs") / "compare" / scenario.name
    result = compare(scenario, out)
    console.print(render_compare_table(result))
    console.print(f"results: {out}")
    return EXIT_OK


# ---- check ------------------------------------------------------------------------------------


def _configure_check(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenarios", type=Path, nargs="+", metavar="SCENARIO", help="TOML files")


def _run_check(args: argparse.Namespace, console: Console) -> int:
    status = EXIT_OK
    for path in args.scenarios:
        try:
            scenario = load_scenario(path)
        except ScenarioError as exc:
            error(str(exc))
            status = EXIT_INVALID
            continue
        console.print(f"ok: {scenario.name}", highlight=False)
    return status


# ---- schema -----------------------------------------------------------------------------------


def _configure_schema(p: argparse.ArgumentParser) -> None:
    """No arguments: the schema goes to standard output."""


def _run_schema(args: argparse.Namespace, console: Console) -> int:
    """The JSON Schema of scenario files on standard output (``fleet schema > FILE``)."""
    import json
    import sys

    from agents.scenario.json_schema import scenario_schema

    sys.stdout.write(json.dumps(scenario_schema(), indent=2) + "\n")
    return EXIT_OK


# ---- campaign ---------------------------------------------------------------------------------


def _configure_campaign(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario TOML file with a [campaign] table")
    p.add_argument(
        "--runs", type=cli_types.runs, default=1000, help="number of draws (default 1000)"
    )
    p.add_argument(
        "--seed", type=cli_types.seed, help="campaign seed (default: the scenario's seed)"
    )
    p.add_argument(
        "--jobs",
        type=cli_types.jobs,
        help="worker processes (default: one per CPU; 1 = in-process)",
    )
    p.add_argument("--out", type=Path, help="output folder (default: runs/campaign/<name>)")
    p.add_argument(
        "--index",
        type=cli_types.index,
        help="re-fly only run INDEX of the campaign and write its runs' files into OUT/run-INDEX",
    )
    p.add_argument(
        "--all-algorithms-first",
        type=cli_types.seed,
        metavar="K",
        help="family campaigns: fly algorithm 1 and the paper variant on the first K draws only"
        " (default: the campaign file's all_algorithms_first, 1000)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the draws already in OUT/draws.jsonl (an interrupted or shorter campaign"
        " with the same file, seed and K) and fly only the others",
    )


def _run_campaign(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.campaign_cli import campaign_command

    return campaign_command(args, console)


# ---- registry ---------------------------------------------------------------------------------

COMMANDS: dict[str, Command] = {
    c.name: c
    for c in (
        Command("sim", "run a scenario in simulated time", configure_run, _run_sim),
        Command(
            "compare",
            "the paper's three cases (fault-free, Alg. 1, Alg. 2) on identical conditions",
            _configure_compare,
            _run_compare,
        ),
        Command("check", "validate scenario files", _configure_check, _run_check),
        Command(
            "schema",
            "print the JSON Schema of scenario files (for editors and Taplo)",
            _configure_schema,
            _run_schema,
        ),
        Command(
            "live",
            "fly the fleet in real time: one process per vehicle over Zenoh, live dashboard",
            cli_live.configure_live,
            cli_live.run_live,
        ),
        Command(
            "router",
            "host a standalone Zenoh router",
            cli_live.configure_router,
            cli_live.run_router,
        ),
        Command(
            "campaign",
            "Monte Carlo safety campaign: random faults, delays, losses and manoeuvres, Alg. 1 vs 2",
            _configure_campaign,
            _run_campaign,
        ),
        Command(
            "plot",
            "draw paths.png and distances.png of a run folder again from its files",
            cli_pictures.configure_plot,
            cli_pictures.run_plot,
        ),
        Command(
            "animate",
            "a GIF of a run's formation",
            cli_pictures.configure_animate,
            cli_pictures.run_animate,
        ),
    )
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fleet",
        description="DRHC vehicle fleet under communication failures: simulate, compare, check.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS.values():
        p = sub.add_parser(command.name, help=command.help, description=command.help)
        command.configure(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fleet`` and ``python -m orchestrator``; returns the exit code."""
    args = build_parser().parse_args(None if argv is None else list(argv))
    problem = cli_types.endpoint_problem(args)
    if problem is not None:
        error(problem)
        return EXIT_INVALID
    console = Console(highlight=False)
    try:
        return COMMANDS[args.command].run(args, console)
    except ScenarioError as exc:
        error(str(exc))
        return EXIT_INVALID
    except OSError as exc:
        error(f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "))
        return EXIT_IO
