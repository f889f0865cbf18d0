"""Fixtures of the tests that spawn processes (integration and reliability): ``tracker`` (one :class:`ProcessTracker` per test) and
``module_tracker`` (one per module, for runs shared by several tests). On teardown each kills,
by PID, whatever it spawned or found listed in a ``processes.json`` it watched, and asserts that
none of it is alive."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import pytest

from tests.figures import markdown_tables
from tests.integration.procs import ProcessTracker


@contextlib.contextmanager
def _tracking() -> Iterator[ProcessTracker]:
    tracker = ProcessTracker()
    try:
        yield tracker
    finally:
        tracker.cleanup()


@pytest.fixture
def tracker() -> Iterator[ProcessTracker]:
    with _tracking() as t:
        yield t


@pytest.fixture(scope="module")
def module_tracker() -> Iterator[ProcessTracker]:
    with _tracking() as t:
        yield t


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """The figure tables the tests recorded (:mod:`tests.figures`)."""
    lines = markdown_tables()
    if lines:
        terminalreporter.section("measured figures")
        for line in lines:
            terminalreporter.write_line(line)
