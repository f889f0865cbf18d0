"""The re-run of stalled live flights (``tests/reliability/clean_runs.py``), without a fleet."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.reliability import clean_runs
from tests.reliability.clean_runs import HostStalled, require_unstalled, stalled, until_clean


@pytest.fixture
def recorded(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, ...]]:
    """The rows :func:`until_clean` records (kept out of the session's figure tables)."""
    rows: list[tuple[str, ...]] = []
    monkeypatch.setattr(clean_runs, "record", lambda _t, _h, row: rows.append(tuple(row)))
    return rows


def test_a_deadline_miss_or_a_step_a_period_late_is_a_stall() -> None:
    rows = [{"step_late_ms": 12.0}, {"step_late_ms": 99.9}]
    assert not stalled(0.1, {"deadline_misses": 0}, rows)
    assert stalled(0.1, {"deadline_misses": 1}, rows)
    assert stalled(0.1, {"deadline_misses": 0}, [*rows, {"step_late_ms": 100.0}])
    with pytest.raises(HostStalled, match="1 deadline misses"):
        require_unstalled(0.1, {"deadline_misses": 1}, rows)


def test_stalled_runs_are_flown_again_into_new_folders_and_recorded(
    tmp_path: Path, recorded: list[tuple[str, ...]]
) -> None:
    folders: list[Path] = []

    def fly(out: Path) -> str:
        folders.append(out)
        if len(folders) < 3:
            raise HostStalled(f"stall {len(folders)}")
        return "clean"

    assert until_clean("flaky host", tmp_path, fly) == "clean"
    assert folders == [tmp_path / "run1", tmp_path / "run2", tmp_path / "run3"]
    assert recorded == [("flaky host", "3", "stall 1; stall 2")]


def test_no_clean_run_fails_and_a_real_failure_is_not_retried(
    tmp_path: Path, recorded: list[tuple[str, ...]]
) -> None:
    runs: list[Path] = []

    def always_stalled(out: Path) -> None:
        runs.append(out)
        raise HostStalled("busy")

    with pytest.raises(pytest.fail.Exception, match="all 3 runs"):
        until_clean("busy host", tmp_path, always_stalled)
    assert len(runs) == 3
    assert recorded == [("busy host", "3, none clean", "busy; busy; busy")]

    def wrong(out: Path) -> None:
        runs.append(out)
        raise AssertionError("a real failure")

    with pytest.raises(AssertionError, match="a real failure"):
        until_clean("wrong", tmp_path, wrong)
    assert len(runs) == 4
