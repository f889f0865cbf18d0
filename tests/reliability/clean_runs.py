"""Live flights whose exact checks need a run on which the host did not stall.

On this shared 2-core machine a vehicle's host can stall without any attack (a deadline miss,
or a step that starts a whole period late): a neighbour is then fairly silent for more than
``t_c``, plans queued behind the stall are rejected STALE, the router drops what a stalled
receiver cannot take. Such a run says nothing about the exact figures (no detection, every own
plan delivered, every hostile payload rejected by reason). A check that finds the run stalled
raises :class:`HostStalled`; :func:`until_clean` flies the flight again, a bounded number of
times, and asserts exactly on the first clean run, failing when none was clean. How many runs
each flight took is recorded in a figure table (:mod:`tests.figures`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import pytest

from tests.figures import record

T = TypeVar("T")
CLEAN_TRIES = 3  # flights of one test at most, until one is clean
RERUN_TABLE = "Live flights re-run after a host stall (tests/reliability/clean_runs.py)"
RERUN_HEAD = ("flight", "runs", "why the earlier runs were re-flown")


class HostStalled(Exception):
    """The run's host stalled: its exact checks do not apply; fly it again."""


def stalled(period_s: float, summary: dict[str, Any], rows: Sequence[dict[str, Any]]) -> bool:
    """Whether some vehicle's host stalled during the run: a deadline miss, or a step that
    started a whole control period (``period_s``) late."""
    late = max((float(r["step_late_ms"]) for r in rows), default=0.0)
    return int(summary["deadline_misses"]) > 0 or late >= period_s * 1e3


def require_unstalled(
    period_s: float, summary: dict[str, Any], rows: Sequence[dict[str, Any]]
) -> None:
    """Raise :class:`HostStalled` when the run stalled (see :func:`stalled`)."""
    if stalled(period_s, summary, rows):
        late = max((float(r["step_late_ms"]) for r in rows), default=0.0)
        raise HostStalled(
            f"{summary['deadline_misses']} deadline misses, a step {late:.0f} ms late"
        )


def until_clean(name: str, folder: Path, fly: Callable[[Path], T], tries: int = CLEAN_TRIES) -> T:
    """``fly(folder / "run<i>")`` for i = 1.. until a run raises no :class:`HostStalled`,
    at most ``tries`` runs; returns the clean run's result, fails if none was clean."""
    reasons: list[str] = []
    for attempt in range(1, tries + 1):
        try:
            result = fly(folder / f"run{attempt}")
        except HostStalled as err:
            reasons.append(str(err))
            print(f"\n[{name}] run {attempt} stalled ({err}): flown again")
            continue
        record(RERUN_TABLE, RERUN_HEAD, (name, str(attempt), "; ".join(reasons) or "–"))
        return result
    record(RERUN_TABLE, RERUN_HEAD, (name, f"{tries}, none clean", "; ".join(reasons)))
    pytest.fail(f"{name}: the host stalled in all {tries} runs: {reasons}")
