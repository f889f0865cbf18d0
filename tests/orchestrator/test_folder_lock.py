"""Tests of the output folder lock (orchestrator/folder_lock.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.folder_lock import LOCK_FILE, FolderInUse, locked_folder

REPO = Path(__file__).resolve().parents[2]


def test_a_held_folder_is_refused_naming_it(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with locked_folder(out) as lock:
        assert lock == out / LOCK_FILE
        assert lock.read_text().strip() == str(os.getpid())
        match = f"{out}: output folder in use.*pid {os.getpid()}"
        with pytest.raises(FolderInUse, match=match), locked_folder(out):
            pass
        # another process is refused as well
        code = (
            "import sys; from pathlib import Path; "
            "from orchestrator.folder_lock import FolderInUse, locked_folder\n"
            "try:\n    with locked_folder(Path(sys.argv[1])): sys.exit(0)\n"
            "except FolderInUse: sys.exit(7)"
        )
        other = subprocess.run([sys.executable, "-c", code, str(out)], cwd=REPO, timeout=60)
        assert other.returncode == 7
    with locked_folder(out):  # free again
        pass
