"""A small process manager for the live fleet: one OS process per vehicle.

Thin over :mod:`subprocess` (exec without ``preexec_fn``, a session per child, logs to files,
signals to process groups, every exit reported once, shutdown escalated: hook and grace,
SIGTERM, SIGKILL), with an injected clock and sleep. Driven from one thread; not thread-safe.
Why each rule: ``docs/orchestrator.md``, "Processes".
"""

from __future__ import annotations

import contextlib
import os
import re
import signal as _signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from types import TracebackType
from typing import IO, Protocol

__all__ = [
    "DEFAULT_POLL_INTERVAL",
    "KILL_REAP_TIMEOUT",
    "Ending",
    "ExitEvent",
    "PopenLike",
    "ProcessSpec",
    "StopOutcome",
    "StopReport",
    "Supervisor",
    "pid_alive",
]

DEFAULT_POLL_INTERVAL = 0.02
"""Seconds between two checks while :meth:`Supervisor.stop_all` waits for children."""

KILL_REAP_TIMEOUT = 5.0
"""Seconds to poll for SIGKILLed children before falling back to a blocking ``wait()``."""


def pid_alive(pid: int) -> bool:
    """True when process ``pid`` exists and is not a zombie.

    ``os.kill(pid, 0)`` says whether the PID exists (a process of another user counts as alive);
    a zombie (exited but not reaped, state ``Z`` or ``X`` in ``/proc/<pid>/stat``) counts as dead.
    """
    if pid <= 0:
        raise ValueError(f"pid must be positive, got {pid}")
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    except OSError:
        return True  # no /proc to ask: the PID exists, assume it is running
    # The command name (field 2) is in parentheses and may contain anything, even ')'.
    fields = stat.rpartition(")")[2].split()
    return not fields or fields[0] not in ("Z", "X")


@dataclass(frozen=True)
class ProcessSpec:
    """What to run: ``argv`` (``argv[0]`` resolved on ``PATH``) under a human-readable ``name``.

    ``env``, when given, holds variables laid over the orchestrator's own environment (the child
    inherits everything else); ``None`` inherits the environment unchanged.
    """

    name: str
    argv: Sequence[str]
    env: Mapping[str, str] | None = None


@dataclass(frozen=True)
class ExitEvent:
    """A child exit seen by :meth:`Supervisor.poll`; ``at`` is the supervisor clock's reading.

    A negative ``returncode`` means the child was killed by that signal (``-9``: SIGKILL).
    """

    key: int
    name: str
    pid: int
    returncode: int
    at: float

    @property
    def signal(self) -> int | None:
        """The number of the signal that killed the child, or None for a normal exit."""
        return -self.returncode if self.returncode < 0 else None


class Ending(StrEnum):
    """How a child ended during :meth:`Supervisor.stop_all`."""

    EXITED = "exited"
    """By itself: before stop_all or during the grace period that follows ``before_term``."""
    TERMINATED = "terminated"
    """After SIGTERM, within ``term_grace`` (the return code may be 0 if it handled SIGTERM)."""
    KILLED = "killed"
    """By SIGKILL, because it survived SIGTERM (or stop_all was interrupted)."""


@dataclass(frozen=True)
class StopOutcome:
    """One child's end in a :class:`StopReport`."""

    key: int
    name: str
    pid: int
    ending: Ending
    returncode: int
    at: float


@dataclass(frozen=True)
class StopReport:
    """Result of :meth:`Supervisor.stop_all`, one entry per child not yet reported by ``poll``."""

    outcomes: Mapping[int, StopOutcome] = field(default_factory=dict)

    def keys(self, ending: Ending) -> list[int]:
        """The keys that ended in ``ending``, sorted."""
        return sorted(k for k, o in self.outcomes.items() if o.ending is ending)

    @property
    def exited(self) -> list[int]:
        return self.keys(Ending.EXITED)

    @property
    def terminated(self) -> list[int]:
        return self.keys(Ending.TERMINATED)

    @property
    def killed(self) -> list[int]:
        return self.keys(Ending.KILLED)

    @property
    def returncodes(self) -> dict[int, int]:
        return {k: o.returncode for k, o in sorted(self.outcomes.items())}


class PopenLike(Protocol):
    """The part of :class:`subprocess.Popen` the supervisor uses (a seam for tests)."""

    @property
    def pid(self) -> int: ...

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...


PopenFactory = Callable[..., PopenLike]


@dataclass
class _Child:
    key: int
    spec: ProcessSpec
    popen: PopenLike
    log_path: Path
    reported: bool = False


_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


class Supervisor:
    """Spawns, watches, signals and stops child processes, each under an integer key.

    ``clock`` and ``sleep`` drive every wait of :meth:`stop_all` (and stamp the events);
    ``log_dir`` receives one ``<key>-<name>.log`` per key (default: a fresh temporary directory,
    left in place for post-mortems). ``popen`` and ``killpg`` are seams for tests and default to
    :class:`subprocess.Popen` and :func:`os.killpg`.
    """

    def __init__(
        self,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        log_dir: str | os.PathLike[str] | None = None,
        *,
        poll_interval: float = DEFAULT_POLL_INTERVAL,
        popen: PopenFactory = subprocess.Popen,
        killpg: Callable[[int, int], None] = os.killpg,
    ) -> None:
        if poll_interval <= 0:
            raise ValueError(f"poll_interval must be positive, got {poll_interval}")
        self._clock = clock
        self._sleep = sleep
        self._poll_interval = poll_interval
        self._popen = popen
        self._killpg = killpg
        if log_dir is None:
            self._log_dir = Path(tempfile.mkdtemp(prefix="fleet-supervisor-"))
        else:
            self._log_dir = Path(log_dir)
            self._log_dir.mkdir(parents=True, exist_ok=True)
        self._children: dict[int, _Child] = {}
        self._pending: list[ExitEvent] = []  # exits of replaced children, not yet polled
        self._report: StopReport | None = None

    # ------------------------------------------------------------------ spawning

    @property
    def log_dir(self) -> Path:
        return self._log_dir

    def log_path(self, key: int) -> Path:
        """The log file of ``key``'s most recent spawn (KeyError for an unknown key)."""
        return self._children[key].log_path

    def spawn(self, key: int, spec: ProcessSpec) -> int:
        """Start ``spec`` under ``key`` and return its PID.

        Raises ValueError if ``key``'s previous process is still alive (or ``argv`` is empty),
        RuntimeError after :meth:`stop_all`, and whatever Popen raises (e.g. FileNotFoundError).
        A key whose previous process has exited may be reused; that exit is still reported once.
        """
        if self._report is not None:
            raise RuntimeError("supervisor already stopped")
        if not spec.argv:
            raise ValueError(f"{spec.name}: empty argv")
        previous = self._children.get(key)
        if previous is not None:
            rc = previous.popen.poll()
            if rc is None:
                raise ValueError(
                    f"key {key} ({previous.spec.name}) is still running as pid {previous.popen.pid}"
                )
            if not previous.reported:
                self._pending.append(self._event(previous, rc))
        env = None if spec.env is None else {**os.environ, **spec.env}
        log_path = self._log_dir / f"{key}-{_UNSAFE.sub('_', spec.name) or 'process'}.log"
        log: IO[bytes]
        with open(log_path, "ab", buffering=0) as log:
            popen = self._popen(
                list(spec.argv),
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
                close_fds=True,
                start_new_session=True,
            )
        self._children[key] = _Child(key, spec, popen, log_path)
        return popen.pid

    # ------------------------------------------------------------------ watching

    def poll(self) -> list[ExitEvent]:
        """Reap, without blocking, every child that exited since the last call; each exit is
        reported once (here or in the :class:`StopReport`), in key order."""
        events, self._pending = self._pending, []
        for key in sorted(self._children):
            child = self._children[key]
            if child.reported:
                continue
            rc = child.popen.poll()
            if rc is not None:
                events.append(self._event(child, rc))
        return events

    def running(self) -> dict[int, int]:
        """``key -> pid`` of the children still alive (reaping the dead, reported by poll)."""
        return {k: c.popen.pid for k, c in sorted(self._children.items()) if c.popen.poll() is None}

    def pid(self, key: int) -> int:
        """PID of ``key``'s most recent process, alive or not (KeyError for an unknown key)."""
        return self._children[key].popen.pid

    # ------------------------------------------------------------------ signalling

    def signal(self, key: int, sig: int) -> None:
        """Send ``sig`` to ``key``'s process group (e.g. SIGSTOP / SIGCONT for fault tests).

        A child that is already gone is left alone; ProcessLookupError is ignored. KeyError for
        an unknown key.
        """
        self._send(self._children[key], sig)

    def kill(self, key: int, sig: int = _signal.SIGKILL) -> None:
        """Kill ``key``'s process group (SIGKILL unless told otherwise); see :meth:`signal`."""
        self.signal(key, sig)

    def _send(self, child: _Child, sig: int) -> None:
        # Only while unreaped: until then the PID (and PGID) cannot be recycled.
        if child.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self._killpg(child.popen.pid, sig)

    # ------------------------------------------------------------------ stopping

    def stop_all(
        self,
        grace: float = 3.0,
        term_grace: float = 2.0,
        before_term: Callable[[], None] | None = None,
    ) -> StopReport:
        """Stop every child, escalating, and reap them all.

        1. call ``before_term`` (if given), then wait up to ``grace`` s for the children to exit
           by themselves;
        2. SIGTERM the survivors, wait up to ``term_grace`` s;
        3. SIGKILL the rest and reap them.

        Returns early as soon as no child is left. Children that exited before the call and were
        not yet reported by :meth:`poll` appear as ``exited``. If ``before_term`` raises, the
        grace period is skipped, the escalation goes on and the exception is re-raised once every
        child is reaped; if the wait is interrupted (KeyboardInterrupt), the survivors are
        SIGKILLed and reaped before it propagates. Idempotent: later calls return the same
        report without doing anything; :meth:`spawn` is refused afterwards.
        """
        if self._report is not None:
            return self._report
        if grace < 0 or term_grace < 0:
            raise ValueError(f"grace periods must be >= 0, got {grace}, {term_grace}")
        pending = [c for _, c in sorted(self._children.items()) if not c.reported]
        outcomes: dict[int, StopOutcome] = {}
        hook_error: Exception | None = None
        try:
            self._collect(pending, Ending.EXITED, outcomes)
            if before_term is not None:
                try:
                    before_term()
                except Exception as exc:
                    hook_error = exc
            if hook_error is None:
                self._wait(pending, grace, Ending.EXITED, outcomes)
            if pending:
                for child in pending:
                    self._send(child, _signal.SIGTERM)
                self._wait(pending, term_grace, Ending.TERMINATED, outcomes)
        finally:
            self._kill_and_reap(pending, outcomes)
            for child in self._children.values():
                child.reported = True
            self._pending = []
            self._report = StopReport(dict(sorted(outcomes.items())))
        if hook_error is not None:
            raise hook_error
        return self._report

    def _kill_and_reap(self, pending: list[_Child], outcomes: dict[int, StopOutcome]) -> None:
        for child in pending:
            self._send(child, _signal.SIGKILL)
        self._wait(pending, KILL_REAP_TIMEOUT, Ending.KILLED, outcomes)
        for child in list(pending):  # not dead after KILL_REAP_TIMEOUT: block until it is
            rc = child.popen.wait()
            outcomes[child.key] = self._outcome(child, Ending.KILLED, rc)
            pending.remove(child)

    def _wait(
        self,
        pending: list[_Child],
        timeout: float,
        ending: Ending,
        outcomes: dict[int, StopOutcome],
    ) -> None:
        """Poll ``pending`` until it is empty or ``timeout`` s have passed on the clock."""
        deadline = self._clock() + timeout
        while True:
            self._collect(pending, ending, outcomes)
            if not pending:
                return
            now = self._clock()
            if now >= deadline:
                return
            self._sleep(min(self._poll_interval, deadline - now))

    def _collect(
        self, pending: list[_Child], ending: Ending, outcomes: dict[int, StopOutcome]
    ) -> None:
        for child in list(pending):
            rc = child.popen.poll()
            if rc is not None:
                outcomes[child.key] = self._outcome(child, ending, rc)
                pending.remove(child)

    # ------------------------------------------------------------------ helpers

    def _event(self, child: _Child, rc: int) -> ExitEvent:
        child.reported = True
        return ExitEvent(child.key, child.spec.name, child.popen.pid, rc, self._clock())

    def _outcome(self, child: _Child, ending: Ending, rc: int) -> StopOutcome:
        return StopOutcome(child.key, child.spec.name, child.popen.pid, ending, rc, self._clock())

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop_all()
