"""``fleet plot RUN_DIR`` and ``fleet animate RUN_DIR``: the pictures of a run folder, from its
files (:mod:`orchestrator.pictures`, :mod:`orchestrator.animate`).

Exit codes as for the rest of the CLI: 0 done, 2 for a folder that holds no run of the current
fleet or a bad option, 1 when matplotlib (the ``plot`` extra) is missing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console

__all__ = ["configure_animate", "configure_plot", "run_animate", "run_plot"]

EXIT_OK = 0
EXIT_IO = 1
EXIT_INVALID = 2


def _error(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)


def configure_plot(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "run_dir",
        type=Path,
        metavar="RUN_DIR",
        help="a run folder of fleet sim / live, or a fleet compare folder (each case redrawn)",
    )


def run_plot(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.pictures import redraw
    from orchestrator.run_folder import SCENARIO_FILE, RunFolderError

    folder: Path = args.run_dir
    cases = [folder] if (folder / SCENARIO_FILE).is_file() else []
    cases = cases or sorted(d for d in folder.glob("*") if (d / SCENARIO_FILE).is_file())
    if not cases:
        _error(f"{folder}: no run folder here (no {SCENARIO_FILE})")
        return EXIT_INVALID
    for case in cases:
        try:
            written = redraw(case)
        except RunFolderError as exc:
            _error(str(exc))
            return EXIT_INVALID
        if not written:
            return EXIT_IO
        console.print(f"pictures: {', '.join(str(path) for path in written)}")
    return EXIT_OK


def configure_animate(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a run folder of fleet sim / live")
    p.add_argument(
        "--out", type=Path, metavar="FILE", help="GIF file (default RUN_DIR/formation.gif)"
    )
    p.add_argument("--fps", type=int, default=10, help="frames per second, 1 to 50 (default 10)")


def run_animate(args: argparse.Namespace, console: Console) -> int:
    from orchestrator.run_folder import RunFolderError, load_run

    try:
        from orchestrator.animate import write_gif
    except ImportError:
        _error("fleet animate needs matplotlib: pip install -e '.[plot]'")
        return EXIT_IO
    if not 1 <= args.fps <= 50:
        _error(f"--fps must be in [1, 50] (got {args.fps})")
        return EXIT_INVALID
    try:
        result = load_run(args.run_dir)
    except RunFolderError as exc:
        _error(str(exc))
        return EXIT_INVALID
    out = args.out if args.out is not None else args.run_dir / "formation.gif"
    console.print(f"animation: {write_gif(result, out, fps=args.fps)}")
    return EXIT_OK
