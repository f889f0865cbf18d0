"""Fixtures shared by the live reliability modules."""

from __future__ import annotations

from typing import Any

import pytest

from tests.reliability.hostile_checks import baseline_run


@pytest.fixture(scope="session")
def live_baseline(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One clean fault-free live run of ``paper_triangle`` (:func:`baseline_run`, ``--insecure``
    as the attacks need), the reference that the hostile-payload and spoofing modules compare
    deadline misses and accepted plans with. A run of the same scenario on the same machine
    serves them all, so it is flown once per session (the root conftest keeps its users on one
    pytest-xdist worker)."""
    return baseline_run(tmp_path_factory.mktemp("baseline"), insecure=True)
