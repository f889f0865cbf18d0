"""A terminal emulated for the dashboard tests: a ``pexpect`` child (bytes) whose output a
thread feeds, as it comes, into a ``pyte`` screen of the pty's size, so that a test reads what
a person would see (the rows on screen now), not the stream of every frame.

:meth:`VirtualTerminal.wait` polls a predicate of the screen's rows with a deadline;
:meth:`VirtualTerminal.resize` changes the pty's size (the child gets SIGWINCH) and the
emulated screen's together. :meth:`VirtualTerminal.styles` gives the attributes of a row's
characters (pyte's colours, bold, reverse, and the faint/dim attribute of SGR 2, which pyte
itself drops: :class:`FaintScreen` keeps it).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

import pexpect
import pyte

T = TypeVar("T")

SGR_FAINT = 2  # "faint" (dim): what rich writes for the style "dim"
SGR_NORMAL_INTENSITY = 22  # neither bold nor faint
SGR_EXTENDED_COLOUR = (38, 48)  # followed by 5;n (256 colours) or 2;r;g;b (24 bits)


class Cell(NamedTuple):
    """One character on the emulated screen: pyte's ``Char`` fields and ``faint``."""

    data: str
    fg: str = "default"
    bg: str = "default"
    bold: bool = False
    italics: bool = False
    underscore: bool = False
    strikethrough: bool = False
    reverse: bool = False
    blink: bool = False
    faint: bool = False


class FaintScreen(pyte.Screen):
    """A pyte screen whose characters are :class:`Cell`: it also keeps SGR 2 (faint), set by
    2 and cleared by 0 and 22, which ``pyte.Screen`` ignores."""

    def __init__(self, columns: int, lines: int) -> None:
        super().__init__(columns, lines)
        self.faint = False

    def select_graphic_rendition(self, *attrs: int) -> None:
        codes = list(attrs) or [0]
        k = 0
        while k < len(codes):
            code = codes[k]
            if code in SGR_EXTENDED_COLOUR and k + 1 < len(codes):
                k += 3 if codes[k + 1] == 5 else 5  # the colour's own numbers are not flags
                continue
            if code in (0, SGR_NORMAL_INTENSITY):
                self.faint = False
            elif code == SGR_FAINT:
                self.faint = True
            k += 1
        super().select_graphic_rendition(*attrs)
        self.cursor.attrs = Cell(*self.cursor.attrs[: len(pyte.screens.Char._fields)], self.faint)


class VirtualTerminal:
    """The screen of ``child`` (spawned with ``dimensions=(rows, cols)``, no encoding)."""

    def __init__(self, child: Any, rows: int, cols: int) -> None:
        self.child = child
        self._screen = FaintScreen(cols, rows)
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

    def styles(self, y: int) -> list[Cell]:
        """The characters of row ``y`` now, with their attributes (blank cells included)."""
        with self._lock:
            line = self._screen.buffer[y]
            default = Cell(*self._screen.default_char)
            return [Cell(*line[x]) if x in line else default for x in range(self._screen.columns)]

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
