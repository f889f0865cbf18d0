"""The ``fleet router`` subcommand: a standalone Zenoh router for a fleet spread over machines,
with its credentials folder made or reused (README "Vehicles on several machines"). The options
are :mod:`orchestrator.cli_live_args`."""

from __future__ import annotations

import argparse
import sys

from rich.console import Console

from orchestrator.cli_live_args import INSECURE_WARNING
from orchestrator.cli_live_checks import tls_files
from orchestrator.cli_output import EXIT_INVALID, EXIT_IO, EXIT_OK, error

__all__ = ["run_router"]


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
        tls = tls_files(args, "router")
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
