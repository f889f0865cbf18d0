"""Monte Carlo safety campaign: ``fleet campaign SCENARIO --runs N --seed S [--jobs J]``.

Each run ``i`` draws its conditions from the ranges of the scenario's ``[campaign]`` table
(:class:`~orchestrator.scenario.Campaign`; ``scenarios/README.md`` documents every key): which
vehicles' fast channels fail and when, the slow channel's delay in steps, the loss rates of the
channels, and a formation command (scale and rotation of the first formation, and the time it
is given). The draw depends only on ``(seed, i)`` (:func:`draw_run`), so a campaign is
reproducible run by run and the runs can be spread over worker processes in any order.

Every draw is flown in the simulated runner twice, on identical conditions (same draw, same
channel random streams): with Algorithm 1 (naive DRHC) and with Algorithm 2 (reconfigurable,
tubes). The workers are ``spawn``-started processes of a :class:`ProcessPoolExecutor`; each gets
the scenario as a plain dict (:meth:`Scenario.to_dict`, validated again by
:func:`parse_scenario`), so nothing is inherited from the parent. Results are sorted by run
index, so ``campaign.json`` is byte-identical for the same scenario, seed and run count whatever
``--jobs`` is. Wall-clock figures go to ``campaign_timing.json``.

Per run and algorithm (all measured on the true states, like ``summary.json``): the minimum
distance over all pairs (m), ``collision_free`` (no pair ever below ``safety.d_min``), the RMS
formation error (m), the largest detection latency of the scripted faults (s) and the number
of missed detections, false alarms (:func:`false_alarms`), QP failures, fallback steps and
retreat steps (a QP solved with an out-of-reach executed row relaxed, ``solved:retreat``: the
step keeps d_min only as far as the input box allows).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

from bus.messages import TelemetryMsg
from orchestrator.metrics import DetectorSeries, detector_series
from orchestrator.results import summarize, write_json
from orchestrator.scenario import (
    TIME_EPS,
    Algorithm,
    Campaign,
    Channel,
    FaultAction,
    FaultEvent,
    Formation,
    Scenario,
    ScenarioError,
    parse_scenario,
)
from orchestrator.sim import RunRecord, run_sim

__all__ = [
    "ALGORITHMS",
    "CAMPAIGN_FILE",
    "TIMING_FILE",
    "CampaignResult",
    "Draw",
    "aggregate",
    "campaign_of",
    "campaign_report",
    "cli_campaign",
    "count_false_alarms",
    "default_jobs",
    "draw_run",
    "draw_scenario",
    "false_alarms",
    "render_campaign_table",
    "run_campaign",
    "run_draw",
    "run_draw_records",
    "run_metrics",
    "run_with_progress",
    "write_campaign",
]

CAMPAIGN_FILE = "campaign.json"
TIMING_FILE = "campaign_timing.json"
DRAW_DECIMALS = 6
"""Drawn real values are rounded to this many decimals (and kept inside their range), so that a
draw printed in ``campaign.json`` is exactly the one that was flown."""

ALGORITHMS: dict[str, Algorithm] = {
    "algorithm 1": Algorithm.NAIVE,
    "algorithm 2": Algorithm.RECONFIGURABLE,
}

_METRIC_DECIMALS = 6


def _num(x: float | None) -> float | None:
    if x is None:
        return None
    value = float(x)
    if not math.isfinite(value):
        return None
    return round(value, _METRIC_DECIMALS) + 0.0


def default_jobs() -> int:
    """Worker processes by default: one per CPU."""
    return os.cpu_count() or 1


def campaign_of(scenario: Scenario, source: str = "<scenario>") -> Campaign:
    """The scenario's ``[campaign]`` table; :class:`ScenarioError` when it has none."""
    if scenario.campaign is None:
        raise ScenarioError(
            source, "campaign", "missing: `fleet campaign` needs a [campaign] table of ranges"
        )
    return scenario.campaign


# ---- draws ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Draw:
    """The conditions of one campaign run (units as in the scenario file).

    ``faults`` lists ``(vehicle, at)`` fast-channel failures sorted by vehicle id; ``seed`` is the
    run's scenario seed (channel loss and jitter streams). Values whose range is not set in the
    ``[campaign]`` table hold the scenario's own value (``delay_steps``, the losses) or ``None``
    (the formation command).
    """

    index: int
    seed: int
    faults: tuple[tuple[int, float], ...]
    delay_steps: int
    fast_loss: float
    slow_loss: float
    formation_scale: float | None
    formation_rotation: float | None  # degrees, counter-clockwise
    command_time: float | None  # s

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "seed": self.seed,
            "faults": [{"vehicle": v, "at": at} for v, at in self.faults],
            "delay_steps": self.delay_steps,
            "fast_loss": self.fast_loss,
            "slow_loss": self.slow_loss,
            "formation_scale": self.formation_scale,
            "formation_rotation_deg": self.formation_rotation,
            "command_time": self.command_time,
        }


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    low, high = bounds
    value = round(float(rng.uniform(low, high)), DRAW_DECIMALS)
    return min(max(value, low), high)


def _integer(rng: np.random.Generator, bounds: tuple[int, int]) -> int:
    return int(rng.integers(bounds[0], bounds[1], endpoint=True))


def draw_run(scenario: Scenario, seed: int, index: int) -> Draw:
    """The conditions of run ``index`` of the campaign with ``seed``: a pure function of
    ``(scenario's [campaign] ranges, seed, index)``. Every quantity is drawn in a fixed order
    whether or not its range is set, so one range never shifts the draws of another."""
    if seed < 0 or index < 0:
        raise ValueError(f"seed and index must be >= 0 (got {seed}, {index})")
    c = campaign_of(scenario)
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    run_seed = int(rng.integers(0, 2**31 - 1))
    count = _integer(rng, c.faulty_count)
    chosen = sorted(int(c.faulty[n]) for n in rng.permutation(len(c.faulty))[:count])
    times = [_uniform(rng, c.fault_time) for _ in chosen]
    delay = _integer(rng, c.delay_steps or (1, 1))
    fast_loss = _uniform(rng, c.fast_loss or (0.0, 0.0))
    slow_loss = _uniform(rng, c.slow_loss or (0.0, 0.0))
    scale = _uniform(rng, c.formation_scale or (1.0, 1.0))
    rotation = _uniform(rng, c.formation_rotation or (0.0, 0.0))
    command = _uniform(rng, c.command_time or (1.0, 1.0))
    manoeuvre = c.command_time is not None
    return Draw(
        index=index,
        seed=run_seed,
        faults=tuple(zip(chosen, times, strict=True)),
        delay_steps=delay if c.delay_steps is not None else scenario.slow_delay_steps,
        fast_loss=fast_loss if c.fast_loss is not None else scenario.channels.fast_loss,
        slow_loss=slow_loss if c.slow_loss is not None else scenario.channels.slow_loss,
        formation_scale=(scale if c.formation_scale is not None else 1.0) if manoeuvre else None,
        formation_rotation=(
            (rotation if c.formation_rotation is not None else 0.0) if manoeuvre else None
        ),
        command_time=command if manoeuvre else None,
    )


def _commanded(first: Formation, at: float, scale: float, rotation_deg: float) -> Formation:
    """``first`` scaled by ``scale`` and rotated by ``rotation_deg`` about its slots' centroid."""
    cx = sum(p[0] for _, p in first.slots) / len(first.slots)
    cy = sum(p[1] for _, p in first.slots) / len(first.slots)
    angle = math.radians(rotation_deg)
    cos, sin = math.cos(angle), math.sin(angle)
    slots = []
    for vid, (x, y) in first.slots:
        dx, dy = (x - cx) * scale, (y - cy) * scale
        slots.append((vid, (cx + cos * dx - sin * dy, cy + sin * dx + cos * dy)))
    return Formation(at=at, slots=tuple(slots))


def draw_scenario(scenario: Scenario, draw: Draw) -> Scenario:
    """The scenario one run flies: ``scenario`` with the draw's fault script, channels and
    formation command (and no ``[campaign]`` table), validated like a scenario file.

    The slow channel's latency for a delay of ``d`` steps is ``(d - 0.5) * dt``, which the
    scenario's rule ``ceil(latency / dt)`` turns into exactly ``d`` steps without depending on
    float rounding (the paper's 5 steps are 0.45 s at dt = 0.1 s, as in paper_triangle.toml).
    """
    c = campaign_of(scenario)
    channels = scenario.channels
    if c.delay_steps is not None:
        channels = replace(channels, slow_latency=(draw.delay_steps - 0.5) * scenario.timing.dt)
    channels = replace(channels, fast_loss=draw.fast_loss, slow_loss=draw.slow_loss)
    formations = scenario.formations
    if draw.command_time is not None:
        first = formations[0]
        formations = (
            first,
            _commanded(
                first,
                draw.command_time,
                draw.formation_scale or 1.0,
                draw.formation_rotation or 0.0,
            ),
        )
    faults = tuple(
        sorted(
            (
                FaultEvent(at=at, vehicle=vid, channel=Channel.FAST, action=FaultAction.FAIL)
                for vid, at in draw.faults
            ),
            key=lambda e: e.at,
        )
    )
    variant = replace(
        scenario,
        seed=draw.seed,
        channels=channels,
        formations=formations,
        faults=faults,
        campaign=None,
    )
    return parse_scenario(variant.to_dict(), f"<campaign run {draw.index}>")


# ---- per-run metrics --------------------------------------------------------------------------


def false_alarms(scenario: Scenario, telemetry: Iterable[TelemetryMsg]) -> int:
    """False fault alarms of a run's telemetry (see :func:`count_false_alarms`)."""
    return count_false_alarms(scenario, detector_series(telemetry))


def count_false_alarms(scenario: Scenario, series: DetectorSeries) -> int:
    """False fault alarms of a run: per vehicle, the number of times it enters a state with an
    alarm that no scripted fault explains.

    An alarm is a vehicle declaring its own fast channel failed, or a neighbour ``s`` in its
    ``V_F``. At time ``t`` an own alarm of ``v`` is explained when ``v``'s fast channel has failed
    by ``t`` (a scripted ``fail``, not restored); an alarm about ``s`` when ``s``'s or ``v``'s has.
    A vehicle that raises several unexplained alarms at once, or keeps one, counts once until it
    is free of unexplained alarms again. (Lost-neighbour flags are not counted.)
    """
    down: dict[int, list[tuple[float, bool]]] = {}
    for ev in scenario.faults:
        if ev.channel is Channel.FAST and ev.action in (FaultAction.FAIL, FaultAction.RESTORE):
            down.setdefault(ev.vehicle, []).append((ev.at, ev.action is FaultAction.FAIL))

    def failed(vid: int, t: float) -> bool:
        state = False
        for at, is_fail in down.get(vid, ()):
            if at <= t + TIME_EPS:
                state = is_fail
        return state

    count = 0
    for vid, rows in sorted(series.items()):
        alarmed = False
        for t, vf, own in rows:
            if own:
                bad = not failed(vid, t)
            else:
                bad = any(not failed(s, t) and not failed(vid, t) for s in vf)
            if bad and not alarmed:
                count += 1
            alarmed = bad
    return count


def run_metrics(record: RunRecord) -> dict[str, Any]:
    """The campaign's figures of one simulated run (see the module docstring)."""
    summary = summarize(record)
    d_min = record.scenario.safety.d_min
    latencies = [d["latency_s"] for d in summary["detections"] if d["latency_s"] is not None]
    min_distance = summary["min_distance"]
    return {
        "min_distance": min_distance,
        "collision_free": summary["steps_below_d_min"] == 0
        and min_distance is not None
        and min_distance >= d_min,
        "steps_below_d_min": summary["steps_below_d_min"],
        "formation_error_rms": summary["formation_error_rms"],
        "detection_latency_max": _num(max(latencies)) if latencies else None,
        "detections_missed": sum(1 for d in summary["detections"] if d["latency_s"] is None),
        "false_alarms": false_alarms(record.scenario, record.telemetry),
        "qp_failures": summary["qp_failures"],
        "fallback_steps": summary["fallback_steps"],
        "retreat_steps": sum(1 for t in record.telemetry if t.qp_status.endswith(":retreat")),
    }


def run_draw_records(scenario: Scenario, draw: Draw) -> dict[str, RunRecord]:
    """Fly ``draw`` with both algorithms (labels of :data:`ALGORITHMS`)."""
    variant = draw_scenario(scenario, draw)
    return {label: run_sim(variant.with_algorithm(alg)) for label, alg in ALGORITHMS.items()}


def run_draw(scenario: Scenario, draw: Draw) -> dict[str, Any]:
    """One campaign run: the draw and both algorithms' figures. A run that raises is recorded
    with ``error`` (and counts as not collision-free) instead of stopping the campaign."""
    out: dict[str, Any] = {"index": draw.index, "draw": draw.to_dict()}
    variant = draw_scenario(scenario, draw)
    for label, alg in ALGORITHMS.items():
        try:
            out[label] = run_metrics(run_sim(variant.with_algorithm(alg)))
        except Exception as exc:  # a crash is a finding, not a reason to lose the campaign
            out[label] = {"collision_free": False, "error": f"{type(exc).__name__}: {exc}"}
    return out


# ---- running ----------------------------------------------------------------------------------

_WORKER: tuple[Scenario, int] | None = None


def _init_worker(scenario_dict: dict[str, Any], source: str, seed: int) -> None:
    global _WORKER
    _WORKER = (parse_scenario(scenario_dict, source), seed)


def _work(index: int) -> tuple[dict[str, Any], float]:
    if _WORKER is None:
        raise RuntimeError("campaign worker was not initialised")
    scenario, seed = _WORKER
    t0 = time.perf_counter()
    result = run_draw(scenario, draw_run(scenario, seed, index))
    return result, time.perf_counter() - t0


@dataclass(frozen=True, slots=True)
class CampaignResult:
    runs: list[dict[str, Any]]  # sorted by index
    wall_s: float
    run_wall_s: list[float]  # per run (both algorithms), by index
    jobs: int


def run_campaign(
    scenario: Scenario,
    runs: int,
    seed: int,
    jobs: int | None = None,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> CampaignResult:
    """Run draws ``0 .. runs-1`` on ``jobs`` spawn-started worker processes (``jobs = 1``: in
    this process). ``on_result`` is called in completion order; the result is sorted."""
    campaign_of(scenario)
    if runs < 1:
        raise ValueError(f"runs must be >= 1 (got {runs})")
    jobs = max(1, min(jobs if jobs is not None else default_jobs(), runs))
    t0 = time.perf_counter()
    results: dict[int, dict[str, Any]] = {}
    walls: dict[int, float] = {}

    def collect(result: dict[str, Any], wall: float) -> None:
        results[result["index"]] = result
        walls[result["index"]] = wall
        if on_result is not None:
            on_result(result)

    if jobs == 1:
        for index in range(runs):
            start = time.perf_counter()
            collect(
                run_draw(scenario, draw_run(scenario, seed, index)), time.perf_counter() - start
            )
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(scenario.to_dict(), scenario.name, seed),
        ) as pool:
            pending: set[Future[tuple[dict[str, Any], float]]] = {
                pool.submit(_work, index) for index in range(runs)
            }
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for future in done:
                        collect(*future.result())
            except BaseException:
                for future in pending:
                    future.cancel()
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    order = sorted(results)
    return CampaignResult(
        runs=[results[i] for i in order],
        wall_s=time.perf_counter() - t0,
        run_wall_s=[walls[i] for i in order],
        jobs=jobs,
    )


# ---- aggregation and report -------------------------------------------------------------------


def _mean(values: Sequence[float]) -> float | None:
    return _num(sum(values) / len(values)) if values else None


def _group(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"runs": len(runs)}
    for label in ALGORITHMS:
        rows = [r[label] for r in runs]
        ok = [row for row in rows if "error" not in row]
        free = sum(1 for row in rows if row["collision_free"])
        latencies = [row["detection_latency_max"] for row in ok if row["detection_latency_max"]]
        distances = [row["min_distance"] for row in ok if row["min_distance"] is not None]
        out[label] = {
            "collision_free": free,
            "collision_free_rate": _num(free / len(rows)) if rows else None,
            "errors": len(rows) - len(ok),
            "min_distance_min": _num(min(distances)) if distances else None,
            "min_distance_mean": _mean(distances),
            "formation_error_rms_mean": _mean([row["formation_error_rms"] for row in ok]),
            "detection_latency_mean": _mean(latencies),
            "detection_latency_max": _num(max(latencies)) if latencies else None,
            "detections_missed": sum(row["detections_missed"] for row in ok),
            "false_alarms": sum(row["false_alarms"] for row in ok),
            "runs_with_false_alarms": sum(1 for row in ok if row["false_alarms"] > 0),
            "qp_failures": sum(row["qp_failures"] for row in ok),
            "fallback_steps": sum(row["fallback_steps"] for row in ok),
            "retreat_steps": sum(row.get("retreat_steps", 0) for row in ok),
        }
    return out


def aggregate(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per slow-channel delay (steps) and over all runs: collision-free counts and rates, mean
    formation error, detection latency, false alarms and fallbacks per algorithm."""
    delays = sorted({int(r["draw"]["delay_steps"]) for r in runs})
    by_delay = []
    for d in delays:
        group = _group([r for r in runs if r["draw"]["delay_steps"] == d])
        by_delay.append({"delay_steps": d, **group})
    return {"by_delay": by_delay, "all": _group(runs)}


def campaign_report(
    scenario: Scenario, seed: int, runs: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """The content of ``campaign.json`` (deterministic: no wall-clock figure)."""
    c = campaign_of(scenario)
    failing = {
        label: [r["index"] for r in runs if not r[label]["collision_free"]] for label in ALGORITHMS
    }
    return {
        "scenario": scenario.name,
        "seed": seed,
        "run_count": len(runs),
        "d_min": _num(scenario.safety.d_min),
        "dt": _num(scenario.timing.dt),
        "campaign": c.to_dict(),
        "algorithms": {label: alg.value for label, alg in ALGORITHMS.items()},
        "summary": aggregate(runs),
        "not_collision_free": failing,
        "runs": list(runs),
    }


def write_campaign(out_dir: Path, report: Mapping[str, Any], result: CampaignResult) -> None:
    """Write ``campaign.json`` and ``campaign_timing.json`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / CAMPAIGN_FILE, report)
    walls = np.asarray(result.run_wall_s, dtype=np.float64)
    write_json(
        out_dir / TIMING_FILE,
        {
            "note": "wall clock, not reproducible",
            "jobs": result.jobs,
            "runs": len(result.runs),
            "wall_s": round(result.wall_s, 3),
            "runs_per_s": round(len(result.runs) / result.wall_s, 3) if result.wall_s else None,
            "run_wall_s": {
                "p50": round(float(np.percentile(walls, 50)), 3),
                "p99": round(float(np.percentile(walls, 99)), 3),
                "max": round(float(walls.max()), 3),
                "sum": round(float(walls.sum()), 3),
            },
        },
    )


def _rate(group: Mapping[str, Any], runs: int) -> Text:
    free = group["collision_free"]
    rate = 100.0 * free / runs if runs else 0.0
    style = "green" if free == runs else "red"
    return Text(f"{rate:5.1f} % ({free}/{runs})", style=style)


def _m(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def _s(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def render_campaign_table(report: Mapping[str, Any]) -> Table:
    """The RMADER-style table: per delay, collision-free rate and mean formation error of both
    algorithms, plus detection latency and false alarms."""
    summary = report["summary"]
    table = Table(
        title=(
            f"{report['scenario']}: {report['run_count']} runs, seed {report['seed']},"
            f" d_min = {report['d_min']:g} m"
        ),
        caption=(
            "collision-free: no pair below d_min over the whole run; form err: mean over runs of"
            " the RMS formation error (m); min dist: worst run (m); detection: mean / max over"
            " runs of each run's slowest detection (s); false alarms: total (runs with any),"
            " Alg. 1 / Alg. 2; fallback: steps on the shifted previous plan, Alg. 1 / Alg. 2"
        ),
    )
    table.add_column("delay\n[steps]", justify="right")
    table.add_column("runs", justify="right")
    table.add_column("Alg. 1\ncollision-free", justify="right", no_wrap=True)
    table.add_column("Alg. 1\nform err", justify="right")
    table.add_column("Alg. 1\nmin dist", justify="right")
    table.add_column("Alg. 2\ncollision-free", justify="right", no_wrap=True)
    table.add_column("Alg. 2\nform err", justify="right")
    table.add_column("Alg. 2\nmin dist", justify="right")
    table.add_column("detection\nmean / max", justify="right", no_wrap=True)
    table.add_column("false alarms\nA1 / A2", justify="right", no_wrap=True)
    table.add_column("fallback\nA1 / A2", justify="right", no_wrap=True)

    def row(label: str, group: Mapping[str, Any], end_section: bool = False) -> None:
        a1, a2 = group["algorithm 1"], group["algorithm 2"]
        n = group["runs"]
        table.add_row(
            label,
            str(n),
            _rate(a1, n),
            _m(a1["formation_error_rms_mean"]),
            _m(a1["min_distance_min"]),
            _rate(a2, n),
            _m(a2["formation_error_rms_mean"]),
            _m(a2["min_distance_min"]),
            f"{_s(a2['detection_latency_mean'])} / {_s(a2['detection_latency_max'])}"
            + (f" ({a2['detections_missed']} missed)" if a2["detections_missed"] else ""),
            f"{a1['false_alarms']} ({a1['runs_with_false_alarms']}) /"
            f" {a2['false_alarms']} ({a2['runs_with_false_alarms']})",
            f"{a1['fallback_steps']} / {a2['fallback_steps']}",
            end_section=end_section,
        )

    groups = summary["by_delay"]
    for n, group in enumerate(groups):
        row(str(group["delay_steps"]), group, end_section=n == len(groups) - 1)
    row("all", summary["all"])
    return table


def run_with_progress(
    scenario: Scenario, runs: int, seed: int, jobs: int | None, console: Console
) -> CampaignResult:
    """:func:`run_campaign` with a rich progress bar (counting the runs where each algorithm
    was not collision-free so far)."""
    unsafe = dict.fromkeys(ALGORITHMS, 0)

    def status() -> str:
        return f"not collision-free: Alg. 1 {unsafe['algorithm 1']}, Alg. 2 {unsafe['algorithm 2']}"

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
    ) as progress:
        task = progress.add_task(scenario.name, total=runs, status=status())

        def on_result(result: dict[str, Any]) -> None:
            for label in ALGORITHMS:
                if not result[label]["collision_free"]:
                    unsafe[label] += 1
            progress.update(task, advance=1, status=status())

        return run_campaign(scenario, runs, seed, jobs, on_result)


# ---- command line -----------------------------------------------------------------------------


def _replay(scenario: Scenario, seed: int, index: int, out: Path, console: Console) -> None:
    from orchestrator.compare import compare_records, render_compare_table

    draw = draw_run(scenario, seed, index)
    records = run_draw_records(scenario, draw)
    run_dir = out / f"run-{index}"
    result = compare_records(records, run_dir)
    write_json(run_dir / "draw.json", draw.to_dict())
    write_json(run_dir / "scenario.json", draw_scenario(scenario, draw).to_dict())
    console.print(f"draw {index}: {draw.to_dict()}")
    console.print(render_compare_table(result))
    console.print(f"results: {run_dir}")


def cli_campaign(args: Any, console: Console) -> int:
    """``fleet campaign`` (arguments from :mod:`orchestrator.cli`); returns the exit code."""
    from orchestrator.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    campaign_of(scenario, str(args.scenario))
    seed = scenario.seed if args.seed is None else args.seed
    out = args.out if args.out is not None else Path("runs") / "campaign" / scenario.name
    if not console.is_terminal:
        console = Console(highlight=False, width=max(console.width, 160), file=console.file)
    if args.index is not None:
        if args.index < 0:
            console.print("error: --index must be >= 0")
            return 2
        _replay(scenario, seed, args.index, out, console)
        return 0
    jobs = args.jobs if args.jobs is not None else default_jobs()
    console.print(
        f"campaign {scenario.name}: {args.runs} runs x 2 algorithms, seed {seed},"
        f" {min(jobs, args.runs)} worker process(es)"
    )
    result = run_with_progress(scenario, args.runs, seed, jobs, console)
    report = campaign_report(scenario, seed, result.runs)
    write_campaign(out, report, result)
    console.print(render_campaign_table(report))
    for label, indices in report["not_collision_free"].items():
        if indices:
            shown = ", ".join(map(str, indices[:20])) + (" ..." if len(indices) > 20 else "")
            console.print(f"{label}: not collision-free in runs {shown}")
    console.print(
        f"wall time {result.wall_s:.1f} s on {result.jobs} worker(s)"
        f" ({len(result.runs) / result.wall_s:.2f} runs/s); replay a run with --index I"
    )
    console.print(f"results: {out / CAMPAIGN_FILE}")
    return 0
