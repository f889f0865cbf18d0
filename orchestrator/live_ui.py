"""The terminal side of ``fleet live``: the rich dashboard, the keys, the headless line.

Thin: the picture is :func:`orchestrator.dashboard.render` (pure), the key meaning is
:class:`orchestrator.keyboard.KeyMapper` (pure); this module only wires them to a terminal.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.live import Live

from bus.messages import Channel
from orchestrator.dashboard import render, render_progress_line
from orchestrator.keyboard import KeyMapper, KeyReader
from orchestrator.live import LiveOptions, LiveRun, install_signal_handlers
from orchestrator.results import write_run
from orchestrator.scenario import Scenario

REFRESH_HZ = 4.0


def run_live(
    scenario: Scenario, opts: LiveOptions, out: Path, *, faults: bool, console: Console
) -> tuple[LiveRun, dict[str, Any]]:
    """Run the fleet live with the dashboard (or the headless line) and write the results."""
    interactive = not opts.headless and sys.stdin.isatty() and console.is_terminal
    mapper = KeyMapper(scenario.vehicle_ids)
    last_draw = [0.0]
    live: Live | None = None
    reader: KeyReader | None = None

    def on_tick(run: LiveRun) -> None:
        if reader is not None:
            for ch in reader.get_nowait():
                action = mapper.feed(ch)
                if action is None:
                    continue
                if action.kind == "quit":
                    run.request_stop("quit key")
                elif action.vehicle is not None and action.kind == "toggle_fast":
                    run.toggle_channel(action.vehicle, Channel.FAST)
                elif action.vehicle is not None and action.kind == "toggle_slow":
                    run.toggle_channel(action.vehicle, Channel.SLOW)
                elif action.vehicle is not None and action.kind == "kill_restart":
                    run.kill_or_restart(action.vehicle)
        now = time.monotonic()
        if now - last_draw[0] < (1.0 / REFRESH_HZ if live is not None else 1.0):
            return
        last_draw[0] = now
        if live is not None:
            live.update(render(run.state, scenario, width=console.width))
        else:
            print(render_progress_line(run.state, scenario), flush=True)

    run = LiveRun(scenario, opts, fault_script=faults, on_tick=on_tick)
    restore = install_signal_handlers(run)
    try:
        if interactive:
            with (
                KeyReader() as reader_ctx,
                Live(
                    render(run.state, scenario, width=console.width),
                    console=console,
                    refresh_per_second=REFRESH_HZ,
                    screen=False,
                    transient=False,
                ) as live_ctx,
            ):
                reader, live = reader_ctx, live_ctx
                record = run.run()
        else:
            record = run.run()
    finally:
        restore()
    summary = write_run(record, out)
    summary["process_exits"] = run.exits
    summary["stop_reason"] = run.stop_reason or "end of scenario"
    summary["telemetry_rejected"] = run.rejected_telemetry
    return run, summary
