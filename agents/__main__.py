"""``python -m agents``: run one vehicle process (normally spawned by ``fleet live``)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from agents.algorithm import Algorithm
from agents.runtime import MAX_STAGGER, VehicleOptions, run_vehicle
from agents.scenario import ScenarioError
from bus.credentials import Credentials
from bus.zenoh_config import validate_endpoint


def parse_args(argv: list[str] | None = None) -> VehicleOptions:
    p = argparse.ArgumentParser(prog="python -m agents", description=__doc__)
    p.add_argument("scenario", type=Path)
    p.add_argument("--vehicle", type=int, required=True)
    p.add_argument("--connect", action="append", required=True, help="router endpoint")
    p.add_argument("--namespace", required=True)
    p.add_argument(
        "--run-id", required=True, help="the orchestrator's run id: control of others is ignored"
    )
    p.add_argument(
        "--epoch",
        type=float,
        metavar="S",
        help="the run's start epoch (wall s, restart): no start command is awaited",
    )
    p.add_argument("--algorithm", choices=[a.value for a in Algorithm])
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--parent-pid", type=int)
    p.add_argument("--allow-remote", action="store_true")
    p.add_argument("--initial-state", type=float, nargs=4, metavar=("PX", "PY", "VX", "VY"))
    p.add_argument(
        "--initial-step",
        type=int,
        metavar="K",
        help="the step at which --initial-state held; the vehicle coasts from there (restart)",
    )
    p.add_argument("--start-timeout", type=float, default=60.0)
    p.add_argument(
        "--stagger",
        type=float,
        default=0.0,
        metavar="F",
        help="spread the fleet's control computations over this fraction of the step (0-0.8)",
    )
    p.add_argument(
        "--credentials",
        type=Path,
        metavar="FILE",
        help="this vehicle's credentials (vehicle-<id>.json of the fleet's credentials folder)",
    )
    p.add_argument(
        "--tls-ca", type=Path, metavar="FILE", help="CA certificate of a tls/<host>:<port> router"
    )
    p.add_argument(
        "--setup",
        type=Path,
        metavar="FILE",
        help="the model's set-up matrices (model_setup.json of the run folder; default: computed)",
    )
    # tests of the shutdown escalation only: ignore SIGTERM and the stop command
    p.add_argument("--ignore-sigterm", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if not a.speed > 0:
        p.error(f"--speed must be > 0 (got {a.speed})")
    if a.epoch is not None and not (math.isfinite(a.epoch) and a.epoch >= 0.0):
        p.error(f"--epoch must be a finite time >= 0 (got {a.epoch})")
    if not 0.0 <= a.stagger <= MAX_STAGGER:
        p.error(f"--stagger must be in [0, {MAX_STAGGER}] (got {a.stagger})")
    try:
        for ep in a.connect:
            validate_endpoint(ep, allow_remote=a.allow_remote)
        if a.credentials is not None:
            Credentials.read(a.credentials)
    except ValueError as exc:
        p.error(str(exc))
    if a.tls_ca is not None and not a.tls_ca.is_file():
        p.error(f"--tls-ca {a.tls_ca}: no such file")
    return VehicleOptions(
        scenario=a.scenario,
        vehicle=a.vehicle,
        connect=tuple(a.connect),
        namespace=a.namespace,
        algorithm=a.algorithm,
        speed=a.speed,
        parent_pid=a.parent_pid,
        allow_remote=a.allow_remote,
        initial_state=tuple(a.initial_state) if a.initial_state else None,
        initial_step=a.initial_step,
        start_timeout=a.start_timeout,
        ignore_sigterm=a.ignore_sigterm,
        credentials=a.credentials,
        tls_ca=a.tls_ca,
        stagger=a.stagger,
        run_id=a.run_id,
        epoch=a.epoch,
        setup=a.setup,
    )


def main(argv: list[str] | None = None) -> int:
    opts = parse_args(argv)
    try:
        return run_vehicle(opts)
    except ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
