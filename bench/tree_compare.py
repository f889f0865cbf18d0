"""The controller step of two source trees side by side: ``python -m bench.tree_compare OLD``.

Runs the controller bench (:mod:`bench.controller`, the real per-step path) for the given cases
in the tree ``OLD`` (a checkout of an earlier commit, e.g. made with ``git worktree add``) and
in this tree, alternately, ``--rounds`` times each, every run in a fresh interpreter with that
tree first on ``sys.path``; prints the median over the rounds of each run's median step (ms)
and the ratio new / old. Alternating makes a shared machine's slow hours fall on both trees.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from rich.console import Console
from rich.table import Table

from bench.stats import median

HERE = Path(__file__).resolve().parent.parent
CASES = ("P1:20:2", "P1:20:4")

_CHILD = """
import json, sys
from bench.controller import Case, run_controller_bench
from bench.stats import median
cases = [Case(p, int(h), int(n)) for p, h, n in (c.split(":") for c in sys.argv[2:])]
out = {}
for r in run_controller_bench(cases, int(sys.argv[1]), reference=False):
    out[r.case.label] = {"step": median(r.step_s), "solve": median(r.solve_s)}
print(json.dumps(out))
"""


def run_tree(tree: Path, steps: int, cases: Sequence[str]) -> dict[str, dict[str, float]]:
    """One bench run in ``tree``: per case label, the median step and solve time (s)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(steps), *cases],
        cwd=tree,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    result: dict[str, dict[str, float]] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.tree_compare", description=__doc__)
    p.add_argument("old", type=Path, help="the earlier tree (a checkout)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--case", action="append", help="PROBLEM:H:N (default P1:20:2, P1:20:4)")
    args = p.parse_args(argv)
    cases = args.case or list(CASES)
    runs: dict[str, list[dict[str, dict[str, float]]]] = {"old": [], "new": []}
    for _ in range(args.rounds):
        runs["old"].append(run_tree(args.old.resolve(), args.steps, cases))
        runs["new"].append(run_tree(HERE, args.steps, cases))
    table = Table(title=f"controller step, {args.rounds} alternating runs per tree")
    for column in ("case", "old step ms", "new step ms", "new / old", "old solve", "new solve"):
        table.add_column(column, justify="left" if column == "case" else "right")
    for label in runs["new"][0]:
        old = median([r[label]["step"] for r in runs["old"]]) * 1e3
        new = median([r[label]["step"] for r in runs["new"]]) * 1e3
        old_solve = median([r[label]["solve"] for r in runs["old"]]) * 1e3
        new_solve = median([r[label]["solve"] for r in runs["new"]]) * 1e3
        table.add_row(
            label,
            f"{old:.3f}",
            f"{new:.3f}",
            f"{new / old:.2f}",
            f"{old_solve:.3f}",
            f"{new_solve:.3f}",
        )
    Console().print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
