"""The paper's three cases through the Python API (docs/api.md): fault-free, Algorithm 1 and
Algorithm 2 on identical conditions, the verdicts, the table, and a few arrays.

    .venv/bin/python examples/quickstart.py [SCENARIO] [--out DIR]

Prints the comparison table, one verdict line per case (``verdict <case>: safe|VIOLATED``) and,
with ``--out``, writes each case's pictures (``paths.png``, ``distances.png``) into DIR/<case>.
Exit code 0 when the paper's result holds: the fault-free case and Algorithm 2 keep ``d_min``,
Algorithm 1 does not.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from orchestrator import api

ROOT = Path(__file__).resolve().parents[1]
EXPECTED = {"fault-free": True, "algorithm 1": False, "algorithm 2": True}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=ROOT / "scenarios" / "paper_triangle.toml")
    parser.add_argument("--out", type=Path, help="write each case's pictures into OUT/<case>")
    args = parser.parse_args()

    scenario = api.load(args.scenario)
    cases = api.compare_cases(scenario)
    print(cases.table())

    for label, run in cases.items():
        closest = np.unravel_index(np.argmin(run.distances), run.distances.shape)
        k, p = int(closest[0]), int(closest[1])
        i, j = run.pairs[p]
        print(
            f"verdict {label}: {'safe' if run.safe else 'VIOLATED'}"
            f" (closest {i}-{j}: {run.distances[k, p]:.3f} m at t = {run.times[k]:.1f} s,"
            f" d_min {run.d_min:g} m)"
        )

    naive = cases["algorithm 1"]
    faulty = naive.index(2)
    detected = int(np.argmax(naive.modes[:, faulty] == "faulty"))
    print(
        f"algorithm 1: vehicle 2 reports mode 'faulty' from t = {naive.times[detected]:.1f} s;"
        f" its input then is {naive.inputs[detected, faulty].round(3).tolist()} m/s^2"
    )

    if args.out is not None:
        for label, run in cases.items():
            api.write_pictures(run, args.out / label.replace(" ", "-"))
        print(f"pictures: {args.out}")

    return 0 if cases.verdicts == EXPECTED else 1


if __name__ == "__main__":
    sys.exit(main())
