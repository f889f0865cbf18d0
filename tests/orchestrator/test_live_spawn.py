"""A spawned vehicle's command line: the run's set-up matrices for the vehicles it spawns,
none for an external vehicle (started by hand elsewhere, it computes them itself)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

from agents.__main__ import parse_args
from agents.scenario import load_scenario
from orchestrator.live_context import LiveOptions, RunContext
from orchestrator.live_external import ExternalVehicles
from orchestrator.live_security import Connection
from orchestrator.live_spawn import VehicleLauncher

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"


def launcher(external: frozenset[int], setup: Path | None, folder: Path) -> VehicleLauncher:
    ctx: Any = SimpleNamespace(
        opts=LiveOptions(PAPER),
        keys=SimpleNamespace(namespace="ns1"),
        run_id="abcd",
        scenario=load_scenario(PAPER),
        external=external,
        setup_file=setup,
    )
    connection: Any = SimpleNamespace(endpoints=("tcp/127.0.0.1:7447",), secrets=None)
    commands = ExternalVehicles(folder / "external_vehicles.txt")
    return VehicleLauncher(cast(RunContext, ctx), cast(Connection, connection), commands)


def test_spawned_vehicles_read_the_runs_setup_and_external_ones_compute_it(
    tmp_path: Path,
) -> None:
    setup = tmp_path / "model_setup.json"
    spawner = launcher(frozenset({2}), setup, tmp_path)
    assert parse_args(spawner.argv(1)[3:]).setup == setup
    assert parse_args(spawner.argv(2)[3:]).setup is None
    assert parse_args(launcher(frozenset(), None, tmp_path).argv(1)[3:]).setup is None
