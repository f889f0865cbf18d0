"""The checks of the ``fleet live`` and ``fleet router`` options against each other and the
scenario: the TLS files against the endpoints, the credentials folder against the vehicles to
spawn and to start by hand (``docs/orchestrator.md``, README "Security"); ValueError with the
message to print."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from agents.scenario import Scenario

if TYPE_CHECKING:
    from bus.credentials import FleetSecrets
    from bus.zenoh_config import TlsFiles

__all__ = ["live_credentials", "tls_files"]


def tls_files(args: argparse.Namespace, mode: str) -> TlsFiles | None:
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


def live_credentials(args: argparse.Namespace, scenario: Scenario) -> FleetSecrets | None:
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
