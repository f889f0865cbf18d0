"""What every part of a live run shares (:class:`orchestrator.live.LiveRun` makes it): the
options, the run's keys and id, the fleet state the dashboard shows, the supervisor of the
spawned vehicles, the shared time axis and the event rows (:class:`RunContext`).

Time axis: s since step 0 times ``speed`` (:class:`LiveClock`), negative before the start
epoch is broadcast; step ``k`` is at ``k * dt``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from agents.scenario import Scenario
from bus.credentials import FleetSecrets
from bus.keys import KeyBuilder
from bus.zenoh_config import TlsFiles
from orchestrator.fleet_state import FleetState
from orchestrator.recorder import MAX_EVENTS, JsonlWriter
from orchestrator.supervisor import Supervisor

DEFAULT_STAGGER = 0.5  # fraction of dt (agents.runtime.control_phase)


@dataclass(frozen=True, slots=True)
class LiveOptions:
    scenario_path: Path
    headless: bool = False
    exit_at_end: bool = False  # the dashboard ends with the run (default: it stays until q)
    speed: float = 1.0
    stagger: float = DEFAULT_STAGGER  # vehicles spread their computations over this much of dt
    listen: tuple[str, ...] = ()  # router endpoints to host (default: a free loopback port)
    connect: tuple[str, ...] = ()  # join this router instead of hosting one
    allow_remote: bool = False
    namespace: str | None = None
    grace: float = 3.0  # s for vehicles to stop by themselves before SIGTERM
    log_dir: Path | None = None
    pid_file: Path | None = None  # kept up to date: {"orchestrator": pid, "vehicles": {id: pid}}
    secure: bool = True  # Zenoh user/password auth + per-vehicle ACL; False: --insecure (unsafe)
    secrets_dir: Path | None = None  # fresh credentials of a hosted run (default: a temp dir)
    credentials: FleetSecrets | None = None  # a credentials folder: its namespace and secrets
    tls: TlsFiles | None = None  # PEM files of tls/ endpoints (the CA goes to the vehicles too)
    external: tuple[int, ...] = ()  # vehicles started by hand, not spawned: waited for
    record: bool = False  # --record: recording.mcap (orchestrator/live_recording.py)


class LiveError(RuntimeError):
    """The live run could not start (router, spawn or readiness failure)."""


class LiveClock:
    """The shared time axis: ``now()`` is s since ``epoch`` (wall s, set by the start
    broadcast) times ``speed``; -1.0 while there is no epoch."""

    def __init__(self, speed: float) -> None:
        self.speed = speed
        self.epoch: float | None = None

    def now(self) -> float:
        """s on the shared time axis (negative before step 0)."""
        if self.epoch is None:
            return -1.0
        return (time.time() - self.epoch) * self.speed


class LiveEvents:
    """The run's event rows: the first ``MAX_EVENTS`` kept in :attr:`rows` and streamed to
    ``path`` (``events.jsonl``) as they come; the exit rows go to the file only. ``tap``, when
    set, gets every row written to the file."""

    def __init__(self, path: Path) -> None:
        self.rows: list[dict[str, object]] = []
        self.tap: Callable[[dict[str, object]], None] | None = None
        self._log = JsonlWriter(path, max_lines=MAX_EVENTS)

    def _write(self, row: dict[str, object]) -> bool:
        if not self._log.add(row):
            return False
        self._log.flush()
        if self.tap is not None:
            self.tap(row)
        return True

    def add(self, event: dict[str, object]) -> None:
        """Keep ``event`` and stream it, up to MAX_EVENTS (further ones are counted)."""
        if self._write(event):
            self.rows.append(event)

    def add_exit(self, entry: dict[str, object]) -> None:
        """Stream the row of a vehicle process that exited during the run."""
        self._write({"kind": "exit", **entry})

    @property
    def dropped(self) -> int:
        """Event rows beyond MAX_EVENTS, counted and not kept."""
        return self._log.dropped

    def close(self) -> None:
        self._log.close()


@dataclass
class RunContext:
    """The shared parts of one live run; ``present`` holds the vehicles whose liveliness token
    is up (kept by :class:`orchestrator.live_intake.LiveIntake`)."""

    scenario: Scenario
    opts: LiveOptions
    keys: KeyBuilder
    run_id: str  # in every control message and on every vehicle's command line
    state: FleetState
    supervisor: Supervisor
    clock: LiveClock
    events: LiveEvents
    external: frozenset[int]  # vehicles started by hand: their processes are not ours
    present: set[int] = field(default_factory=set)
    setup_file: Path | None = None  # the model's set-up matrices for the spawned vehicles

    def now(self) -> float:
        """s on the shared time axis (negative before step 0)."""
        return self.clock.now()

    def running(self, vid: int) -> bool:
        """Whether vehicle ``vid`` runs: its process (spawned), or its liveliness token
        (external: its process is not ours)."""
        if vid in self.external:
            return vid in self.present
        return vid in self.supervisor.running()

    def last_step(self, vid: int) -> int:
        """The last step vehicle ``vid`` reported, -1 before its first row."""
        step = self.state.vehicles[vid].last_step
        return -1 if step is None else step
