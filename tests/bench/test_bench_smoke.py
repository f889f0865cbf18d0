"""Smoke test of the benchmark: the quick mode's functions on tiny sizes.

Only correctness is asserted (table shapes, PIQP agreeing with the reference solver); never a
timing.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # ``bench`` is not an installed package; run from anywhere
    sys.path.insert(0, str(ROOT))

from agents.qp_problem import QpProblem  # noqa: E402
from bench import __main__ as bench_main  # noqa: E402
from bench import controller as bc  # noqa: E402
from bench import sim_throughput as st  # noqa: E402
from bench import solvers as bs  # noqa: E402
from bench.__main__ import main  # noqa: E402
from bench.qp_reference import relative_gap, solve_reference  # noqa: E402

GAP = 1e-6


def test_reference_solves_a_known_qp() -> None:
    # min 0.5 (z0^2 + z1^2) - z0 - z1  s.t.  z0 + z1 = 1, z0 - z1 >= 0.5, z1 >= 0, z0 <= inf
    # optimum on the equality line with z0 - z1 = 0.5: z = (0.75, 0.25), f = 0.3125 - 1
    m = QpProblem(
        P=sp.csc_matrix(np.eye(2)),
        c=np.array([-1.0, -1.0]),
        A=sp.csc_matrix(np.array([[1.0, 1.0]])),
        b=np.array([1.0]),
        G=sp.csc_matrix(np.array([[1.0, -1.0], [1.0, 0.0]])),
        h_l=np.array([0.5, -1e9]),  # the second row cannot bind (beyond the reference's infinity)
        h_u=np.array([np.inf, np.inf]),
        x_l=np.array([-np.inf, 0.0]),
        x_u=np.array([np.inf, np.inf]),
    )
    res = solve_reference(m)
    assert res.solved, res.status
    np.testing.assert_allclose(res.x, [0.75, 0.25], atol=1e-6)
    assert relative_gap(res.objective, 0.3125 - 1.0) < 1e-7
    assert m.objective(np.array([0.75, 0.25])) == pytest.approx(-0.6875)


def test_controller_bench_tiny() -> None:
    cases = [bc.Case(p, 8, n) for p in ("P1", "P3") for n in (2, 3)]
    results = bc.run_controller_bench(cases, steps=6)
    rows = bc.table_rows(results)
    assert len(rows) == len(cases)
    assert [(r[1], r[2]) for r in rows] == [("8", "2"), ("8", "3")] * 2
    assert [r[0].split()[:2] for r in rows] == [["Problem", "1"]] * 2 + [["Problem", "3"]] * 2
    assert bc.controller_table(results).row_count == len(cases)
    for r in results:
        assert len(r.step_s) == len(r.piqp_solve_s) == len(r.ref_s) == 6 - r.warmup
        assert r.piqp_solved == r.ref_solved == 6, r.statuses
        assert len(r.gaps) == 6
        assert r.max_gap < GAP, (r.case, r.gaps)


def test_sim_bench_tiny() -> None:
    cases = st.run_sim_bench(st.paper_cases(duration=1.2), runs=1, baseline_repeats=1)
    rows = st.table_rows(cases)
    assert [r[0] for r in rows] == [
        "fault-free",
        "fault, Algorithm 1",
        "fault, Algorithm 2",
        "paper comparison (sum of 3)",
    ]
    assert [r[1] for r in rows] == ["36", "36", "36", "108"]
    assert st.sim_table(cases).row_count == 4
    assert all(sum(c.problems.values()) == 36 for c in cases)


def test_main_runs(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    # What is checked here is the wiring of the sections, so they run on short flights: the
    # solver section records 20 steps, not the scenario's 120 (test_solvers.py checks the
    # comparison on such a recording), the sim section flies 1.2 s (as test_sim_bench_tiny)
    monkeypatch.setattr(bs, "paper_recording", functools.partial(bs.paper_recording, steps=20))
    monkeypatch.setattr(bench_main, "paper_cases", functools.partial(st.paper_cases, duration=1.2))
    assert main(["--quick", "--steps", "3", "--runs", "1", "--only", "controller,sim,solvers"]) == 0
    out = capsys.readouterr().out
    needles = ("1. Per-step controller QP", "2. Solver comparison", "3. Simulated-time runner")
    for needle in ("Machine", "piqp", *needles):
        assert needle in out
    assert [out.index(n) for n in needles] == sorted(out.index(n) for n in needles)  # in order
    assert "agrees" in out


def test_an_unknown_section_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--only", "controller,warp"])
    assert "warp" in capsys.readouterr().err
