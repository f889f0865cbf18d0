"""examples/quickstart.py, run as a user runs it: the paper's three verdicts through the API."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_quickstart_reproduces_the_papers_verdicts(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "quickstart.py"), "--out", str(tmp_path)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    verdicts = dict(
        line.removeprefix("verdict ").split(": ", 1)[0:2]
        for line in done.stdout.splitlines()
        if line.startswith("verdict ")
    )
    assert {case: v.split()[0] for case, v in verdicts.items()} == {
        "fault-free": "safe",
        "algorithm 1": "VIOLATED",
        "algorithm 2": "safe",
    }
    assert "3.673" in done.stdout  # Algorithm 1's minimum distance, as in the README's table
    for case in ("fault-free", "algorithm-1", "algorithm-2"):
        assert (tmp_path / case / "paths.png").is_file()
