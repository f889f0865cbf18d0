"""``fleet replay RUN_DIR [--speed X]``: a recorded run played in the live dashboard
(:func:`orchestrator.dashboard.render`, the same pure function), redrawn to the terminal's
size, with keys: space pauses or resumes, ``,`` / ``.`` (or ``h`` / ``l``) seek one second back
or forward, ``0`` goes back to the start, ``q`` quits. At the end the last frame stays until
``q``. Off a terminal the final frame is printed once.
"""

from __future__ import annotations

import time
from pathlib import Path

from rich.console import Console, RenderableType
from rich.live import Live

from orchestrator.cli_output import EXIT_INTERRUPTED
from orchestrator.dashboard import render
from orchestrator.fleet_state import FleetState
from orchestrator.keyboard import KeyReader
from orchestrator.replay import Replay

__all__ = ["SEEK_S", "ReplayClock", "run_replay"]

SEEK_S = 1.0  # s of run time per seek key
FRAME_S = 0.1  # wall s between two frames
BACK, FORWARD = frozenset(",h"), frozenset(".l")


class ReplayClock:
    """Run time (s) of a replay: it advances by ``speed`` run s per wall s unless paused,
    within ``[0, duration]``; keys move it. Time is injected (``wall`` s)."""

    def __init__(self, duration: float, speed: float, wall: float) -> None:
        self.duration, self.speed = duration, speed
        self.t, self.paused, self._wall = 0.0, False, wall

    def tick(self, wall: float) -> float:
        """The run time at wall time ``wall``."""
        if not self.paused:
            self.t = min(self.t + (wall - self._wall) * self.speed, self.duration)
        self._wall = wall
        return self.t

    def key(self, ch: str) -> bool:
        """Act on one key; False for ``q``."""
        if ch == "q":
            return False
        if ch == " ":
            self.paused = not self.paused
        elif ch in BACK:
            self.t = max(self.t - SEEK_S, 0.0)
        elif ch in FORWARD:
            self.t = min(self.t + SEEK_S, self.duration)
        elif ch == "0":
            self.t = 0.0
        return True

    @property
    def ended(self) -> bool:
        return self.t >= self.duration


def _banner(folder: Path, clock: ReplayClock) -> str:
    """The replay's status line, the folder last (a narrow terminal crops only that)."""
    status = "paused" if clock.paused else ("end" if clock.ended else f"x{clock.speed:g}")
    return (
        f"replay t = {clock.t:.1f} of {clock.duration:.1f} s ({status})"
        f"  space pause  , . seek  0 start  q quit  {folder}"
    )


def run_replay(folder: Path, speed: float, console: Console) -> int:
    """Play the run in ``folder``; the exit code (0, 130 after Ctrl-C)."""
    replay = Replay.from_folder(folder)
    if not console.is_terminal:
        last = max(len(replay.steps) - 1, 0)
        console.print(render(replay.state_at(last), replay.scenario, width=console.width))
        return 0
    clock = ReplayClock(replay.duration, speed, time.monotonic())
    shown: list[tuple[int, FleetState]] = [(0, replay.state_at(0))]

    def frame() -> RenderableType:
        k = replay.step_of(clock.t)
        done, state = shown[0]
        if k < done:
            state = replay.state_at(k)
        else:
            replay.advance(state, done, k)
        shown[0] = (k, state)
        width, height = console.size
        return render(
            state, replay.scenario, width=width, height=height, finished=_banner(folder, clock)
        )

    try:
        with (
            KeyReader() as keys,
            Live(
                console=console, auto_refresh=False, get_renderable=frame, transient=False
            ) as live,
        ):
            going = True
            while going and not keys.ended:
                for ch in keys.get_nowait():
                    going = going and clock.key(ch)
                clock.tick(time.monotonic())
                live.refresh()
                if going:
                    time.sleep(FRAME_S)  # the frame rate of a terminal UI
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return 0
