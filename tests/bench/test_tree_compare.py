"""bench.tree_compare: one tree against itself prints a ratio near 1 for every case."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import tree_compare

HERE = Path(__file__).resolve().parents[2]


def test_a_tree_against_itself(capsys: pytest.CaptureFixture[str]) -> None:
    assert tree_compare.main([str(HERE), "--rounds", "1", "--steps", "4"]) == 0
    out = capsys.readouterr().out
    assert "P1 H=20 N=2" in out and "P1 H=20 N=4" in out and "new / old" in out


def test_one_run_reports_every_case() -> None:
    result = tree_compare.run_tree(HERE, 3, ["P1:20:2", "P3:20:2"])
    assert set(result) == {"P1 H=20 N=2", "P3 H=20 N=2"}
    assert all(v["step"] > v["solve"] > 0.0 for v in result.values())
