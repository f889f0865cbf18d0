"""One live run per output folder: an exclusive ``flock`` on ``<folder>/.fleet-live.lock``.

The lock belongs to the open file description, which the orchestrator's children never inherit
(Python opens files close-on-exec), so it ends with the orchestrator's process however that
ends, ``kill -9`` included: a crashed run never leaves its folder locked. The lock file stays
(it holds the pid of the last holder, for the error message); removing it would race with a
run taking it.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

__all__ = ["LOCK_FILE", "FolderInUse", "locked_folder"]

LOCK_FILE = ".fleet-live.lock"


class FolderInUse(RuntimeError):
    """Another process holds the folder's lock."""


@contextlib.contextmanager
def locked_folder(folder: Path) -> Iterator[Path]:
    """Hold ``folder``'s lock (the folder is created if missing) for the ``with`` block;
    raises :class:`FolderInUse` at once, naming the folder, when another process holds it."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode("ascii", "replace").strip()
            who = f" (pid {holder})" if holder.isdigit() else ""
            raise FolderInUse(
                f"{folder}: output folder in use by another fleet live run{who}; "
                f"choose another --out or wait for it to end"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock
