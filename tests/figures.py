"""Figure tables the tests measure as they run, printed after the run (``-s`` not needed):
a test calls :func:`record`; the ``pytest_terminal_summary`` hook of ``tests/conftest.py``
prints every table at the end of the session (under pytest-xdist each worker hands its tables
to the controller, :func:`tables` and :func:`merge`)."""

from __future__ import annotations

from collections.abc import Sequence

_TABLES: dict[str, tuple[tuple[str, ...], list[tuple[str, ...]]]] = {}


def record(title: str, head: Sequence[str], row: Sequence[str]) -> None:
    """Add ``row`` to the table ``title`` (columns ``head``)."""
    table = _TABLES.setdefault(title, (tuple(head), []))
    if table[0] != tuple(head):
        raise ValueError(f"table {title!r}: columns {tuple(head)} differ from {table[0]}")
    table[1].append(tuple(row))


def markdown_tables() -> list[str]:
    """Every recorded table as Markdown lines, under its title."""
    out: list[str] = []
    for title, (head, rows) in _TABLES.items():
        out += ["", title, "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def tables() -> list[tuple[str, list[str], list[list[str]]]]:
    """Every recorded table as plain lists (title, columns, rows), to hand between processes."""
    return [(title, list(head), [list(r) for r in rows]) for title, (head, rows) in _TABLES.items()]


def merge(recorded: list[tuple[str, list[str], list[list[str]]]]) -> None:
    """Add the tables another process recorded (:func:`tables`) to this one's."""
    for title, head, rows in recorded:
        for row in rows:
            record(title, head, row)
