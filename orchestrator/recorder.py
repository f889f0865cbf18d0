"""What a live run receives, on disk as it arrives: ``telemetry.jsonl`` and ``events.jsonl``.

:class:`TelemetryRecorder` keeps a row only when it decodes, its sender is its key's vehicle,
its step is in the scenario and not ahead of the clock by more than ``future_slack`` s, and it
is the first for its (vehicle, step); kept rows reach the OS after every batch.
:class:`JsonlWriter` is the file side. The rules and the bounds: ``docs/orchestrator.md``,
"What the orchestrator receives".
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from bus.codec import DecodeError, decode
from bus.messages import TelemetryMsg
from orchestrator.inbox import Tally
from orchestrator.results import telemetry_row

__all__ = ["EVENTS_FILE", "MAX_EVENTS", "REJECTS", "JsonlWriter", "TelemetryRecorder"]

EVENTS_FILE = "events.jsonl"
MAX_EVENTS = 10_000
"""Event rows kept (in memory and on disk) per run; further ones are counted, not kept."""

REJECTS = ("undecodable", "sender_mismatch", "out_of_range", "future", "duplicate")
"""The tally names of the rows :meth:`TelemetryRecorder.take` refuses."""


class JsonlWriter:
    """One JSON object per line, appended to ``path`` (truncated when opened)."""

    def __init__(self, path: Path, max_lines: int | None = None) -> None:
        self.path = Path(path)
        self.max_lines = max_lines
        self.lines = 0  # queued or written
        self.written = 0  # handed to the OS
        self.dropped = 0  # refused by max_lines
        self._pending: list[bytes] = []
        self._fd: int | None = os.open(
            self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644
        )

    def add(self, row: dict[str, Any]) -> bool:
        """Queue ``row`` for the next :meth:`flush`; False (counted) beyond ``max_lines``."""
        if self.max_lines is not None and self.lines >= self.max_lines:
            self.dropped += 1
            return False
        line = json.dumps(row, sort_keys=True, allow_nan=False) + "\n"
        self._pending.append(line.encode("utf-8"))
        self.lines += 1
        return True

    def flush(self) -> None:
        """Write every queued line, in one ``write`` call when the OS takes it whole."""
        if not self._pending or self._fd is None:
            return
        data = memoryview(b"".join(self._pending))
        count = len(self._pending)
        self._pending.clear()
        while data:
            n = os.write(self._fd, data)
            data = data[n:]
        self.written += count

    def close(self) -> None:
        """Flush, ``fsync`` and close (idempotent)."""
        if self._fd is None:
            return
        try:
            self.flush()
            os.fsync(self._fd)
        finally:
            os.close(self._fd)
            self._fd = None


class TelemetryRecorder:
    """The checks and the stream of the module docstring, for one run.

    ``ids``: the scenario's vehicle ids; ``steps``: its step count; ``dt``: s per step;
    ``future_slack``: s on the shared time axis a row may lie ahead of ``now``; counts go to
    ``tally`` (``accepted`` and the names of :data:`REJECTS`)."""

    def __init__(
        self,
        path: Path,
        ids: tuple[int, ...],
        steps: int,
        dt: float,
        tally: Tally,
        *,
        future_slack: float = 1.0,
    ) -> None:
        self.ids = frozenset(ids)
        self.steps = steps
        self.dt = dt
        self.future_slack = future_slack
        self.tally = tally
        self.rows: list[TelemetryMsg] = []
        self._seen: set[tuple[int, int]] = set()
        self._writer = JsonlWriter(path)

    @property
    def path(self) -> Path:
        return self._writer.path

    @property
    def written(self) -> int:
        """Rows handed to the OS so far (on disk even if the orchestrator dies now)."""
        return self._writer.written

    def take(self, vid: int, payload: bytes, now: float) -> TelemetryMsg | None:
        """The row of ``payload`` received on vehicle ``vid``'s key at ``now`` (s, shared time
        axis), if it is kept (see the module docstring); None when refused (counted)."""
        try:
            msg = decode(payload)
        except DecodeError:
            msg = None
        reason = self._refusal(vid, msg, now)
        if reason is not None or not isinstance(msg, TelemetryMsg):
            self.tally.add(reason or "undecodable")
            return None
        self._seen.add((vid, msg.step))
        self.rows.append(msg)
        self._writer.add(telemetry_row(msg, msg.problem))
        self.tally.add("accepted")
        return msg

    def _refusal(self, vid: int, msg: object, now: float) -> str | None:
        if not isinstance(msg, TelemetryMsg):
            return "undecodable"
        if msg.sender != vid or vid not in self.ids:
            return "sender_mismatch"
        if not 0 <= msg.step < self.steps:
            return "out_of_range"
        if msg.step * self.dt > now + self.future_slack:
            return "future"
        if (vid, msg.step) in self._seen:
            return "duplicate"
        return None

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
