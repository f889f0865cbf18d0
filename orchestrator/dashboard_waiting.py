"""The waiting panel of the live dashboard: while the fleet waits for the vehicles started by
hand (``fleet live --external-vehicles``), the command that starts each one not joined yet and
the ones that have joined, with the file that holds every command (one a line).

A command is folded to the width at its words, each line but the last ending in `` \\`` and
the next indented, so that the block copied from the terminal still runs in a POSIX shell; a
word longer than a line is cut with a ``\\`` and goes on at the next line's start (a shell
joins the pieces of a word that needs no quotes, as paths and options do). Pure: the same input
gives the same text. ``docs/orchestrator.md``, "The dashboard".
"""

from __future__ import annotations

import shlex
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass

from rich.console import Group
from rich.text import Text

from orchestrator.dashboard_parts import Part

__all__ = ["ExternalCommand", "Waiting", "folded_command", "waiting_part"]

CONTINUATION = " \\"  # ends a line folded between two words
WORD_CUT = "\\"  # ends a line that cuts a word (the shell joins the pieces)
INDENT = "    "  # starts a line that goes on after a fold between words
MIN_FOLD_WIDTH = 12  # columns: narrower, a command is folded as if it had these


@dataclass(frozen=True, slots=True)
class ExternalCommand:
    """One vehicle started by hand: its id, its command line, whether its liveliness token has
    come up."""

    vid: int
    argv: tuple[str, ...]
    joined: bool


@dataclass(frozen=True, slots=True)
class Waiting:
    """What the panel shows: the vehicles started by hand (in id order) and the file of their
    commands."""

    commands: tuple[ExternalCommand, ...]
    file: str


def _cut_word(word: str, first: int, width: int) -> list[str]:
    """``word`` in pieces ending in ``\\``, the first at most ``first`` columns wide, the others
    ``width``; the last piece, without it, leaves room for a :data:`CONTINUATION`."""
    pieces: list[str] = []
    room = first
    while len(word) > room - len(CONTINUATION):
        keep = min(room - len(WORD_CUT), len(word) - 1)  # never an empty last piece
        pieces.append(word[:keep] + WORD_CUT)
        word = word[keep:]
        room = width
    return [*pieces, word]


def folded_command(argv: Sequence[str], width: int) -> list[str]:
    """The shell command of ``argv`` (each word quoted as :func:`shlex.join` does) in lines of
    at most ``width`` columns (see the module docstring)."""
    width = max(width, MIN_FOLD_WIDTH)
    lines: list[str] = []
    line = ""
    for word in (shlex.quote(w) for w in argv):
        if not line:
            candidate = word
        elif len(line) + 1 + len(word) + len(CONTINUATION) <= width:
            candidate = f"{line} {word}"
        else:
            lines.append(line + CONTINUATION)
            candidate = INDENT + word
        if len(candidate) <= width - len(CONTINUATION):
            line = candidate
            continue
        start = candidate[: len(candidate) - len(word)]  # the indent or the line so far
        pieces = _cut_word(word, width - len(start), width)
        lines.append(start + pieces[0])
        lines.extend(pieces[1:-1])
        line = pieces[-1]
    return [*lines, line] if line else lines


def _block(command: ExternalCommand, width: int) -> list[Text]:
    label = Text(f"vehicle {command.vid}: not joined yet; start it with", style="bold yellow")
    folded = folded_command(command.argv, width)
    return [label, *(Text(line, no_wrap=True, overflow="crop") for line in folded)]


def _ids(vids: Sequence[int]) -> str:
    return ("vehicle " if len(vids) == 1 else "vehicles ") + ",".join(map(str, vids))


def _fill(
    title: list[Text], waiting: Waiting, fold: int, rows: int | None
) -> tuple[list[Text], bool]:
    """The panel's lines under ``title``; whether every pending vehicle's block is in."""
    lines = title[:rows] if rows is not None else list(title)
    pending = [c for c in waiting.commands if not c.joined]
    joined = [c.vid for c in waiting.commands if c.joined]
    tail = 1 if joined else 0  # the line of the vehicles joined
    complete = True
    for n, command in enumerate(pending):
        block = _block(command, fold)
        reserve = tail + (1 if n + 1 < len(pending) else 0)
        if rows is not None and len(lines) + len(block) + reserve > rows:
            note = f"{_ids([c.vid for c in pending[n:]])} not joined yet: see the file"
            lines.append(Text(note, style="bold yellow", no_wrap=True, overflow="crop"))
            complete = False
            break
        lines += block
    if joined:
        lines.append(Text(f"joined: {_ids(joined)}", style="green", no_wrap=True, overflow="crop"))
    return (lines if rows is None else lines[:rows]), complete


def waiting_part(waiting: Waiting, width: int | None, rows: int | None) -> Part:
    """The panel in ``width`` columns (None: no limit) and at most ``rows`` rows (None: no
    limit): a title naming the file, the block of each vehicle not joined yet, the vehicles
    joined. When the blocks do not all fit, the title leaves out the file; when they still do
    not, the blocks that fit, then a line pointing to the file."""
    fold = width if width is not None else 10**6
    short = "waiting for the vehicles started by hand: run each command below on its machine"
    full = f"{short} (all of them, one a line, are in {waiting.file})"

    def title(text: str) -> list[Text]:
        parts = textwrap.wrap(text, fold, break_on_hyphens=False) if width else [text]
        return [Text(part, style="bold", no_wrap=True, overflow="crop") for part in parts]

    lines, complete = _fill(title(full), waiting, fold, rows)
    if not complete:
        shorter, complete = _fill(title(short), waiting, fold, rows)
        lines = shorter if complete else lines
    return Part(Group(*lines), len(lines), width or 0)
