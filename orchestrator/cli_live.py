"""The ``fleet live`` and ``fleet router`` subcommands: their options (security, TLS,
endpoints), the credentials they use and their results (``docs/orchestrator.md``, README
"Security")."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console

from agents.scenario import Scenario, load_scenario
from orchestrator import cli_types
from orchestrator.cli_output import (
    EXIT_INTERRUPTED,
    EXIT_INVALID,
    EXIT_IO,
    EXIT_OK,
    configure_run,
    error,
    linked_violation,
    print_summary,
    sim_variant,
    violation_exit,
)
from orchestrator.run_dirs import new_run_dir

if TYPE_CHECKING:
    from bus.credentials import FleetSecrets
    from bus.zenoh_config import TlsFiles
    from orchestrator.live import LiveRun

__all__ = ["INSECURE_WARNING", "configure_live", "configure_router", "run_live", "run_router"]


def configure_live(p: argparse.ArgumentParser) -> None:
    configure_run(p, kind="live")
    p.add_argument("--headless", action="store_true", help="no dashboard: a progress line")
    p.add_argument(
        "--exit-at-end", action="store_true", help="leave the dashboard when the run ends, not at q"
    )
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
        credentials = _live_credentials(args, scenario)
        tls = _tls_files(args, "client" if args.connect else "router")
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


def configure_router(p: argparse.ArgumentParser) -> None:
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


def run_router(args: argparse.Namespace, console: Console) -> int:
    """A standalone Zenoh router for a fleet spread over machines (runs until SIGINT/SIGTERM)."""
    import signal
    import threading

    from bus.credentials import open_fleet_secrets
    from bus.zenoh_transport import ZenohError, ZenohTransport

    if args.insecure and args.credentials is not None:
        error("--credentials and --insecure contradict each other")
        return EXIT_INVALID
    if not args.insecure and args.credentials is None:
        error("the router needs --credentials DIR (a secure fleet), or --insecure (unsafe)")
        return EXIT_INVALID
    new_folder = args.credentials is not None and not (args.credentials / "fleet.json").exists()
    if new_folder and args.vehicles is None:
        error(f"{args.credentials} holds no credentials yet: pass --vehicles IDS to make them")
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
        error(str(exc))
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
        error(f"cannot listen on {', '.join(args.listen)}: {' '.join(str(exc).split())}")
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
