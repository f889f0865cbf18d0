"""The opt-in CPU profile of a vehicle process (agents/profiling.py)."""

from __future__ import annotations

import json
import pstats
import sys
import threading
from pathlib import Path

import pytest

from agents.profiling import ENV_VAR, ThreadProfiles, from_env


def _work() -> int:
    return sum(i * i for i in range(20_000))


def test_off_unless_the_env_var_is_set(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert from_env() is None
    monkeypatch.setenv(ENV_VAR, "")
    assert from_env() is None


def test_profiles_every_thread_started_after_start(tmp_path: Path) -> None:
    profiles = ThreadProfiles()
    profiles.start()
    try:
        worker = threading.Thread(target=_work, name="worker")
        worker.start()
        worker.join()
        _work()
    finally:
        written = profiles.dump(tmp_path, 7)
    assert sys.getprofile() is None  # the calling thread's profiler is off again
    names = {p.name for p in written}
    assert "vehicle-7-threads.json" in names
    worker_file = next(p for p in written if p.name.endswith("-worker.prof"))
    main_file = next(p for p in written if p.name.endswith("-MainThread.prof"))
    for path in (worker_file, main_file):
        stats = pstats.Stats(str(path))
        assert any(func == "_work" for (_f, _l, func) in stats.stats)  # type: ignore[attr-defined]
    threads = json.loads((tmp_path / "vehicle-7-threads.json").read_text())
    assert all({"tid", "comm", "name", "cpu_s"} <= set(t) for t in threads)
    assert any(t["name"] == "MainThread" for t in threads)


def test_dump_without_start_writes_nothing(tmp_path: Path) -> None:
    assert ThreadProfiles().dump(tmp_path / "out", 1) == []
    assert not (tmp_path / "out").exists()
