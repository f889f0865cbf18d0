"""Fixtures of the tests that spawn processes (integration and reliability): ``tracker`` (one :class:`ProcessTracker` per test) and
``module_tracker`` (one per module, for runs shared by several tests). On teardown each kills,
by PID, whatever it spawned or found listed in a ``processes.json`` it watched, and asserts that
none of it is alive.

Also the grouping of the tests for pytest-xdist (see :func:`pytest_collection_modifyitems`) and
the figure tables of its workers (:mod:`tests.figures`), printed by the controller."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import pytest

from tests.figures import markdown_tables, merge, tables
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


def pytest_sessionfinish(session: pytest.Session) -> None:
    """A pytest-xdist worker hands its figure tables to the controller."""
    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:
        workeroutput["figures"] = tables()


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node: object, error: object) -> None:
    """The controller takes the figure tables of a worker that finished."""
    merge(getattr(node, "workeroutput", {}).get("figures", []))


def _shared_group(item: pytest.Item) -> str | None:
    """The xdist group of a test that shares one of this suite's fixtures wider than a test
    (a live fleet run, a baseline, a recording): the widest such fixture's, or None."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    sessions: list[str] = []
    module = False
    for name, defs in info.name2fixturedefs.items():
        fd = defs[-1]
        if not fd.baseid:  # pytest's own or a plugin's (tmp_path_factory...): not shared work
            continue
        if fd.scope in ("session", "package"):
            sessions.append(name)
        elif fd.scope in ("module", "class"):
            module = True
    if sessions:
        return "session:" + "+".join(sorted(sessions))
    if module:
        return item.nodeid.split("::", 1)[0]
    return None


@pytest.hookimpl(tryfirst=True)  # before pytest-xdist reads the groups
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``) a module- or
    session-scoped fixture would be built once per worker that runs one of its tests: a live
    fleet run twice. So the tests sharing such a fixture form one ``xdist_group`` (one worker,
    the fixture built once, as in a serial run); every other test is scheduled on its own."""
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        group = _shared_group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
