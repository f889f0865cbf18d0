"""A fleet joining a standalone router (``fleet router``), as it would across machines: the
vehicles connect to the given endpoint, the orchestrator hosts nothing. All on 127.0.0.1.

* secure: ``fleet router --credentials DIR --vehicles 1-3`` makes the credentials folder and
  ``fleet live --connect EP --credentials DIR`` flies a short paper triangle (2.5 s, vehicle 2's
  fast channel failing at 1 s), with the verdict and the detections of the simulated run; the
  orchestrator listens on nothing. Meanwhile an orchestrator with a wrong password in its copy
  of the folder is refused: one error line, exit 1, no vehicle spawned, nothing left running;
* the same over TLS (``tls/127.0.0.1``, certificates made by ``openssl`` for the test);
* ``--insecure``: an open router and an orchestrator without credentials still fly.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
from pathlib import Path
from typing import Any

import pytest

from agents.scenario import load_scenario
from bus.credentials import Credentials
from bus.zenoh_config import free_port
from orchestrator.results import summarize
from orchestrator.sim import run_sim
from orchestrator.supervisor import pid_alive
from tests.helpers import make_tls_files
from tests.integration.procs import (
    RUN_TIMEOUT,
    Proc,
    ProcessTracker,
    fleet_pids,
    proc_cmdline,
    short_scenario,
    wait_for,
)
from tests.integration.sockets import LOOPBACK, sockets_of

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc"),
]

DURATION = 2.5  # s of flight: the fault at 1 s and its detection, little more


def expected(scenario: Path) -> tuple[str, set[tuple[int, int]]]:
    """The simulated run's verdict and its (detector, suspect) pairs."""
    s = summarize(run_sim(load_scenario(scenario)))
    verdict = "safe" if s["min_distance"] >= s["d_min"] else "violated"
    return verdict, {(d["vehicle"], d["suspect"]) for d in s["detections"]}


def check_flight(proc: Proc, out: Path, scenario: Path) -> dict[str, Any]:
    """The run ended by itself with the simulated verdict and detections, nothing left."""
    assert proc.wait_exit(RUN_TIMEOUT) == 0, proc.output()
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    verdict, detections = expected(scenario)
    found = {(d["vehicle"], d["suspect"]) for d in summary["detections"] if d["latency_s"]}
    print(
        f"\n[router] verdict {summary['verdict']} (min {summary['min_distance']} m),"
        f" detections {sorted(found)}, secure {summary['secure']}, tls {summary['tls']}"
    )
    assert summary["complete"] and summary["stop_reason"] == "end of scenario"
    assert (summary["verdict"], found) == (verdict, detections)
    assert detections == {(1, 2), (2, 2), (3, 2)}  # the test means something
    _, vehicles = fleet_pids(out)
    assert sorted(vehicles) == [1, 2, 3]
    assert [p for p in vehicles.values() if pid_alive(p)] == []
    return summary


def stop_router(router: Proc) -> None:
    assert router.popen.poll() is None, "the router ended with the fleet"
    os.kill(router.pid, signal.SIGTERM)
    assert router.wait_exit(10.0) == 0, router.output()


def test_secure_router_flies_its_fleet_and_refuses_a_wrong_password(
    tracker: ProcessTracker, tmp_path: Path
) -> None:
    scenario = short_scenario(tmp_path, DURATION)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    creds = tmp_path / "creds"
    router = tracker.router("--listen", endpoint, "--credentials", str(creds), "--vehicles", "1-3")
    assert [(s.local, s.local_port) for s in sockets_of(router.pid) if s.listening] == [
        (LOOPBACK, port)
    ]
    assert any(line.startswith(f"credentials made in {creds}") for line in router.lines())
    # an impostor: the folder with another orchestrator password
    wrong = tmp_path / "wrong"
    shutil.copytree(creds, wrong)
    Credentials("orchestrator", "0" * 32).write(wrong / "orchestrator.json")
    impostor_out = tmp_path / "impostor"
    impostor = tracker.live(
        impostor_out, "--connect", endpoint, "--credentials", str(wrong), scenario=scenario
    )
    out = tmp_path / "run"
    proc = tracker.live(out, "--connect", endpoint, "--credentials", str(creds), scenario=scenario)
    vehicles: dict[int, int] = wait_for(
        lambda: (v := fleet_pids(out)[1]) and sorted(v) == [1, 2, 3] and v,
        60.0,
        "processes.json with 3 vehicles",
    )
    for vid, pid in vehicles.items():
        pairs = list(itertools.pairwise(proc_cmdline(pid)))
        assert ("--connect", endpoint) in pairs, (vid, pairs)
        assert ("--credentials", str(creds / f"vehicle-{vid}.json")) in pairs, (vid, pairs)
    orch_socks = sockets_of(proc.pid)
    assert [s for s in orch_socks if s.listening] == [], "the orchestrator listens on a port"
    assert [s for s in orch_socks if s.udp] == []
    assert any(s.established and s.remote_port == port for s in orch_socks)

    check_flight(proc, out, scenario)
    assert impostor.wait_exit(RUN_TIMEOUT) == 1, impostor.output()
    err = [line for line in impostor.stderr if line.strip()]
    print(f"[router] impostor: {err}")
    assert err == [
        f"error: the router at {endpoint} accepts connections but refused this session:"
        " wrong or missing credentials, or a TLS certificate that does not verify"
    ]
    assert fleet_pids(impostor_out)[1] == {}, "the impostor spawned vehicles"
    assert json.loads((impostor_out / "summary.json").read_text())["verdict"] is None
    stop_router(router)


def test_secure_router_over_tls(tracker: ProcessTracker, tmp_path: Path) -> None:
    tls = make_tls_files(tmp_path / "tls")
    if tls is None:
        pytest.skip("needs the openssl command to make test certificates")
    assert tls.ca and tls.cert and tls.key
    scenario = short_scenario(tmp_path, DURATION)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    creds = tmp_path / "creds"
    router = tracker.router(
        "--listen", endpoint, "--credentials", str(creds), "--vehicles", "1-3",
        "--tls-cert", str(tls.cert), "--tls-key", str(tls.key),
    )  # fmt: skip
    out = tmp_path / "run"
    proc = tracker.live(
        out, "--connect", endpoint, "--credentials", str(creds), "--tls-ca", str(tls.ca),
        scenario=scenario,
    )  # fmt: skip
    summary = check_flight(proc, out, scenario)
    assert summary["secure"] and summary["tls"]
    stop_router(router)


def test_insecure_still_flies(tracker: ProcessTracker, tmp_path: Path) -> None:
    scenario = short_scenario(tmp_path, DURATION)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = tracker.router("--listen", endpoint, "--insecure")
    out = tmp_path / "run"
    proc = tracker.live(out, "--connect", endpoint, "--insecure", scenario=scenario)
    summary = check_flight(proc, out, scenario)
    assert summary["secure"] is False
    assert not (out / "secrets").exists()
    for p in (router, proc):
        assert any(line.startswith("warning: --insecure: ") for line in p.stderr), p.output()
    stop_router(router)
