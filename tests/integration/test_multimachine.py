"""A fleet joining a standalone router (``fleet router``), as it would across machines: the
vehicles connect to the given endpoint, the orchestrator hosts nothing."""

from __future__ import annotations

import itertools
import json
import os
import signal
import sys
from pathlib import Path

import pytest

from bus.zenoh_config import free_port
from orchestrator.supervisor import pid_alive
from tests.integration.procs import (
    RUN_TIMEOUT,
    ProcessTracker,
    fleet_pids,
    proc_cmdline,
    wait_for,
)
from tests.integration.sockets import LOOPBACK, sockets_of

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc"),
]


def test_fleet_joins_a_standalone_router(tracker: ProcessTracker, tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = tracker.spawn([sys.executable, "-m", "orchestrator", "router", "--listen", endpoint])
    router.wait_line(lambda line: "router listening" in line, 30.0, "router listening")
    assert [(s.local, s.local_port) for s in sockets_of(router.pid) if s.listening] == [
        (LOOPBACK, port)
    ]

    out = tmp_path / "run"
    proc = tracker.live(out, "--no-faults", "--connect", endpoint)
    vehicles: dict[int, int] = wait_for(
        lambda: (v := fleet_pids(out)[1]) and sorted(v) == [1, 2, 3] and v,
        60.0,
        "processes.json with 3 vehicles",
    )
    proc.wait_progress(1.0, timeout=60.0)
    for vid, pid in vehicles.items():
        argv = proc_cmdline(pid)
        pairs = list(itertools.pairwise(argv))
        assert ("--connect", endpoint) in pairs, (vid, argv)
        assert [a for a in argv if a == "--connect"] == ["--connect"], (vid, argv)
    orch_socks = sockets_of(proc.pid)
    print(
        "\n[orchestrator as client] "
        + ", ".join(
            f"{s.table} {s.local}:{s.local_port}->{s.remote}:{s.remote_port} st={s.state:02X}"
            for s in orch_socks
        )
    )
    assert [s for s in orch_socks if s.listening] == [], "the orchestrator listens on a port"
    assert [s for s in orch_socks if s.udp] == []
    assert any(s.established and s.remote_port == port for s in orch_socks)

    assert proc.wait_exit(RUN_TIMEOUT) == 0, proc.output()
    summary = json.loads((out / "summary.json").read_text())
    print(
        f"[multimachine] min_distance {summary['min_distance']}"
        f"  fast_latency_ms {summary['fast_latency_ms']}  solve_ms {summary['solve_ms']}"
    )
    assert summary["mode"] == "live"
    assert summary["min_distance"] >= 4.0
    assert [p for p in vehicles.values() if pid_alive(p)] == []

    assert router.popen.poll() is None, "the router ended with the fleet"
    os.kill(router.pid, signal.SIGTERM)
    assert router.wait_exit(10.0) == 0, router.output()
