"""Where a run writes when no ``--out`` is given: ``runs/<kind>/<name>/<stamp>/``, a new folder
per run (two runs never share one), with ``runs/<kind>/<name>/latest`` a symbolic link to the
newest. ``stamp`` is the local start time ``YYYYmmdd-HHMMSS``, with ``-2``, ``-3`` ... for a
second run within the same second."""

from __future__ import annotations

import os
import time
from pathlib import Path

__all__ = ["LATEST", "RUNS_ROOT", "latest_run_dir", "new_run_dir"]

RUNS_ROOT = Path("runs")
LATEST = "latest"


def new_run_dir(kind: str, name: str, root: Path = RUNS_ROOT, now: float | None = None) -> Path:
    """Make and return a fresh folder for a ``kind`` run (``sim``, ``compare``, ``live``,
    ``campaign``) of the scenario ``name``, and point ``latest`` at it."""
    parent = Path(root) / kind / name
    parent.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    for n in range(1, 10_000):
        folder = parent / (stamp if n == 1 else f"{stamp}-{n}")
        try:
            folder.mkdir()
        except FileExistsError:
            continue
        _point_latest(parent, folder.name)
        return folder
    raise FileExistsError(f"{parent}: no free folder for {stamp}")


def latest_run_dir(kind: str, name: str, root: Path = RUNS_ROOT) -> Path | None:
    """The folder ``latest`` points at for ``kind`` and ``name``, if any."""
    link = Path(root) / kind / name / LATEST
    return link.resolve() if link.is_dir() else None


def _point_latest(parent: Path, target: str) -> None:
    """Replace ``parent/latest`` by a link to ``target`` in one step (a link made aside, then
    renamed over the old one), so a reader never finds it missing."""
    tmp = parent / f".{LATEST}.{os.getpid()}"
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(target, target_is_directory=True)
    os.replace(tmp, parent / LATEST)
