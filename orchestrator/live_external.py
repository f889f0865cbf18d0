"""The vehicles of a live run started by hand (``fleet live --external-vehicles IDS``): their
command lines, kept where a dashboard cannot scroll them away.

Once the router is up, each command is printed (``external vehicle N: COMMAND``) and written
to ``external_vehicles.txt`` in the run folder: one line per vehicle in id order, each line a
POSIX shell command as :func:`shlex.join` makes it. The dashboard lists them while the fleet
waits (:mod:`orchestrator.dashboard_waiting`), and after the dashboard has ended those of the
vehicles that never joined are printed again. ``docs/orchestrator.md``, "Result files".
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path

from orchestrator.dashboard_waiting import ExternalCommand, Waiting

__all__ = ["EXTERNAL_FILE", "ExternalVehicles"]

EXTERNAL_FILE = "external_vehicles.txt"


class ExternalVehicles:
    """The commands of the vehicles started by hand (none until :meth:`announce`) and which of
    them have joined (their liveliness token came up); ``path``: the file of the commands."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.commands: dict[int, tuple[str, ...]] = {}
        self.joined: set[int] = set()

    def announce(self, commands: Mapping[int, Sequence[str]]) -> None:
        """Keep ``commands`` (vehicle id -> argv), write them to :attr:`path` and print them."""
        self.commands = {vid: tuple(commands[vid]) for vid in sorted(commands)}
        text = "".join(shlex.join(argv) + "\n" for argv in self.commands.values())
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(text)
        os.replace(tmp, self.path)  # a reader never sees half the file
        for vid in self.commands:
            print(self.line(vid), flush=True)

    def join(self, vid: int) -> None:
        """Vehicle ``vid``'s liveliness token came up."""
        self.joined.add(vid)

    @property
    def missing(self) -> list[int]:
        """The vehicles announced that have not joined, in id order."""
        return [vid for vid in self.commands if vid not in self.joined]

    def line(self, vid: int) -> str:
        """The printed line of vehicle ``vid``: ``external vehicle N: COMMAND``."""
        return f"external vehicle {vid}: {shlex.join(self.commands[vid])}"

    def waiting(self) -> Waiting | None:
        """What the dashboard's waiting panel shows (None before :meth:`announce`)."""
        if not self.commands:
            return None
        rows = tuple(
            ExternalCommand(vid, argv, vid in self.joined) for vid, argv in self.commands.items()
        )
        return Waiting(rows, str(self.path))

    def print_missing(self) -> None:
        """Print again the commands of the vehicles that never joined (after the dashboard)."""
        missing = self.missing
        if not missing:
            return
        print(f"vehicles started by hand that never joined (their commands are in {self.path}):")
        for vid in missing:
            print(self.line(vid), flush=True)
