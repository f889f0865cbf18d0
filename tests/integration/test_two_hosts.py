"""A real two-host fleet, authenticated: two network namespaces joined by a veth pair
(``tests/integration/netns.py``: host A 192.0.2.1, host B 192.0.2.2, nothing else reachable).

On host A: ``fleet router --listen tcp/192.0.2.1:7447 --credentials DIR --vehicles 1-3`` and
the orchestrator joining it (``fleet live --connect ... --credentials DIR --external-vehicles
2,3``), which spawns vehicle 1 and prints how to start the other two. On host B: vehicles 2
and 3, started by hand with those command lines and only their own credentials file (copied
over, mode 0600, as one would with scp). The paper triangle flies; the verdict and the
detections are the simulated run's. Meanwhile, from host B, an orchestrator whose copy of the
folder has a wrong password and a vehicle with a wrong password are refused (one error line
each, a nonzero exit, nothing spawned). The namespaces are deleted afterwards; the test skips
where they cannot be made.
"""

from __future__ import annotations

import ipaddress
import json
import re
import shlex
import shutil
import stat
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from agents.scenario import load_scenario
from bus.credentials import Credentials
from orchestrator.results import summarize
from orchestrator.sim import run_sim
from tests.integration import netns
from tests.integration.procs import REPO, RUN_TIMEOUT, SCENARIO, ProcessTracker, fleet_pids
from tests.integration.sockets import sockets_of

pytestmark = pytest.mark.integration

PORT = 7447  # nothing else listens in a fresh namespace
ENDPOINT = f"tcp/{netns.HOST_A}:{PORT}"
EXTERNAL_RE = re.compile(r"^external vehicle (\d+): (.+)$")


@pytest.fixture
def hosts() -> Iterator[netns.TwoHosts]:
    reason = netns.unavailable()
    if reason is not None:
        pytest.skip(reason)
    try:
        with netns.two_hosts() as made:
            yield made
    except netns.NamespaceError as exc:
        pytest.skip(f"cannot make network namespaces here: {exc}")
    assert not made.exists(), "a namespace of the test is left behind"


def python(*args: str) -> list[str]:
    return [sys.executable, *args]


def test_two_hosts_fly_the_paper_triangle_authenticated(
    hosts: netns.TwoHosts, tracker: ProcessTracker, tmp_path: Path
) -> None:
    # (fixture order: the tracker ends every process before the namespaces are deleted)
    creds = tmp_path / "host-a" / "creds"
    router = tracker.router(
        "--listen", ENDPOINT, "--allow-remote", "--credentials", str(creds),
        "--vehicles", "1-3", prefix=hosts.on_a,
    )  # fmt: skip
    out = tmp_path / "host-a" / "run"
    tracker.watch(out)
    orch = tracker.spawn(
        [*hosts.on_a, *python("-m", "orchestrator", "live", SCENARIO, "--headless", "--no-pictures"),
         "--out", str(out), "--connect", ENDPOINT, "--allow-remote",
         "--credentials", str(creds), "--external-vehicles", "2,3"]
    )  # fmt: skip
    commands: dict[int, list[str]] = {}
    for _ in (2, 3):
        vid, line = orch.wait_line(
            lambda ln: (m := EXTERNAL_RE.match(ln)) and int(m.group(1)) not in commands and m,
            60.0,
            "the command line of an external vehicle",
        ).groups()
        commands[int(vid)] = shlex.split(line)
    assert sorted(commands) == [2, 3]

    # host B: each vehicle's own credentials file, copied over with its mode
    host_b = tmp_path / "host-b"
    host_b.mkdir(mode=0o700)
    vehicles = {}
    for vid, argv in commands.items():
        assert argv[:3] == [sys.executable, "-m", "agents"], argv
        assert "--parent-pid" not in argv and "--allow-remote" in argv
        given = argv.index("--credentials") + 1
        mine = host_b / Path(argv[given]).name
        shutil.copy2(argv[given], mine)
        assert stat.S_IMODE(mine.stat().st_mode) == 0o600
        argv[given] = str(mine)
        vehicles[vid] = tracker.spawn([*hosts.on_b, *argv])

    # impostors on host B, while the fleet flies: wrong orchestrator and vehicle passwords
    wrong = host_b / "wrong-creds"
    shutil.copytree(creds, wrong)
    Credentials("orchestrator", "0" * 32).write(wrong / "orchestrator.json")
    impostor_out = host_b / "impostor"
    tracker.watch(impostor_out)
    impostor = tracker.spawn(
        [*hosts.on_b, *python("-m", "orchestrator", "live", SCENARIO, "--headless"),
         "--out", str(impostor_out), "--connect", ENDPOINT, "--allow-remote",
         "--credentials", str(wrong)]
    )  # fmt: skip
    bad_vehicle = list(commands[2])
    Credentials("vehicle-2", "0" * 32).write(host_b / "wrong-vehicle-2.json")
    bad_vehicle[bad_vehicle.index("--credentials") + 1] = str(host_b / "wrong-vehicle-2.json")
    impostor_vehicle = tracker.spawn([*hosts.on_b, *bad_vehicle])

    # vehicle 2 talks to host A's router from host B, over the veth pair
    orch.wait_progress(1.0, timeout=60.0)
    links = [s for s in sockets_of(vehicles[2].pid) if s.established]
    shown = [f"{s.local}:{s.local_port}->{s.remote}:{s.remote_port}" for s in links]
    print(f"\n[two hosts] vehicle 2's connections: {shown}")
    assert links and all(
        (s.local, s.remote, s.remote_port)
        == (ipaddress.ip_address(netns.HOST_B), ipaddress.ip_address(netns.HOST_A), PORT)
        for s in links
    ), links

    assert orch.wait_exit(RUN_TIMEOUT) == 0, orch.output()
    for vid, proc in vehicles.items():
        assert proc.wait_exit(30.0) == 0, (vid, proc.output())
    summary = json.loads((out / "summary.json").read_text())
    sim = summarize(run_sim(load_scenario(REPO / SCENARIO)))
    sim_verdict = "safe" if sim["min_distance"] >= sim["d_min"] else "violated"
    detections = {(d["vehicle"], d["suspect"]) for d in summary["detections"] if d["latency_s"]}
    print(
        f"[two hosts] verdict {summary['verdict']} (min {summary['min_distance']} m; simulated"
        f" {sim['min_distance']} m), detections (vehicle, suspect, latency s): "
        f"{[(d['vehicle'], d['suspect'], d['latency_s']) for d in summary['detections']]},"
        f" rows {summary['telemetry_rows']}, deadline misses {summary['deadline_misses']}"
    )
    assert summary["complete"] and summary["stop_reason"] == "end of scenario"
    assert summary["secure"] is True and summary["external_vehicles"] == [2, 3]
    assert summary["verdict"] == sim_verdict == "safe"
    assert detections == {(d["vehicle"], d["suspect"]) for d in sim["detections"]}
    assert detections == {(1, 2), (2, 2), (3, 2)}
    ends = {e["vehicle"]: e["ending"] for e in summary["process_ends"]}
    assert ends[2] == ends[3] == "left", summary["process_ends"]
    assert sorted(fleet_pids(out)[1]) == [1]  # the orchestrator spawned vehicle 1 only

    # the impostors: refused, one error line each, nothing spawned
    assert impostor.wait_exit(RUN_TIMEOUT) == 1, impostor.output()
    assert [ln for ln in impostor.stderr if ln.strip()] == [
        f"error: the router at {ENDPOINT} accepts connections but refused this session:"
        " wrong or missing credentials, or a TLS certificate that does not verify"
    ]
    assert fleet_pids(impostor_out)[1] == {}
    assert impostor_vehicle.wait_exit(RUN_TIMEOUT) == 5, impostor_vehicle.output()
    refused = [ln for ln in impostor_vehicle.stderr if ln.strip()]
    print(f"[two hosts] impostors: {impostor.stderr[-1]!r}; {refused!r}")
    assert len(refused) == 1 and refused[0].startswith(
        f"vehicle 2: stopping: no router at {ENDPOINT} accepted this session (with credentials)"
    ), refused
    router.popen.terminate()
    assert router.wait_exit(10.0) == 0, router.output()
