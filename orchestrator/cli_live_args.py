"""The options of ``fleet live`` and ``fleet router``: the run, the endpoints, security, TLS
and the credentials folder (``docs/orchestrator.md``, README "Security"). Their checks against
each other and the scenario are :mod:`orchestrator.cli_live_checks`."""

from __future__ import annotations

import argparse
from pathlib import Path

from orchestrator import cli_types
from orchestrator.cli_output import configure_run

__all__ = ["INSECURE_WARNING", "configure_live", "configure_router"]

INSECURE_WARNING = (
    "--insecure: no authentication and no access control: anyone who can reach the router"
    " (any process on this machine, at least) can read the fleet, forge its plans and steer it"
)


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
