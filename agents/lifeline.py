"""What ends a vehicle process from outside: SIGTERM, SIGINT and the death of its parent.

One daemon thread watches all three (signals through :func:`signal.set_wakeup_fd`, the parent
by ``PR_SET_PDEATHSIG`` and a pid poll every :data:`POLL_S`); an orphan arms faulthandler to end
it after :data:`ORPHAN_GRACE_S`. Why it is built so: ``docs/vehicle_process.md``.
"""

from __future__ import annotations

import ctypes
import faulthandler
import os
import select
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType

EXIT_OK = 0
EXIT_ORPHANED = 3  # the orchestrator died

POLL_S = 0.1  # s between two checks of the parent's pid
ORPHAN_GRACE_S = 1.5  # s an orphan gets to end in order before faulthandler ends it

StopRequest = Callable[[str, int], None]  # (reason, exit code)


def classify(
    signum: int | None, ppid: int, parent_pid: int | None, *, ignore_sigterm: bool
) -> tuple[str, int] | None:
    """Why the process must stop, as ``(reason, exit code)``, or None: given the signal just
    taken (None: none) and the current parent pid. The parent's death comes first: the
    parent-death signal is a SIGTERM, and it means an orphan, not an orderly stop (the kernel
    reparents the process before it sends the signal, so ``ppid`` has changed by then).
    ``ignore_sigterm`` (tests of the shutdown escalation) ignores SIGTERM, not the orphaning."""
    if parent_pid is not None and ppid != parent_pid:
        return "parent died", EXIT_ORPHANED
    if signum is None or (signum == signal.SIGTERM and ignore_sigterm):
        return None
    return f"signal {signal.Signals(signum).name}", EXIT_OK


def _set_parent_death_signal() -> None:
    """Ask Linux to send SIGTERM when the parent dies (no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _ignore(_signum: int, _frame: FrameType | None) -> None:
    """The Python-level handler: nothing (the watcher got the number through the pipe)."""


class Lifeline:
    """The watcher of one vehicle process. Start and close it on the main thread (signal
    handlers are the main thread's); ``request_stop(reason, code)`` is called from the watcher's
    thread, once per signal that stops and once for the orphaning."""

    def __init__(
        self,
        request_stop: StopRequest,
        parent_pid: int | None,
        *,
        ignore_sigterm: bool = False,
        grace_s: float = ORPHAN_GRACE_S,
    ) -> None:
        self._request_stop = request_stop
        self._parent_pid = parent_pid
        self._ignore_sigterm = ignore_sigterm
        self._grace_s = grace_s
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        self._pipe: tuple[int, int] | None = None

    def start(self) -> bool:
        """Start watching; False (and nothing started) when the parent is already gone: it
        died before the parent-death signal was asked for, so nobody would send it."""
        _set_parent_death_signal()
        if self._verdict(None) is not None:
            return False
        read_end, write_end = os.pipe()
        os.set_blocking(read_end, False)
        os.set_blocking(write_end, False)
        self._pipe = (read_end, write_end)
        signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
        signal.signal(signal.SIGINT, _ignore)
        signal.signal(signal.SIGTERM, signal.SIG_IGN if self._ignore_sigterm else _ignore)
        self._thread = threading.Thread(target=self._watch, name="lifeline", daemon=True)
        self._thread.start()
        return True

    def close(self) -> None:
        """Stop watching (idempotent). An armed orphan watchdog stays armed; SIGTERM and
        SIGINT stay caught, doing nothing (the process is on its way out)."""
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=2 * POLL_S + 1.0)
        if self._pipe is not None and not (self._thread and self._thread.is_alive()):
            signal.set_wakeup_fd(-1)
            for fd in self._pipe:
                os.close(fd)
            self._pipe = None

    def _verdict(self, signum: int | None) -> tuple[str, int] | None:
        return classify(signum, os.getppid(), self._parent_pid, ignore_sigterm=self._ignore_sigterm)

    # ------------------------------------------------------------------ the watcher thread

    def _watch(self) -> None:
        assert self._pipe is not None
        read_end = self._pipe[0]
        while not self._closed.is_set():
            ready, _, _ = select.select([read_end], [], [], POLL_S)
            received = os.read(read_end, 64) if ready else b""
            for signum in [*received, None]:  # None: the pid poll
                verdict = self._verdict(signum)
                if verdict is None:
                    continue
                reason, code = verdict
                if code == EXIT_ORPHANED:
                    faulthandler.dump_traceback_later(self._grace_s, exit=True, file=sys.stderr)
                    self._request_stop(reason, code)
                    return
                self._request_stop(reason, code)
