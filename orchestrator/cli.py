"""The ``fleet`` command line: ``sim``, ``compare``, ``check``, ``campaign``, ``live``, ``router``.

Each subcommand is one :class:`Command` (a function adding its arguments and a function running
it) registered in :data:`COMMANDS`. Exit codes: 0 when the run completed, whatever its verdict;
2 for an invalid scenario or usage; 1 when a result cannot be written or a live run cannot
start; 128 + the signal for a live run interrupted before it flew. See ``docs/orchestrator.md``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.text import Text

from agents.scenario import Algorithm, Scenario, ScenarioError, load_scenario
from orchestrator import cli_pictures, cli_types

if TYPE_CHECKING:
    from bus.credentials import FleetSecrets
    from bus.zenoh_config import TlsFiles
    from orchestrator.live import LiveRun

__all__ = ["COMMANDS", "Command", "build_parser", "main"]

EXIT_OK = 0
EXIT_IO = 1
EXIT_INVALID = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT


@dataclass(frozen=True, slots=True)
class Command:
    """One subcommand: ``configure`` adds its arguments, ``run`` executes it and returns the
    exit code (it may raise :class:`ScenarioError`, reported by :func:`main`)."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, Console], int]


def _fmt(value: float | None, unit: str = "m") -> str:
    return "–" if value is None else f"{value:.3f} {unit}"


# ---- sim --------------------------------------------------------------------------------------


def _configure_sim(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", type=Path, help="scenario TOML file")
    p.add_argument(
        "--algorithm",
        choices=[a.value for a in Algorithm],
        help="override the scenario's algorithm (naive = paper Alg. 1, reconfigurable = Alg. 2)",
    )
    p.add_argument("--no-faults", action="store_true", help="drop the fault script")
    p.add_argument("--seed", type=cli_types.seed, help="override the scenario's seed")
    p.add_argument("--out", type=Path, help="run folder (default: runs/sim/<scenario name>)")


def _sim_variant(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    if args.algorithm is not None:
        scenario = scenario.with_algorithm(args.algorithm)
    if args.no_faults:
        scenario = scenario.without_faults()
    if args.seed is not None:
        scenario = scenario.with_seed(args.seed)
    return scenario


def _print_summary(console: Console, summary: dict[str, Any], out: Path) -> None:
    d_min = summary["d_min"]
    min_distance = summary["min_distance"]
    safe = min_distance is not None and min_distance >= d_min
    faults = "with faults" if summary["faults"] else "no faults"
    console.print(
        Text.assemble(
            (summary["scenario"], "bold"),
            f"  {summary['algorithm']}, {faults}, seed {summary['seed']},"
            f" {summary['steps']} steps of {summary['dt']:g} s",
        )
    )
    console.print(
        Text.assemble(
            "min distance ",
            (_fmt(min_distance), "bold green" if safe else "bold red"),
            f" (d_min {d_min:g} m, {'safe' if safe else 'VIOLATED'}), ",
            f"steps below d_min: {summary['steps_below_d_min']}",
        )
    )
    console.print(
        f"formation error: RMS {_fmt(summary['formation_error_rms'])},"
        f" final {_fmt(summary['formation_error_final'])}"
    )
    groups: dict[tuple[int, float], list[str]] = {}
    for d in summary["detections"]:
        who = f"{d['vehicle']} (own)" if d["vehicle"] == d["suspect"] else f"{d['vehicle']}"
        seen = "missed" if d["latency_s"] is None else f"in {d['latency_s']:.2f} s"
        groups.setdefault((d["suspect"], d["injected_at"]), []).append(f"{who} {seen}")
    for (suspect, at), parts in groups.items():
        console.print(f"fault of {suspect} at {at:g} s detected by: " + ", ".join(parts))
    console.print(
        f"QP failures {summary['qp_failures']}, fallback steps {summary['fallback_steps']}"
    )
    console.print(f"results: {out}")


def _run_sim(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.pictures import save_run_pictures
    from orchestrator.results import write_run
    from orchestrator.sim import run_sim

    scenario = _sim_variant(load_scenario(args.scenario), args)
    out = args.out if args.out is not None else Path("runs") / "sim" / scenario.name
    record = run_sim(scenario)
    summary = write_run(record, out)
    save_run_pictures(record, out, summary=summary)
    _print_summary(console, summary, out)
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
            _error(str(exc))
            status = EXIT_INVALID
            continue
        console.print(f"ok: {scenario.name}", highlight=False)
    return status


# ---- live -------------------------------------------------------------------------------------


def _configure_live(p: argparse.ArgumentParser) -> None:
    _configure_sim(p)
    p.add_argument("--headless", action="store_true", help="no dashboard: a progress line")
    p.add_argument(
        "--speed",
        type=cli_types.speed,
        default=1.0,
        help=f"simulated s per wall s, {cli_types.MIN_SPEED:g} to {cli_types.MAX_SPEED:g}"
        " (default 1)",
    )
    p.add_argument(
        "--stagger",
        type=float,
        default=None,
        metavar="F",
        help="vehicles start their computations spread over this fraction of the step, so that"
        " their solves and messages do not collide (0 = all at the tick; default 0.5)",
    )
    p.add_argument(
        "--listen",
        type=cli_types.endpoint_list,
        default=[],
        help="host the router on these endpoints (default: tcp/127.0.0.1:<free port>)",
    )
    p.add_argument(
        "--connect",
        type=cli_types.endpoint_list,
        default=[],
        help="join this router (e.g. one started by `fleet router`) instead of hosting one",
    )
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow non-loopback endpoints (a fleet across machines); multicast stays off",
    )
    p.add_argument(
        "--namespace",
        type=cli_types.namespace,
        help="key namespace, A-Z a-z 0-9 _ - (default: a fresh random one)",
    )
    _configure_security(p)
    p.add_argument(
        "--credentials",
        type=Path,
        metavar="DIR",
        help="a credentials folder (made by `fleet router --credentials DIR`, or made here if"
        " missing): with --connect, the orchestrator's credentials; hosting, the router's; and"
        " the vehicles' (default when hosting: fresh ones per run in <out>/secrets)",
    )
    p.add_argument(
        "--external-vehicles",
        type=cli_types.vehicle_ids,
        default=(),
        metavar="IDS",
        help="do not spawn these vehicles (e.g. 2,3): print the command that starts each, to be"
        " run by hand (on another machine), and wait for them",
    )
    _configure_tls(p, ca=True)


INSECURE_WARNING = (
    "--insecure: no authentication and no access control: anyone who can reach the router"
    " (any process on this machine, at least) can read the fleet, forge its plans and steer it"
)


def _configure_security(p: argparse.ArgumentParser) -> None:
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--secure",
        action="store_true",
        help="Zenoh user/password authentication and a per-participant access-control list:"
        " the default (the option is kept for scripts that pass it)",
    )
    group.add_argument(
        "--insecure",
        action="store_true",
        help=f"UNSAFE, {INSECURE_WARNING.partition(': ')[2]}",
    )


def _configure_tls(p: argparse.ArgumentParser, *, ca: bool) -> None:
    if ca:
        p.add_argument(
            "--tls-ca",
            type=cli_types.existing_file,
            metavar="FILE",
            help="CA certificate (PEM) that the router's certificate must verify against, for"
            " tls/<host>:<port> endpoints (also given to the vehicles)",
        )
    p.add_argument(
        "--tls-cert",
        type=cli_types.existing_file,
        metavar="FILE",
        help="the router's certificate (PEM) for tls/ listen endpoints",
    )
    p.add_argument(
        "--tls-key",
        type=cli_types.existing_file,
        metavar="FILE",
        help="the private key (PEM) of --tls-cert",
    )


def _tls_files(args: argparse.Namespace, mode: str) -> TlsFiles | None:
    """The TLS files of the options, checked against the endpoints (ValueError)."""
    from bus.zenoh_config import TlsFiles, config_dict

    files = TlsFiles(getattr(args, "tls_ca", None), args.tls_cert, args.tls_key)
    tls = None if files == TlsFiles() else files
    listen = args.listen or ([] if mode == "client" else ["tcp/127.0.0.1:1"])
    config_dict(
        mode,
        listen=listen if mode == "router" else (),
        connect=args.connect if mode == "client" else (),
        allow_remote=args.allow_remote,
        tls=tls,
    )
    return tls


def _live_credentials(args: argparse.Namespace, scenario: Scenario) -> FleetSecrets | None:
    """The credentials folder of a live run (None: fresh secrets per run, or --insecure);
    ValueError for options that do not fit together or a folder that does not fit."""
    from bus.credentials import open_fleet_secrets, read_fleet_secrets

    external = args.external_vehicles
    unknown = sorted(set(external) - set(scenario.vehicle_ids))
    if unknown:
        raise ValueError(f"--external-vehicles: the scenario has no vehicles {unknown}")
    if not args.no_faults:
        faults = [
            f"{ev.action.value} of vehicle {ev.vehicle} at {ev.at:g} s"
            for ev in scenario.process_faults
            if ev.vehicle in external and ev.action.value != "hang"
        ]
        if faults:
            raise ValueError(
                f"--external-vehicles: the script's process faults need the process ("
                f"{', '.join(faults)}): pass --no-faults, or let the orchestrator spawn them"
            )
    if args.insecure:
        if args.credentials is not None:
            raise ValueError("--credentials and --insecure contradict each other")
        return None
    if args.credentials is None:
        if args.connect:
            raise ValueError(
                "--connect joins a router that requires credentials: pass --credentials DIR"
                " (the folder `fleet router --credentials DIR` made), or --insecure for a router"
                " without authentication (unsafe)"
            )
        if external:
            raise ValueError(
                "--external-vehicles: vehicles started by hand need their credentials before"
                " the run: pass --credentials DIR (or --insecure, unsafe)"
            )
        return None
    folder: Path = args.credentials
    if args.connect:
        secrets = read_fleet_secrets(folder)
    else:
        exists = (folder / "fleet.json").exists()
        vehicles = None if exists else scenario.vehicle_ids
        secrets, _ = open_fleet_secrets(folder, vehicles, args.namespace)
    if args.namespace is not None and args.namespace != secrets.namespace:
        raise ValueError(
            f"--namespace {args.namespace}: {folder} was made for namespace {secrets.namespace}"
        )
    problem = secrets.coverage_problem(
        {vid: scenario.neighbours(vid) for vid in scenario.vehicle_ids}
    )
    if problem is not None:
        raise ValueError(problem)
    lacking = [
        vid
        for vid in scenario.vehicle_ids
        if vid not in external and vid not in secrets.vehicle_files
    ]
    if lacking:
        raise ValueError(
            f"{folder} lacks the credentials of vehicles {lacking}, which the orchestrator spawns"
        )
    return secrets


def _run_live(args: argparse.Namespace, console: Console) -> int:
    from agents.runtime import MAX_STAGGER
    from orchestrator.live_context import DEFAULT_STAGGER, LiveError, LiveOptions
    from orchestrator.live_ui import run_live

    if args.seed is not None:
        _error("--seed applies to simulated runs; the processes of a live run are not seeded")
        return EXIT_INVALID
    stagger = DEFAULT_STAGGER if args.stagger is None else args.stagger
    if not 0.0 <= stagger <= MAX_STAGGER:
        _error(f"--stagger must be in [0, {MAX_STAGGER}] (got {stagger})")
        return EXIT_INVALID
    scenario = _sim_variant(load_scenario(args.scenario), args)
    try:
        credentials = _live_credentials(args, scenario)
        tls = _tls_files(args, "client" if args.connect else "router")
    except ValueError as exc:
        _error(str(exc))
        return EXIT_INVALID
    if tls is not None and not args.connect and tls.ca is None:
        _error("the vehicles connecting to a tls/ router need --tls-ca (the CA of --tls-cert)")
        return EXIT_INVALID
    if args.insecure:
        print(f"warning: {INSECURE_WARNING}", file=sys.stderr, flush=True)
    out = args.out if args.out is not None else Path("runs") / "live" / scenario.name
    opts = LiveOptions(
        scenario_path=args.scenario,
        headless=args.headless,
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
    )
    from orchestrator.folder_lock import FolderInUse, locked_folder

    try:
        with locked_folder(out):
            run, summary = run_live(scenario, opts, out, faults=not args.no_faults, console=console)
            return _live_results(run, summary, out, console)
    except FolderInUse as exc:
        _error(str(exc))
        return EXIT_INVALID
    except LiveError as exc:
        _error(str(exc))
        return EXIT_IO
    except KeyboardInterrupt:  # before the run's own handlers were installed, or after
        console.print("interrupted: no safety verdict")
        return EXIT_INTERRUPTED


def _live_results(run: LiveRun, summary: dict[str, Any], out: Path, console: Console) -> int:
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
    save_run_pictures(run.record, out, scenario=run.scenario, summary=summary)
    _print_summary(console, summary, out)
    if not summary["complete"]:
        console.print(f"incomplete run: {summary['stop_reason']}")
    for ex in run.exits:
        console.print(f"vehicle {ex['vehicle']} exited at t={ex['t']} s (code {ex['returncode']})")
    return EXIT_OK


def _configure_router(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--listen", type=cli_types.endpoint_list, required=True, help="endpoints to listen on"
    )
    p.add_argument("--allow-remote", action="store_true", help="allow non-loopback endpoints")
    p.add_argument(
        "--credentials",
        type=Path,
        metavar="DIR",
        help="credentials folder: reused if DIR holds one, else made there (needs --vehicles)"
        " with fresh credentials for the orchestrator and each vehicle; the router then refuses"
        " every other session and enforces the fleet's access-control list",
    )
    p.add_argument(
        "--vehicles",
        type=cli_types.vehicle_ids,
        metavar="IDS",
        help="the vehicles to make credentials for (e.g. 1-3); must match a reused folder",
    )
    p.add_argument(
        "--namespace",
        type=cli_types.namespace,
        help="the fleet's key namespace in a new folder (default: a fresh random one)",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help=f"UNSAFE, no credentials: {INSECURE_WARNING.partition(': ')[2]}",
    )
    _configure_tls(p, ca=False)


def _run_router(args: argparse.Namespace, console: Console) -> int:
    """A standalone Zenoh router for a fleet spread over machines (runs until SIGINT/SIGTERM)."""
    import signal
    import threading

    from bus.credentials import open_fleet_secrets
    from bus.zenoh_transport import ZenohError, ZenohTransport

    if args.insecure and args.credentials is not None:
        _error("--credentials and --insecure contradict each other")
        return EXIT_INVALID
    if not args.insecure and args.credentials is None:
        _error("the router needs --credentials DIR (a secure fleet), or --insecure (unsafe)")
        return EXIT_INVALID
    new_folder = args.credentials is not None and not (args.credentials / "fleet.json").exists()
    if new_folder and args.vehicles is None:
        _error(f"{args.credentials} holds no credentials yet: pass --vehicles IDS to make them")
        return EXIT_INVALID
    try:
        tls = _tls_files(args, "router")
        security = None
        if args.credentials is not None:
            secrets, created = open_fleet_secrets(args.credentials, args.vehicles, args.namespace)
            security = {
                "dictionary_file": secrets.dictionary_file,
                "access_control": secrets.access_control,
            }
        elif args.vehicles is not None or args.namespace is not None:
            raise ValueError("--vehicles and --namespace go with --credentials")
    except ValueError as exc:
        _error(str(exc))
        return EXIT_INVALID
    if args.insecure:
        print(f"warning: {INSECURE_WARNING}", file=sys.stderr, flush=True)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    try:
        router = ZenohTransport.router(
            args.listen, allow_remote=args.allow_remote, security=security, tls=tls
        )
    except ZenohError as exc:
        _error(f"cannot listen on {', '.join(args.listen)}: {' '.join(str(exc).split())}")
        return EXIT_IO
    with router:
        console.print(f"router listening on {', '.join(router.listen_endpoints)}")
        if args.credentials is not None:
            ids = ",".join(str(v) for v in secrets.vehicles)
            how = "made" if created else "reused"
            print(
                f"credentials {how} in {secrets.folder}: namespace {secrets.namespace},"
                f" vehicles {ids}; fleet live SCENARIO --connect {router.listen_endpoints[0]}"
                f" --credentials {secrets.folder}"
            )
        sys.stdout.flush()
        stop.wait()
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


def _run_campaign(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.campaign_cli import campaign_command

    return campaign_command(args, console)


# ---- registry ---------------------------------------------------------------------------------

COMMANDS: dict[str, Command] = {
    c.name: c
    for c in (
        Command("sim", "run a scenario in simulated time", _configure_sim, _run_sim),
        Command(
            "compare",
            "the paper's three cases (fault-free, Alg. 1, Alg. 2) on identical conditions",
            _configure_compare,
            _run_compare,
        ),
        Command("check", "validate scenario files", _configure_check, _run_check),
        Command(
            "live",
            "fly the fleet in real time: one process per vehicle over Zenoh, live dashboard",
            _configure_live,
            _run_live,
        ),
        Command("router", "host a standalone Zenoh router", _configure_router, _run_router),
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


def _error(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fleet`` and ``python -m orchestrator``; returns the exit code."""
    args = build_parser().parse_args(None if argv is None else list(argv))
    problem = cli_types.endpoint_problem(args)
    if problem is not None:
        _error(problem)
        return EXIT_INVALID
    console = Console(highlight=False)
    try:
        return COMMANDS[args.command].run(args, console)
    except ScenarioError as exc:
        _error(str(exc))
        return EXIT_INVALID
    except OSError as exc:
        _error(f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "))
        return EXIT_IO
