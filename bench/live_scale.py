"""Fleet scale, live: N vehicle processes at dt = 0.1 s on this machine, with a fault.

``python -m bench.live_scale [SIZES [DURATION [STAGGERS]]]`` (defaults ``8,16,24,32 60 0,0.5``).

For each fleet size the run launches, side by side and sharing the same load:
``fleet live`` on a generated grid formation (rows of 4, 7 m apart, every vehicle linked to its
2-4 grid neighbours, cruising, the fast channel of a middle vehicle failed from 10 s to 30 s),
a bare timing loop at the same period (``bench.timing_loop``: the host's own deadline misses,
at each of the fleet's control phases: the worst of a fleet of do-nothing vehicles)
and a raw Zenoh publisher/subscriber pair through the fleet's router (``bench.zenoh_ping``;
the fleet runs ``--insecure`` so that this pair, which holds no credentials, may join it).
While it runs, ``/proc`` is sampled for CPU time and resident memory of every process. "CPU
per vehicle" is a process's whole CPU time over the run's duration (start-up included: imports,
building the controller); "steady" is the CPU time between the first and the last sample of
each vehicle during the run over that interval, the per-step cost alone.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.table import Table

from agents.runtime import control_phase
from agents.scenario import (
    FaultEvent,
    Formation,
    Link,
    Scenario,
    VehicleInit,
    load_scenario,
)
from bus.messages import Channel, FaultAction
from bus.zenoh_config import free_port
from orchestrator.scenario_toml import write_scenario

ROOT = Path(__file__).resolve().parents[1]
SPACING = 7.0  # m
ROW = 4
CLK_TCK = os.sysconf("SC_CLK_TCK")
ZENOH_THREAD = re.compile(r"^(app|net|rx|tx|acc)-\d+$")
"""Names (``comm``) of the Zenoh runtime's threads: their CPU time is the bus's share. The
vehicle's Python threads (control loop, actuator) are all named like the interpreter."""


def grid_scenario(n: int, duration: float) -> Scenario:
    """``n`` vehicles in rows of 4, linked to their grid neighbours, cruising east at 1 m/s."""
    base = load_scenario(ROOT / "scenarios" / "paper_triangle.toml")
    slots = {i + 1: ((i % ROW) * SPACING, (i // ROW) * SPACING) for i in range(n)}
    vehicles = tuple(VehicleInit(v, p, (1.0, 0.0)) for v, p in slots.items())
    links = []
    for v, (x, y) in slots.items():
        for u, (x2, y2) in slots.items():
            if u > v and abs(x - x2) + abs(y - y2) == SPACING:
                links.append(Link(v, u))
    middle = min(slots, key=lambda v: abs(slots[v][0] - 1.5 * SPACING) + abs(slots[v][1]))
    faults = (
        FaultEvent(10.0, middle, Channel.FAST, FaultAction.FAIL),
        FaultEvent(30.0, middle, Channel.FAST, FaultAction.RESTORE),
    )
    return dataclasses.replace(
        base,
        name=f"grid_{n}",
        description=f"{n} vehicles in a grid, fast channel of {middle} failed 10-30 s",
        timing=dataclasses.replace(base.timing, duration=duration),
        vehicles=vehicles,
        links=tuple(links),
        formations=(Formation(0.0, tuple(sorted(slots.items()))),),
        faults=tuple(f for f in faults if f.at <= duration),
    )


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


def _bus_cpu_s(pid: int) -> float | None:
    """CPU seconds of ``pid``'s Zenoh runtime threads (see :data:`ZENOH_THREAD`)."""
    total = 0.0
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return None
    for task in tasks:
        try:
            if not ZENOH_THREAD.match((task / "comm").read_text().strip()):
                continue
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / CLK_TCK
    return total


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


@dataclass
class ScaleResult:
    n: int
    duration: float
    ready_s: float  # wall s from launching `fleet live` to its first progress line
    summary: dict[str, object]
    baseline: dict[str, Any]  # bench.timing_loop's output
    ping: dict[str, float]
    stagger: float  # fraction of the step the control phases are spread over
    cpu_vehicle_s: float  # mean CPU seconds per vehicle process
    cpu_bus_s: float  # of which in the Zenoh runtime's threads
    cpu_orchestrator_s: float
    cpu_router_s: float  # of which in its Zenoh threads (it hosts the router)
    solve_s: float  # mean per vehicle, from telemetry solve times
    rss_vehicle_mb: float  # mean of each vehicle's peak
    wall_s: float
    steady_vehicle: float = float("nan")  # CPU s per s of each vehicle while running, mean
    steady_bus: float = float("nan")  # of which in the Zenoh runtime's threads


def run_scale(n: int, duration: float, workdir: Path, stagger: float = 0.5) -> ScaleResult:
    sc = grid_scenario(n, duration)
    tag = f"{n}_{stagger:g}"
    path = write_scenario(sc, workdir / f"grid_{tag}.toml")
    out = workdir / f"run_{tag}"
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    py = sys.executable
    t0 = time.monotonic()
    fleet = subprocess.Popen(
        [
            py,
            "-m",
            "orchestrator",
            "live",
            str(path),
            "--headless",
            "--out",
            str(out),
            "--listen",
            endpoint,
            "--stagger",
            repr(stagger),
            "--insecure",  # the zenoh_ping pair joins the fleet's router without credentials
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    helpers: list[subprocess.Popen[bytes]] = []
    ready_s = float("nan")
    cpu: dict[int, float] = {}
    bus: dict[int, float] = {}
    rss: dict[int, float] = {}
    first: dict[int, tuple[float, float, float]] = {}  # pid -> (monotonic s, cpu s, bus s)
    latest: dict[int, tuple[float, float, float]] = {}
    try:
        assert fleet.stdout is not None
        for line in fleet.stdout:
            if line.startswith("t="):
                ready_s = time.monotonic() - t0
                break
        window = max(5.0, duration - 5.0)
        key = "bench/ping"
        helpers = [
            subprocess.Popen(
                [
                    py,
                    "-m",
                    "bench.timing_loop",
                    str(sc.timing.dt),
                    str(window),
                    str(workdir / f"loop_{tag}.json"),
                    ",".join(repr(control_phase(sc, v, stagger)) for v in sc.vehicle_ids),
                ],
                cwd=ROOT,
            ),
            subprocess.Popen(
                [
                    py,
                    "-m",
                    "bench.zenoh_ping",
                    "sub",
                    endpoint,
                    key,
                    str(window),
                    str(workdir / f"ping_{tag}.json"),
                ],
                cwd=ROOT,
            ),
            subprocess.Popen(
                [py, "-m", "bench.zenoh_ping", "pub", endpoint, key, "10", str(window - 1.0)],
                cwd=ROOT,
            ),
        ]
        pids_file = out / "processes.json"
        while fleet.poll() is None:
            if pids_file.exists():
                try:
                    pids = json.loads(pids_file.read_text())
                except ValueError:
                    pids = {"vehicles": {}}
                for pid in [pids.get("orchestrator", fleet.pid), *pids["vehicles"].values()]:
                    c, r = _cpu_s(int(pid)), _rss_mb(int(pid))
                    if c is not None:
                        cpu[int(pid)] = c
                    b = _bus_cpu_s(int(pid))
                    if b is not None:
                        bus[int(pid)] = b
                    if c is not None and b is not None:
                        sample = (time.monotonic(), c, b)
                        first.setdefault(int(pid), sample)
                        latest[int(pid)] = sample
                    if r is not None:
                        rss[int(pid)] = max(rss.get(int(pid), 0.0), r)
            for _line in fleet.stdout:  # drain progress output between samples
                break
            time.sleep(0.5)
        for h in helpers:
            h.wait(timeout=30)
    finally:
        procs: list[subprocess.Popen[str] | subprocess.Popen[bytes]] = [fleet, *helpers]
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    wall = time.monotonic() - t0
    summary = json.loads((out / "summary.json").read_text())
    pids = json.loads((out / "processes.json").read_text())
    vehicle_pids = [int(p) for p in pids["vehicles"].values()]
    orch = int(pids["orchestrator"])
    steady = [
        ((latest[p][1] - first[p][1]) / span, (latest[p][2] - first[p][2]) / span)
        for p in vehicle_pids
        if p in first and (span := latest[p][0] - first[p][0]) > 0
    ]
    solve_total = 0.0
    with (out / "telemetry.jsonl").open() as f:
        for line in f:
            solve_total += json.loads(line)["solve_ms"] / 1e3
    return ScaleResult(
        n=n,
        duration=duration,
        ready_s=ready_s,
        summary=summary,
        baseline=json.loads((workdir / f"loop_{tag}.json").read_text()),
        ping=json.loads((workdir / f"ping_{tag}.json").read_text()),
        stagger=stagger,
        cpu_vehicle_s=sum(cpu.get(p, 0.0) for p in vehicle_pids) / n,
        cpu_bus_s=sum(bus.get(p, 0.0) for p in vehicle_pids) / n,
        cpu_orchestrator_s=cpu.get(orch, 0.0),
        cpu_router_s=bus.get(orch, 0.0),
        solve_s=solve_total / n,
        rss_vehicle_mb=sum(rss.get(p, 0.0) for p in vehicle_pids) / n,
        wall_s=wall,
        steady_vehicle=sum(c for c, _ in steady) / len(steady) if steady else float("nan"),
        steady_bus=sum(b for _, b in steady) / len(steady) if steady else float("nan"),
    )


def scale_table(results: list[ScaleResult]) -> Table:
    t = Table(
        title="5. Fleet scale, live: dt = 0.1 s, grid formation, fault 10-30 s",
        title_justify="left",
    )
    for col in (
        "vehicles",
        "stagger",
        "steps",
        "deadline misses (fleet)",
        "bare loop misses: worst phase (phase 0)",
        "fast latency p50/p99 ms",
        "raw zenoh p50/p99 ms",
        "solve p50/p99 ms",
        "CPU per vehicle %",
        "of which bus %",
        "of which solve %",
        "steady CPU per vehicle % (bus)",
        "orchestrator CPU %",
        "of which router %",
        "RSS per vehicle MB",
        "ready s",
        "min dist m",
    ):
        t.add_column(col, justify="right")
    for r in results:
        s = r.summary
        lat = s.get("fast_latency_ms", {})
        solve = s.get("solve_ms", {})
        assert isinstance(lat, dict) and isinstance(solve, dict)
        dur = r.duration
        t.add_row(
            str(r.n),
            f"{r.stagger:g}",
            str(s.get("steps")),
            str(s.get("deadline_misses")),
            f"{r.baseline['worst_misses']} ({r.baseline['misses']}; phase 0 p99 late"
            f" {r.baseline['late_ms_p99']:.1f} ms)",
            f"{lat.get('p50', 0):.2f} / {lat.get('p99', 0):.2f}",
            f"{r.ping.get('p50_ms') or 0:.2f} / {r.ping.get('p99_ms') or 0:.2f}",
            f"{solve.get('p50', 0):.2f} / {solve.get('p99', 0):.2f}",
            f"{100 * r.cpu_vehicle_s / dur:.1f}",
            f"{100 * r.cpu_bus_s / dur:.1f}",
            f"{100 * r.solve_s / dur:.1f}",
            f"{100 * r.steady_vehicle:.2f} ({100 * r.steady_bus:.2f})",
            f"{100 * r.cpu_orchestrator_s / dur:.1f}",
            f"{100 * r.cpu_router_s / dur:.1f}",
            f"{r.rss_vehicle_mb:.0f}",
            f"{r.ready_s:.1f}",
            f"{s.get('min_distance')}",
        )
    return t


def run_scale_bench(
    sizes: list[int], duration: float, staggers: tuple[float, ...] = (0.0, 0.5)
) -> list[ScaleResult]:
    """Each size with each stagger (0: every vehicle computes at the tick, the baseline)."""
    with tempfile.TemporaryDirectory(prefix="fleet-scale-") as tmp:
        return [run_scale(n, duration, Path(tmp), st) for n in sizes for st in staggers]


if __name__ == "__main__":
    from rich.console import Console

    sizes = [int(x) for x in (sys.argv[1] if len(sys.argv) > 1 else "8,16,24,32").split(",")]
    duration = float(sys.argv[2]) if len(sys.argv) > 2 else 60.0
    staggers = tuple(float(x) for x in (sys.argv[3] if len(sys.argv) > 3 else "0,0.5").split(","))
    Console(width=220).print(scale_table(run_scale_bench(sizes, duration, staggers)))
