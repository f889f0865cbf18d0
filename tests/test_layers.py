"""The packages' layering (tests/layers.py): the repository keeps it, and the check finds an
upward import or an import cycle however it is written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.layers import ROOT, check

HIGH = {"orchestrator/__init__.py": "", "orchestrator/cli.py": "def main() -> None: ...\n"}
"""A module the planted imports below reach up to."""


def _tree(root: Path, files: dict[str, str]) -> Path:
    """Packages ``bus``, ``agents``, ``orchestrator`` and ``bench`` under ``root``, with
    ``files`` (path -> source) written into them."""
    for package in ("bus", "agents", "orchestrator", "bench"):
        (root / package).mkdir(parents=True, exist_ok=True)
        (root / package / "__init__.py").write_text("")
    for path, source in {**HIGH, **files}.items():
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_text(source)
    return root


def test_the_repository_keeps_its_layers() -> None:
    assert check(ROOT) == []


@pytest.mark.parametrize(
    "source",
    [
        pytest.param("import orchestrator.cli\n", id="import"),
        pytest.param("from orchestrator import cli\n", id="from-import"),
        pytest.param("from orchestrator.cli import main\n", id="from-module-import"),
        pytest.param("def f() -> None:\n    from orchestrator.cli import main\n", id="in-function"),
        pytest.param(
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from orchestrator import cli\n",
            id="type-checking",
        ),
        pytest.param(
            "import importlib\ndef f() -> None:\n    importlib.import_module('orchestrator.cli')\n",
            id="import-module",
        ),
    ],
)
def test_an_upward_import_is_found_however_written(tmp_path: Path, source: str) -> None:
    root = _tree(tmp_path, {"agents/low.py": source})
    [problem] = check(root)
    assert problem.startswith(
        f"agents/low.py:{source.count(chr(10))}: agents.low imports orchestrator"
    )
    assert "an upward import" in problem


def test_a_relative_import_is_resolved(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "bus/sub/__init__.py": "",
            "bus/sub/words.py": "from .. import keys\nfrom . import names\n",
            "bus/sub/names.py": "",
            "bus/keys.py": "from .sub import words\n",
        },
    )
    assert check(root) == ["import cycle: bus.keys <-> bus.sub.words"]


def test_bench_may_import_every_layer_but_not_the_tests(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "bench/run.py": "import bus\nimport agents\nimport orchestrator.cli\n",
            "bench/uses_tests.py": "from tests import helpers\n",
        },
    )
    [problem] = check(root)
    assert problem.startswith("bench/uses_tests.py:1: bench.uses_tests imports tests")


def test_an_import_cycle_is_found(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "agents/a.py": "from agents import b\n",
            "agents/b.py": "def f() -> None:\n    import agents.c\n",
            "agents/c.py": "from agents.a import x\n",
            "agents/d.py": "import agents.a\n",  # imports the cycle, is not part of it
        },
    )
    assert check(root) == ["import cycle: agents.a <-> agents.b <-> agents.c"]


def test_the_command_fails_on_a_violation(tmp_path: Path) -> None:
    run = [sys.executable, "-m", "tests.layers"]
    clean = subprocess.run([*run, str(_tree(tmp_path / "clean", {}))], cwd=ROOT, check=False)
    assert clean.returncode == 0
    upward = _tree(tmp_path / "upward", {"bus/low.py": "import agents\n"})
    failed = subprocess.run(
        [*run, str(upward)], cwd=ROOT, check=False, capture_output=True, text=True
    )
    assert failed.returncode == 1
    assert failed.stdout.startswith("bus/low.py:1: bus.low imports agents, an upward import")
