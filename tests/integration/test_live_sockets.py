"""A live fleet binds nothing but 127.0.0.1 and opens no UDP socket (multicast scouting off),
checked against the kernel's socket tables for the orchestrator and every vehicle process."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from tests.integration.procs import ProcessTracker, fleet_pids, proc_cmdline, wait_for
from tests.integration.sockets import LOOPBACK, Sock, sockets_of

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc"),
]


def _connect_port(pid: int) -> int:
    argv = proc_cmdline(pid)
    endpoints = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--connect"]
    assert len(endpoints) == 1 and endpoints[0].startswith("tcp/127.0.0.1:"), argv
    return int(endpoints[0].rsplit(":", 1)[1])


def test_live_fleet_sockets_are_loopback_only(tracker: ProcessTracker, tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = tracker.live(out, "--no-faults")
    vehicles: dict[int, int] = wait_for(
        lambda: (v := fleet_pids(out)[1]) and sorted(v) == [1, 2, 3] and v,
        60.0,
        "processes.json with 3 vehicles",
    )
    proc.wait_progress(1.0, timeout=60.0)
    orch = proc.pid
    assert fleet_pids(out)[0] == orch
    port = _connect_port(vehicles[1])

    fleet = {"orchestrator": orch, **{f"vehicle {v}": pid for v, pid in vehicles.items()}}
    socks: dict[str, list[Sock]] = {name: sockets_of(pid) for name, pid in fleet.items()}
    for name, found in socks.items():
        print(
            f"\n[{name}] "
            + ", ".join(
                f"{s.table} {s.local}:{s.local_port}->{s.remote}:{s.remote_port} st={s.state:02X}"
                for s in found
            )
        )

    for name, found in socks.items():
        assert [s for s in found if s.listening and s.local != LOOPBACK] == [], name
        assert [s for s in found if s.udp] == [], f"{name} has UDP sockets (scouting?)"
        for s in found:
            if s.tcp and not s.listening:
                assert s.local.is_loopback and s.remote.is_loopback, (name, s)
    # the orchestrator hosts the one router the vehicles joined; the vehicles listen on nothing
    assert [(s.local, s.local_port) for s in socks["orchestrator"] if s.listening] == [
        (LOOPBACK, port)
    ]
    for vid, pid in vehicles.items():
        name = f"vehicle {vid}"
        assert _connect_port(pid) == port
        assert [s for s in socks[name] if s.listening] == [], name
        assert any(s.established and s.remote_port == port for s in socks[name]), name

    os.kill(orch, signal.SIGINT)  # no need to fly the remaining 10 s
    assert proc.wait_exit(15.0) == 128 + signal.SIGINT, proc.output()
