"""The terminal side of ``fleet live``: the rich dashboard, the keys, the headless line.

Thin: the interactive terminal is :class:`orchestrator.live_screen.LiveScreen` (the picture is
:func:`orchestrator.dashboard.render`, pure; the key meaning
:class:`orchestrator.keyboard.KeyMapper`, pure); headless runs print a progress line. This
module wires them to the run and adds the live-only sections of the summary (listed in
``docs/orchestrator.md``, "Result files").
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from pathlib import Path
from typing import Any

from rich.console import Console

from agents.scenario import Scenario
from orchestrator.dashboard import render_progress_line
from orchestrator.fleet_state import Event
from orchestrator.live import LiveRun, install_signal_handlers
from orchestrator.live_context import LiveOptions
from orchestrator.live_external import EXTERNAL_FILE
from orchestrator.live_screen import LiveScreen
from orchestrator.results import SUMMARY_FILE, TIMING_FILE, write_json, write_run
from orchestrator.run_record import RunRecord

PROGRESS_S = 1.0  # s between two headless progress lines


def run_live(
    scenario: Scenario,
    opts: LiveOptions,
    out: Path,
    *,
    faults: bool,
    console: Console,
) -> tuple[LiveRun, dict[str, Any]]:
    """Run the fleet live with the dashboard (or the headless line) and write the results.
    With the dashboard, a run that flew to its end stays on screen with a banner until ``q``
    (not with ``opts.exit_at_end``); the summary is on disk by then. After the dashboard, the
    commands of the vehicles started by hand that never joined are printed again."""
    interactive = not opts.headless and sys.stdin.isatty() and console.is_terminal
    last_line = [0.0]
    printed: list[Event | None] = [None]  # the newest event line printed (headless)
    screen: LiveScreen | None = None

    def on_tick(run: LiveRun) -> None:
        if screen is not None:
            screen.tick(run)
            return
        if run.epoch is None:  # the start-up: the first line comes with the flight
            return
        _print_new_events(run, printed)
        now = time.monotonic()
        if now - last_line[0] >= PROGRESS_S:
            last_line[0] = now
            print(render_progress_line(run.state, scenario), flush=True)

    run = LiveRun(scenario, opts, out=out, fault_script=faults, on_tick=on_tick)
    _placeholder(run, out)
    summary: dict[str, Any] | None = None  # computed before the wait at the end, if any
    restore = install_signal_handlers(run)
    try:
        if interactive:
            try:
                with LiveScreen(scenario, run.state, console) as screen_ctx:
                    screen = screen_ctx
                    record = run.run()
                    if not opts.exit_at_end and not run.stop_requested:  # flew to its end
                        summary = _summary(run, out, record)
                        write_json(out / SUMMARY_FILE, summary)  # on disk while it is shown
                        screen.wait_for_quit(run, _banner(summary, out))
            finally:
                run.external.print_missing()  # the dashboard has covered the first print
        else:
            record = run.run()
    except Exception:
        with contextlib.suppress(Exception):  # never hide the failure itself
            write_json(out / SUMMARY_FILE, _summary(run, out))  # marked incomplete
        raise
    finally:
        restore()
    return run, summary if summary is not None else _summary(run, out, record)


def _banner(summary: dict[str, Any], out: Path) -> str:
    """The line over the final dashboard: how the run ended, its verdict, where the results
    are (the legend under it says how to leave)."""
    low = summary.get("min_distance")
    verdict = summary.get("verdict") or "no verdict"
    low_text = "" if low is None or not math.isfinite(low) else f", min distance {low:.2f} m"
    return f"run finished ({summary['stop_reason']}): {verdict}{low_text}; results in {out}"


def _placeholder(run: LiveRun, out: Path) -> None:
    """An incomplete summary for the time of the run; no stale timing, plot or commands."""
    for name in (TIMING_FILE, EXTERNAL_FILE, "distances.png", "paths.png"):
        (out / name).unlink(missing_ok=True)
    write_json(
        out / SUMMARY_FILE,
        {
            "mode": "live",
            "scenario": run.scenario.name,
            "complete": False,
            "stop_reason": "running",
            "note": "the run has not ended: this file is replaced when it does",
        },
    )


def _summary(run: LiveRun, out: Path, record: RunRecord | None = None) -> dict[str, Any]:
    """The live run's summary (written by write_run with the live-only sections added)."""
    if record is None:
        record = run.result()
    summary = write_run(record, out, telemetry=False)
    summary["process_exits"] = run.exits
    summary["process_ends"] = sorted(run.ends, key=lambda e: (str(e["vehicle"]), str(e["t"])))
    summary["events"] = run.events
    summary["vehicles"] = _vehicles(run)
    if run.process_faults:
        summary["process_faults"] = [ev.to_dict() for ev in run.process_faults]
    summary["stop_reason"] = run.stop_reason or "end of scenario"
    if run.failure:
        summary["failure"] = run.failure
    summary["complete"] = run.complete
    min_distance = summary["min_distance"]
    safe = min_distance is not None and min_distance >= summary["d_min"]
    summary["verdict"] = None if min_distance is None else ("safe" if safe else "violated")
    if run.interrupted:
        summary["stop_reason"] = "interrupted"
        summary["interrupted_by"] = run.stop_reason
        summary["verdict"] = None
    elif run.signalled:  # stopped by a signal in flight: the verdict covers the steps flown
        summary["interrupted"] = {
            "by": run.stop_reason,
            "steps_flown": int(record.times.size),
            "of_steps": run.scenario.steps,
        }
    summary["secure"] = run.opts.secure
    summary["tls"] = run.opts.tls is not None
    summary["external_vehicles"] = list(run.opts.external)
    summary["telemetry_rows"] = len(record.telemetry)
    summary["intake"] = run.intake
    summary["telemetry_rejected"] = run.intake["rejected"] + run.foreign
    if run.recording is not None:
        summary["recording"] = run.recording.stats()
    return summary


_PRINTED_KINDS = ("process", "inject")


def _print_new_events(run: LiveRun, printed: list[Event | None]) -> None:
    """Print the process and injection events logged since the last call (headless)."""
    fresh: list[Event] = []
    for ev in reversed(run.state.events):
        if ev is printed[0]:
            break
        fresh.append(ev)
    if not fresh:
        return
    printed[0] = fresh[0]
    for ev in reversed(fresh):
        if ev.kind in _PRINTED_KINDS:
            print(f"event: {ev.format()}", flush=True)


def _vehicles(run: LiveRun) -> dict[str, dict[str, Any]]:
    """Per vehicle: the boots seen in order, its last step and its last row's counters."""
    out: dict[str, dict[str, Any]] = {}
    for vid in run.scenario.vehicle_ids:
        boots: list[int] = []
        last = None
        for m in run.telemetry:
            if m.sender != vid:
                continue
            if m.boot not in boots:
                boots.append(m.boot)
            if last is None or m.step >= last.step:
                last = m
        out[str(vid)] = {
            "boots": boots,
            "last_step": None if last is None else last.step,
            "counters": {} if last is None else dict(sorted(last.counters.items())),
        }
    return out
