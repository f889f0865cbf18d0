"""The ``fleet`` command line: ``sim``, ``compare``, ``check``, ``schema``, ``campaign``,
``live``, ``router``, ``plot``, ``animate``.

Each subcommand is one :class:`Command` (a function adding its arguments and a function running
it) registered in :data:`COMMANDS`; ``live`` is in :mod:`orchestrator.cli_live`, ``router`` in
:mod:`orchestrator.cli_router` (the options of both in :mod:`orchestrator.cli_live_args`),
``plot`` and ``animate`` in :mod:`orchestrator.cli_pictures`. Exit codes
(:mod:`orchestrator.cli_output`): 0 when the run completed, whatever its verdict; 2 for an
invalid scenario or usage; 1 when a result cannot be written or a live run cannot start, or
with ``--fail-on-violation``; 128 + the signal for a campaign or a live run stopped by a
signal. See
``docs/orchestrator.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from rich.console import Console

from agents.scenario import ScenarioError, load_scenario
from orchestrator import cli_live, cli_live_args, cli_pictures, cli_router, cli_types
from orchestrator.cli_output import (
    DEFAULT_FOLDER,
    EXIT_CODES_HELP,
    EXIT_INTERRUPTED,
    EXIT_INVALID,
    EXIT_IO,
    EXIT_OK,
    add_fail_on_violation,
    add_no_pictures,
    configure_run,
    error,
    linked_violation,
    print_summary,
    sim_variant,
    violation_exit,
)
from orchestrator.run_dirs import new_run_dir

__all__ = ["COMMANDS", "Command", "build_parser", "main"]


@dataclass(frozen=True, slots=True)
class Command:
    """One subcommand: ``configure`` adds its arguments, ``run`` executes it and returns the
    exit code (it may raise :class:`ScenarioError`, reported by :func:`main`)."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, Console], int]
    examples: tuple[str, ...] = ()  # command lines shown in its --help


# ---- sim --------------------------------------------------------------------------------------


def _run_sim(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.pictures import save_run_pictures
    from orchestrator.results import write_run
    from orchestrator.sim import run_sim

    scenario = sim_variant(load_scenario(args.scenario), args)
    out = args.out if args.out is not None else new_run_dir("sim", scenario.name)
    record = run_sim(scenario)
    summary = write_run(record, out)
    if args.record:
        from orchestrator.recording import RECORDING_FILE
        from orchestrator.sim_recording import write_sim_recording

        write_sim_recording(record, out / RECORDING_FILE)
    save_run_pictures(record, out, summary=summary, draw=not args.no_pictures)
    print_summary(console, summary, out)
    return violation_exit(args, ["the run"] if linked_violation(summary) else [])


# ---- compare ----------------------------------------------------------------------------------


def _configure_compare(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario TOML file (with a fault script)")
    p.add_argument(
        "--out", type=Path, help=f"output folder (default: {DEFAULT_FOLDER % 'compare'})"
    )
    add_no_pictures(p)
    add_fail_on_violation(p, "the cases that claim safety (fault-free, algorithm 2)")


def _run_compare(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.compare import compare, render_compare_table

    scenario = load_scenario(args.scenario)
    out = args.out if args.out is not None else new_run_dir("compare", scenario.name)
    result = compare(scenario, out, pictures=not args.no_pictures)
    console.print(render_compare_table(result))
    console.print(f"results: {out}")
    violated = [
        label
        for label in SAFE_CASES
        if label in result["cases"]
        and linked_violation(_summary(out / result["cases"][label]["dir"]))
    ]
    return violation_exit(args, violated)


SAFE_CASES = ("fault-free", "algorithm 2")  # the cases of `compare` that claim d_min


def _summary(run_dir: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    return data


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
        "--runs",
        type=cli_types.runs,
        help=f"number of draws (default {DEFAULT_RUNS}; with --index, checked against it)",
    )
    p.add_argument(
        "--seed", type=cli_types.seed, help="campaign seed (default: the scenario's seed)"
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--jobs",
        type=cli_types.jobs,
        help="worker processes (default: one per CPU; 1 = in-process)",
    )
    where.add_argument(
        "--scheduler",
        type=cli_types.scheduler_address,
        metavar="ADDRESS",
        help="fly the draws on the Dask cluster of this scheduler (tcp://HOST:PORT or"
        " tls://HOST:PORT; needs the cluster extra, the same code on every worker)",
    )
    for option, what in (
        ("--tls-ca-file", "CA certificate that signed the cluster's certificates"),
        ("--tls-cert", "this client's certificate"),
        ("--tls-key", "this client's private key"),
    ):
        p.add_argument(
            option,
            type=cli_types.existing_file,
            metavar="PEM",
            help=f"with --scheduler tls://...: the {what} (all three, or none: Dask's config)",
        )
    p.add_argument(
        "--out",
        type=Path,
        help=f"output folder (default: {DEFAULT_FOLDER % 'campaign'}; with --resume its latest)",
    )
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
    p.add_argument(
        "--no-pictures",
        action="store_true",
        help="do not draw campaign.png, nor with --index the replayed runs' pictures",
    )
    add_fail_on_violation(p, "a fault-free or algorithm 2 draw")


DEFAULT_RUNS = 1000  # draws of a campaign without --runs
TLS_OPTIONS = ("tls_ca_file", "tls_cert", "tls_key")


def _cluster_problem(args: argparse.Namespace) -> str | None:
    """Why ``--scheduler`` and the ``--tls-*`` files do not go together, or None."""
    given = [name for name in TLS_OPTIONS if getattr(args, name) is not None]
    if args.scheduler is None:
        return "--tls-* go with --scheduler tls://..." if given else None
    if args.index is not None:
        return "--index replays one draw in this process: drop --scheduler"
    if given and len(given) < len(TLS_OPTIONS):
        return "--tls-ca-file, --tls-cert and --tls-key go together"
    if given and not args.scheduler.startswith("tls://"):
        return "--tls-* need a tls:// scheduler address"
    return None


def _run_campaign(args: argparse.Namespace, console: Console) -> int:
    try:
        return _campaign(args, console)
    except KeyboardInterrupt:  # before the campaign's own handlers: importing, a replay
        print("interrupted (SIGINT)", file=sys.stderr)
        return EXIT_INTERRUPTED


def _campaign(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.campaign_cli import campaign_command

    if args.index is not None and args.runs is not None and args.index >= args.runs:
        error(f"--index {args.index} is not a draw of a campaign of --runs {args.runs}")
        return EXIT_INVALID
    problem = _cluster_problem(args)
    if problem is not None:
        error(problem)
        return EXIT_INVALID
    if args.runs is None:
        args.runs = DEFAULT_RUNS
    return campaign_command(args, console)


# ---- replay -----------------------------------------------------------------------------------


def _configure_replay(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "run_dir", type=Path, metavar="RUN_DIR", help="a run folder of fleet sim / live / compare"
    )
    p.add_argument(
        "--speed",
        type=cli_types.speed,
        default=1.0,
        help=f"run s per wall s, {cli_types.MIN_SPEED:g} to {cli_types.MAX_SPEED:g} (default 1)",
    )


def _run_replay(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.replay_screen import run_replay
    from orchestrator.run_folder import RunFolderError

    try:
        return run_replay(args.run_dir, args.speed, console)
    except RunFolderError as exc:
        error(str(exc))
        return EXIT_INVALID


# ---- registry ---------------------------------------------------------------------------------

COMMANDS: dict[str, Command] = {
    c.name: c
    for c in (
        Command(
            "sim",
            "run a scenario in simulated time",
            configure_run,
            _run_sim,
            (
                "fleet sim scenarios/paper_triangle.toml",
                "fleet sim scenarios/hexagon_recovery.toml --algorithm naive --out runs/naive",
            ),
        ),
        Command(
            "compare",
            "the paper's three cases (fault-free, Alg. 1, Alg. 2) on identical conditions",
            _configure_compare,
            _run_compare,
            ("fleet compare scenarios/paper_triangle.toml --fail-on-violation",),
        ),
        Command(
            "check",
            "validate scenario files",
            _configure_check,
            _run_check,
            ("fleet check scenarios/*.toml",),
        ),
        Command(
            "schema",
            "print the JSON Schema of scenario files (for editors and Taplo)",
            _configure_schema,
            _run_schema,
            ("fleet schema > scenario.schema.json",),
        ),
        Command(
            "live",
            "fly the fleet in real time: one process per vehicle over Zenoh, live dashboard",
            cli_live_args.configure_live,
            cli_live.run_live,
            (
                "fleet live scenarios/paper_triangle.toml",
                "fleet live scenarios/paper_triangle.toml --exit-at-end",
                "fleet live scenarios/hexagon_recovery.toml --headless --speed 2",
            ),
        ),
        Command(
            "router",
            "host a standalone Zenoh router",
            cli_live_args.configure_router,
            cli_router.run_router,
            ("fleet router --listen tcp/127.0.0.1:7447 --credentials secrets --vehicles 1,2,3",),
        ),
        Command(
            "campaign",
            "Monte Carlo safety campaign: random faults, delays, losses and manoeuvres, Alg. 1 vs 2",
            _configure_campaign,
            _run_campaign,
            (
                "fleet campaign scenarios/campaign_triangle.toml --runs 200 --seed 1",
                "fleet campaign scenarios/campaign_families.toml --runs 20 --index 7",
                "fleet campaign scenarios/campaign_families.toml --scheduler tcp://127.0.0.1:8786",
            ),
        ),
        Command(
            "plot",
            "draw paths.png and distances.png of a run folder again from its files",
            cli_pictures.configure_plot,
            cli_pictures.run_plot,
            ("fleet plot runs/sim/paper_triangle/latest",),
        ),
        Command(
            "replay",
            "play a recorded run folder again in the live dashboard (pause, seek)",
            _configure_replay,
            _run_replay,
            ("fleet replay runs/live/paper_triangle/latest --speed 2",),
        ),
        Command(
            "animate",
            "a GIF of a run's formation",
            cli_pictures.configure_animate,
            cli_pictures.run_animate,
            ("fleet animate runs/sim/paper_triangle/latest",),
        ),
    )
}


def _epilog(examples: Sequence[str]) -> str:
    shown = "examples:\n" + "".join(f"  {line}\n" for line in examples) if examples else ""
    return f"{shown}\n{EXIT_CODES_HELP}" if shown else EXIT_CODES_HELP


def _version() -> str:
    try:
        return f"fleet {metadata.version('drhc-fleet')}"
    except metadata.PackageNotFoundError:  # run from a checkout that is not installed
        return "fleet (not installed)"


def build_parser() -> argparse.ArgumentParser:
    """The ``fleet`` parser: one subparser per :data:`COMMANDS` entry, each ``--help`` with
    its examples and the exit codes."""
    listing = "".join(f"  {c.name:<9} {c.help}\n" for c in COMMANDS.values())
    parser = argparse.ArgumentParser(
        prog="fleet",
        description="A fleet of vehicles flying a formation with distributed MPC, surviving"
        " communication failures by tube-based reconfiguration.\n\ncommands:\n" + listing,
        epilog=_epilog(("fleet compare scenarios/paper_triangle.toml", "fleet live --help")),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS.values():
        p = sub.add_parser(
            command.name,
            help=command.help,
            description=command.help,
            epilog=_epilog(command.examples),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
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
    except KeyboardInterrupt:  # a command without handlers of its own (sim, compare, plot...)
        print("interrupted (SIGINT)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ScenarioError as exc:
        error(str(exc))
        return EXIT_INVALID
    except OSError as exc:
        error(f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "))
        return EXIT_IO
