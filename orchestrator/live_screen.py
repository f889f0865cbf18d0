"""The interactive terminal of ``fleet live``: the dashboard redrawn to the terminal's current
size, the keys acted on, and the end of the run shown until ``q``.

The dashboard is :func:`orchestrator.dashboard.render` (pure) in a ``rich`` ``Live`` that only
the main thread refreshes (:data:`REFRESH_HZ`, and at once after a key), so the state is never
read while it changes; each refresh asks the console for its size, which follows a resize.
Until step 0 the dashboard lists the commands of the vehicles started by hand that the fleet
waits for (:mod:`orchestrator.dashboard_waiting`). Keys
(:class:`orchestrator.keyboard.KeyMapper`): a fleet key before step 0 or after the
scenario's duration is refused with an event line; ``q`` stops the run, or, once the duration
is over, only skips the wait at the end. The wait at the end: the final dashboard with a
banner until ``q`` (or Ctrl-C, SIGTERM, the terminal closing). ``docs/orchestrator.md``,
"The dashboard".
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from types import TracebackType
from typing import TYPE_CHECKING

from rich.console import Console, RenderableType
from rich.live import Live

from agents.scenario import Scenario
from bus.messages import Channel
from orchestrator.dashboard import render
from orchestrator.dashboard_waiting import Waiting
from orchestrator.fleet_state import FleetState
from orchestrator.keyboard import Action, KeyMapper, KeyReader, refusal

if TYPE_CHECKING:
    from orchestrator.live import LiveRun

__all__ = ["REFRESH_HZ", "LiveScreen"]

REFRESH_HZ = 4.0  # redraws per second
END_POLL_S = 0.05  # s between two looks at the keys while the end of the run is shown


class LiveScreen:
    """The dashboard of one run in a terminal: ``with LiveScreen(...) as screen:`` puts the
    terminal in cbreak mode and shows the dashboard; ``tick(run)`` in the run's loop;
    ``wait_for_quit(run, banner)`` at the end. The terminal is always restored on exit."""

    def __init__(self, scenario: Scenario, state: FleetState, console: Console) -> None:
        self.scenario = scenario
        self.state = state
        self.console = console
        self.mapper = KeyMapper(scenario.vehicle_ids)
        self.leave_at_end = False  # q pressed once the scenario's duration was over
        self._reader = KeyReader()
        self._live: Live | None = None
        self._last_draw = 0.0  # monotonic s
        self._banner: str | None = None
        self._waiting: Waiting | None = None  # the vehicles started by hand, until step 0

    def __enter__(self) -> LiveScreen:
        self._reader.__enter__()
        try:
            self._live = Live(
                console=self.console,
                auto_refresh=False,
                screen=False,
                transient=False,
                get_renderable=self._frame,
            )
            self._live.start(refresh=True)
        except BaseException:
            self._reader.close()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if self._live is not None:
                self._live.stop()
        finally:
            self._reader.close()

    def _frame(self) -> RenderableType:
        width, height = self.console.size
        return render(
            self.state,
            self.scenario,
            width=width,
            height=height,
            keys=self.mapper,
            finished=self._banner,
            waiting=self._waiting,
        )

    def _refresh(self, *, now: bool = False) -> None:
        """Redraw, at most :data:`REFRESH_HZ` times a second unless ``now``."""
        t = time.monotonic()
        if self._live is not None and (now or t - self._last_draw >= 1.0 / REFRESH_HZ):
            self._last_draw = t
            self._live.refresh()

    def tick(self, run: LiveRun) -> None:
        """Act on the keys typed since the last tick, then redraw when it is time."""
        self._waiting = run.external.waiting() if run.epoch is None else None
        typed = self._reader.get_nowait()
        self.typed(run, typed)
        self._refresh(now=bool(typed))

    def typed(self, run: LiveRun, chars: Iterable[str]) -> None:
        """Act on the characters ``chars`` typed during the run (see the module docstring)."""
        for ch in chars:
            action = self.mapper.feed(ch)
            if action is not None:
                self._act(run, action)

    def _act(self, run: LiveRun, action: Action) -> None:
        t = run.now()
        duration = run.scenario.timing.duration
        if action.kind == "quit":
            if t >= duration:
                self.leave_at_end = True  # the run ends by itself: it stays complete
            else:
                run.request_stop("quit key")
            return
        why = refusal(t, duration)
        if why is not None:
            self.state.log(t, "refused", f"key {action.keys} refused: {why}")
            return
        assert action.vehicle is not None  # every key but q names a vehicle
        if action.kind == "toggle_fast":
            run.toggle_channel(action.vehicle, Channel.FAST)
        elif action.kind == "toggle_slow":
            run.toggle_channel(action.vehicle, Channel.SLOW)
        else:
            run.kill_or_restart(action.vehicle)

    def wait_for_quit(self, run: LiveRun, banner: str) -> None:
        """Show the final dashboard under ``banner`` until ``q``, a signal (the run's handlers
        mark it stopped) or the terminal closing; other keys are refused. Returns at once when
        ``q`` was pressed after the scenario's duration."""
        if self.leave_at_end:
            return
        self._banner = banner
        self._refresh(now=True)
        while not (run.stop_requested or self._reader.ended):
            typed = self._reader.get_nowait()
            for ch in typed:
                action = self.mapper.feed(ch)
                if action is None:
                    continue
                if action.kind == "quit":
                    return
                why = "the run has ended"
                self.state.log(run.now(), "refused", f"key {action.keys} refused: {why}")
            self._refresh(now=bool(typed))
            time.sleep(END_POLL_S)
