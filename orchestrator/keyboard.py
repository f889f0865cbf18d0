"""Keyboard control of the live run: a pure key mapper and a thin terminal reader.

:class:`KeyMapper` turns characters into :class:`Action` values (a digit: fast channel; ``s``
digit: slow channel; ``k`` digit: kill or restart; ``q``: quit; Esc: cancel) and describes the
keys in legends of several lengths, no I/O, no clock; :func:`refusal` says when a fleet key
does nothing (before step 0, after the run); :class:`KeyReader` reads a terminal in cbreak mode
and always restores it. The key table: ``docs/orchestrator.md``, "Keys".
"""

from __future__ import annotations

import codecs
import os
import queue
import select
import sys
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from types import TracebackType
from typing import IO, Any, Literal

__all__ = ["ESC", "Action", "ActionKind", "KeyMapper", "KeyReader", "refusal"]

ActionKind = Literal["toggle_fast", "toggle_slow", "kill_restart", "quit"]

ESC = "\x1b"

_PREFIXES: dict[str, ActionKind] = {"s": "toggle_slow", "k": "kill_restart"}
_PREFIX_OF: dict[ActionKind, str] = {"toggle_fast": "", "toggle_slow": "s", "kill_restart": "k"}
_PENDING_WHAT = {"s": "slow channel of vehicle", "k": "kill/restart vehicle"}


@dataclass(frozen=True, slots=True)
class Action:
    """What a key sequence asks for; ``vehicle`` is None only for ``quit``."""

    kind: ActionKind
    vehicle: int | None = None

    @property
    def keys(self) -> str:
        """The key sequence asking for this action: ``q``, ``2``, ``s2``, ``k2`` (``0``: 10)."""
        if self.kind == "quit" or self.vehicle is None:
            return "q"
        return _PREFIX_OF[self.kind] + _digit_key(self.vehicle)


def refusal(t: float, duration: float) -> str | None:
    """Why a fleet key (a channel or process key, not ``q``) pressed at ``t`` (s on the shared
    time axis) does nothing: before step 0 the fleet is not flying yet, from the scenario's
    ``duration`` (s) on the run has ended. None: the key acts."""
    if t < 0.0:
        return "the fleet is not flying yet"
    if t >= duration:
        return "the run has ended"
    return None


def _digit_key(vid: int) -> str:
    return "0" if vid == 10 else str(vid)


def _key_range(keys: str) -> str:
    """``[1-6]`` for the keys ``123456`` (``[1-9,0]`` with vehicle 10), else ``[keys]``."""
    digits, ten = (keys[:-1], ",0") if keys.endswith("0") else (keys, "")
    if len(digits) > 2 and digits in "123456789":
        return f"[{digits[0]}-{digits[-1]}{ten}]"
    return f"[{keys}]"


def _digit_vehicle(ch: str) -> int | None:
    if len(ch) == 1 and "0" <= ch <= "9":
        return 10 if ch == "0" else int(ch)
    return None


class KeyMapper:
    """Pure key-sequence state machine for the vehicles ``vehicle_ids``."""

    __slots__ = ("_ids", "_pending")

    def __init__(self, vehicle_ids: Iterable[int]) -> None:
        self._ids = frozenset(vehicle_ids)
        self._pending: str | None = None

    @property
    def pending(self) -> str | None:
        """The pending prefix (``"s"`` or ``"k"``), if any."""
        return self._pending

    def feed(self, ch: str) -> Action | None:
        """Feed one character; the completed action, or None."""
        if len(ch) != 1:
            return None
        if ch == ESC:
            self._pending = None
            return None
        low = ch.lower()
        if low == "q":
            self._pending = None
            return Action("quit")
        vid = _digit_vehicle(ch)
        if vid is not None:
            prefix, self._pending = self._pending, None
            if vid not in self._ids:
                return None
            kind: ActionKind = "toggle_fast" if prefix is None else _PREFIXES[prefix]
            return Action(kind, vid)
        self._pending = low if low in _PREFIXES else None
        return None

    def feed_all(self, chars: Iterable[str]) -> list[Action]:
        """Feed every character of ``chars``; the actions completed, in order."""
        actions: list[Action] = []
        for chunk in chars:
            for ch in chunk:
                action = self.feed(ch)
                if action is not None:
                    actions.append(action)
        return actions

    def footer_text(self) -> str:
        """The longest of :meth:`legends`."""
        return self.legends()[0]

    def legends(self, *, finished: bool = False) -> tuple[str, ...]:
        """The key legend, one line starting ``keys:``, from the longest to the shortest (the
        caller shows the longest that fits). A pending prefix shows as ``s…`` / ``k…`` with
        the vehicle it waits for; ``finished``: only ``q`` is left."""
        if finished:
            return ("keys: q quit (the run has finished)", "keys: q quit")
        ids = sorted(self._ids)
        keys = "".join(_digit_key(v) for v in ids if 1 <= v <= 10)
        d = f"[{keys}]" if keys else "digit"
        short = _key_range(keys) if keys else d
        if self._pending is not None:
            p, what = self._pending, _PENDING_WHAT[self._pending]
            return (
                f"keys: {p}… {what} {d}? | Esc cancel | q quit",
                f"keys: {p}… vehicle {d}? | Esc cancel | q quit",
                f"keys: {p}… {d}? | Esc | q",
            )
        return (
            f"keys: {d} toggle fast channel | s{d} toggle slow channel"
            f" | k{d} kill/restart vehicle | Esc cancel | q quit",
            f"keys: {d} fast channel | s{d} slow channel | k{d} kill/restart | Esc cancel | q quit",
            f"keys: {d} fast | s{d} slow | k{d} kill/restart | q quit",
            f"keys: {short} fast | s{short} slow | k{short} kill/restart | q quit",
            f"keys: {short} fast | s{short} slow | k{short} kill | q",
        )


class KeyReader:
    """Read keys from a real terminal without blocking the caller.

    ``with KeyReader() as keys: ... keys.get_nowait()`` -> characters typed since the last call.
    Only active when ``stream`` (default ``sys.stdin``) is a tty: the terminal is put in cbreak
    mode (no line buffering, no echo; Ctrl-C still interrupts), a daemon thread reads it with
    ``select()`` and a stop flag, and the original settings are restored on exit, also when the
    body raises. Otherwise it does nothing and ``get_nowait()`` returns ``[]``.
    """

    POLL_S = 0.05  # s, select() timeout: how quickly the thread notices the stop flag

    def __init__(self, stream: IO[str] | None = None) -> None:
        self._stream = stream
        self._fd: int | None = None
        self._saved: list[Any] | None = None
        self._queue: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ended = threading.Event()  # the terminal gave EOF or an error: no more keys

    @property
    def active(self) -> bool:
        return self._thread is not None

    @property
    def ended(self) -> bool:
        """The terminal has closed (EOF or a read error): no key will come any more."""
        return self._ended.is_set()

    def __enter__(self) -> KeyReader:
        stream = self._stream if self._stream is not None else sys.stdin
        try:
            if stream is None or not stream.isatty():
                return self
            fd = stream.fileno()
        except (AttributeError, OSError, ValueError):
            return self
        import termios
        import tty

        self._saved = termios.tcgetattr(fd)
        self._fd = fd
        try:
            tty.setcbreak(fd, termios.TCSANOW)
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="key-reader", daemon=True)
            self._thread.start()
        except BaseException:
            self._restore()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Stop the thread and restore the terminal (idempotent)."""
        try:
            self._stop.set()
            thread, self._thread = self._thread, None
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=1.0)
        finally:
            self._restore()

    def get_nowait(self) -> list[str]:
        """Characters read since the last call (possibly none)."""
        out: list[str] = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def _restore(self) -> None:
        if self._fd is not None and self._saved is not None:
            import termios

            fd, saved = self._fd, self._saved
            self._fd = None
            self._saved = None
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)

    def _run(self) -> None:
        fd = self._fd
        if fd is None:
            return
        decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([fd], [], [], self.POLL_S)
                if not ready:
                    continue
                data = os.read(fd, 64)
            except (OSError, ValueError):
                self._ended.set()
                return
            if not data:  # EOF: nothing more will come
                self._ended.set()
                return
            for ch in decoder.decode(data):
                self._queue.put(ch)
