"""Ctrl-C and SIGTERM during ``fleet campaign``: the campaign stops where it is.

:class:`StopOnSignal` turns the first SIGINT or SIGTERM into :class:`CampaignInterrupted`,
raised in the main thread wherever it waits (for the pool's next result, the cluster's, or
in a draw flown in this process), except while a finished draw is being logged
(:meth:`StopOnSignal.held`): then it is raised as soon as the draw is on disk, so that
``draws.jsonl`` never ends in half a line and the count of draws logged is exact. Later
signals are ignored while the campaign cleans up (the pool's workers are ended, or the Dask
client closes). The command prints one line and exits 128 + the signal's number
(``docs/orchestrator.md``, "Interrupting a campaign").
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = ["STOP_SIGNALS", "CampaignInterrupted", "StopOnSignal"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class CampaignInterrupted(BaseException):
    """A signal stopped the campaign. A :class:`BaseException`, as KeyboardInterrupt is, so
    that no ``except Exception`` (a draw's case that raises is recorded as its error) takes it
    for a finding."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(self.name)

    @property
    def name(self) -> str:
        """The signal's name, ``SIGINT``."""
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """128 + the signal's number: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


class StopOnSignal:
    """While entered (in the main thread), SIGINT and SIGTERM raise
    :class:`CampaignInterrupted` once; the old handlers are restored on exit."""

    def __init__(self) -> None:
        self.signum: int | None = None  # the first signal received
        self._holding = 0
        self._deferred = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopOnSignal:
        for s in STOP_SIGNALS:
            self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._old.items():
            signal.signal(s, handler)
        self._old.clear()

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is not None:
            return  # already stopping
        self.signum = signum
        if self._holding:
            self._deferred = True
        else:
            raise CampaignInterrupted(signum)

    @contextmanager
    def held(self) -> Iterator[None]:
        """A section a signal does not cut: a signal received in it is raised at its end."""
        self._holding += 1
        try:
            yield
        finally:
            self._holding -= 1
        if self._deferred and not self._holding and self.signum is not None:
            self._deferred = False
            raise CampaignInterrupted(self.signum)
