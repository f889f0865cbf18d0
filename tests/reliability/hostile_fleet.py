"""The live fleet under attack in the hostile-payload, spoofing and two-fleet tests: started on
a known port and namespace, its clock, an attacker's session on its router and real plans
captured from it (no tests here).

* :func:`start_fleet`: ``fleet live ... --headless --no-faults --listen tcp/127.0.0.1:<port>
  --namespace <ns>`` through a :class:`tests.integration.procs.ProcessTracker`, so the test
  knows the router's endpoint and the keys, and every PID is cleaned up and proven gone;
  secure (the default) unless ``insecure``;
* :func:`attacker`: a Zenoh client session on that router whose publishers use congestion
  control BLOCK on every fleet key (a hostile payload is then never dropped silently on the
  way, so "rejected == received" can be checked exactly).
"""

import json
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.scenario import Scenario, load_scenario
from bus.credentials import Credentials
from bus.keys import KeyBuilder
from bus.messages import Channel
from bus.zenoh_config import free_port, loopback_endpoint
from bus.zenoh_transport import ZenohTransport
from tests.integration.procs import REPO, RUN_TIMEOUT, Proc, ProcessTracker, fleet_pids, wait_for

SCENARIO_PATH = REPO / "scenarios" / "paper_triangle.toml"
SCENARIO = load_scenario(SCENARIO_PATH)


@dataclass
class Fleet:
    proc: Proc
    out: Path
    endpoint: str
    keys: KeyBuilder
    scenario: Scenario

    @property
    def namespace(self) -> str:
        return self.keys.namespace

    def vehicles(self) -> dict[int, int]:
        return fleet_pids(self.out)[1]

    def plan_keys(self) -> list[tuple[int, str]]:
        """(vehicle, key) of every plan key of the fleet, fast and slow."""
        return [
            (vid, self.keys.plan(vid, ch))
            for vid in self.scenario.vehicle_ids
            for ch in (Channel.FAST, Channel.SLOW)
        ]

    def subscribers(self, vid: int) -> int:
        """How many vehicles subscribe to ``vid``'s plan keys (its neighbours)."""
        return sum(1 for v in self.scenario.vehicle_ids if vid in self.scenario.neighbours(v))

    def summary(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.out / "summary.json").read_text())
        return data

    def telemetry(self) -> list[dict[str, Any]]:
        text = (self.out / "telemetry.jsonl").read_text()
        return [json.loads(line) for line in text.splitlines() if line.strip()]


def start_fleet(
    tracker: ProcessTracker,
    out: Path,
    *extra: str,
    scenario_path: Path = SCENARIO_PATH,
    namespace: str | None = None,
    insecure: bool = False,
) -> Fleet:
    """Start a headless fault-free live run on a known port and namespace (``insecure``: with
    ``--insecure``, an open bus); returns once all its vehicle processes are listed in
    processes.json (not yet flying)."""
    port = free_port()
    endpoint = loopback_endpoint(port)
    ns = namespace or f"hostile{uuid.uuid4().hex[:8]}"
    tracker.watch(out)
    argv = [
        sys.executable, "-m", "orchestrator", "live", str(scenario_path), "--out", str(out),
        "--headless", "--no-faults", "--no-pictures", "--listen", endpoint, "--namespace", ns, *extra,
        *(["--insecure"] if insecure else []),
    ]  # fmt: skip
    proc = tracker.spawn(argv)
    scenario = load_scenario(scenario_path)
    fleet = Fleet(proc, out, endpoint, KeyBuilder(ns), scenario)
    want = sorted(scenario.vehicle_ids)

    def listed() -> bool:
        orch, vehicles = fleet_pids(out)
        return orch == proc.pid and sorted(vehicles) == want

    wait_for(listed, 60.0, f"processes.json listing vehicles {want}")
    return fleet


class FleetClock:
    """The fleet's time axis as seen from the headless progress lines: after
    :meth:`sync` at a line with ``t``, ``now()`` extrapolates with the wall clock."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self._t0 = 0.0
        self._w0 = 0.0

    def sync(self, t_min: float, timeout: float = 90.0) -> float:
        t = self.fleet.proc.wait_progress(t_min, timeout=timeout)
        self._t0, self._w0 = t, time.monotonic()
        return t

    def now(self) -> float:
        return self._t0 + (time.monotonic() - self._w0)


def attacker(
    fleet: Fleet, auth: Credentials | None = None, connect_timeout: float = 10.0
) -> ZenohTransport:
    """A client session on the fleet's router; BLOCK congestion control on every fleet key."""
    return ZenohTransport.client(
        [fleet.endpoint],
        blocking_keys=(f"fleet/{fleet.namespace}/**",),
        auth=auth,
        connect_timeout=connect_timeout,
    )


def capture_plans(session: ZenohTransport, fleet: Fleet, count: int, timeout: float) -> list[bytes]:
    """``count`` real plan payloads of the fleet (from its fast keys)."""
    got: list[bytes] = []
    lock = threading.Lock()

    def on(_key: str, payload: bytes) -> None:
        with lock:
            if len(got) < count:
                got.append(payload)

    sub = session.subscribe(fleet.keys.plans(Channel.FAST), on)
    try:
        wait_for(lambda: len(got) >= count, timeout, f"{count} real plans captured")
    finally:
        sub.close()
    with lock:
        return list(got)


def finish(fleet: Fleet) -> dict[str, Any]:
    """Wait for the run to end by itself (exit code 0) and return its summary."""
    rc = fleet.proc.wait_exit(RUN_TIMEOUT + fleet.scenario.timing.duration)
    assert rc == 0, fleet.proc.output()
    return fleet.summary()
