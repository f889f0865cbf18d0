"""A terminal emulated for the dashboard tests: a ``pexpect`` child (bytes) whose output a
thread feeds, as it comes, into a ``pyte`` screen of the pty's size, so that a test reads what
a person would see (the rows on screen now), not the stream of every frame.

:meth:`VirtualTerminal.wait` polls a predicate of the screen's rows with a deadline;
:meth:`VirtualTerminal.resize` changes the pty's size (the child gets SIGWINCH) and the
emulated screen's together.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

import pexpect
import pyte

T = TypeVar("T")


class VirtualTerminal:
    """The screen of ``child`` (spawned with ``dimensions=(rows, cols)``, no encoding)."""

    def __init__(self, child: Any, rows: int, cols: int) -> None:
        self.child = child
        self._screen = pyte.Screen(cols, rows)
        self._stream = pyte.ByteStream(self._screen)
        self._lock = threading.Lock()
        self.eof = threading.Event()
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        while True:
            try:
                data = self.child.read_nonblocking(65536, timeout=0.2)
            except pexpect.TIMEOUT:
                continue
            except (pexpect.EOF, OSError, ValueError):
                self.eof.set()
                return
            with self._lock:
                self._stream.feed(data)

    @property
    def size(self) -> tuple[int, int]:
        """(rows, columns)."""
        with self._lock:
            return self._screen.lines, self._screen.columns

    def rows(self) -> list[str]:
        """The rows on screen now, trailing blanks stripped."""
        with self._lock:
            return [line.rstrip() for line in self._screen.display]

    def resize(self, rows: int, cols: int) -> None:
        with self._lock:
            self.child.setwinsize(rows, cols)
            self._screen.resize(rows, cols)

    def wait(self, predicate: Callable[[list[str]], T], timeout: float, what: str) -> T:
        """The first truthy ``predicate(rows)``; fails after ``timeout`` s or at EOF."""
        deadline = time.monotonic() + timeout
        while True:
            found = predicate(self.rows())
            if found:
                return found
            if self.eof.is_set():
                raise AssertionError(f"the terminal closed before {what}:\n{self.dump()}")
            if time.monotonic() >= deadline:
                raise AssertionError(f"not within {timeout:g} s: {what}:\n{self.dump()}")
            time.sleep(0.1)

    def dump(self) -> str:
        rows, cols = self.size
        return f"--- screen {cols}x{rows} ---\n" + "\n".join(self.rows())

    def join(self, timeout: float) -> None:
        self._thread.join(timeout)
