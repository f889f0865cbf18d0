"""The controller benchmark's decomposition on tiny sizes: what it flies and how it splits a
step. Only structure and correctness are asserted, never a timing."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # ``bench`` is not an installed package; run from anywhere
    sys.path.insert(0, str(ROOT))

from bench import controller as bc  # noqa: E402


@pytest.mark.parametrize("problem", ["P1", "P3"])
def test_the_node_solves_the_intended_problem_on_every_step(problem: str) -> None:
    case = bc.Case(problem, 10, 3)
    r = bc.run_case(case, 8)
    assert r.problems == {problem: 8}, r.problems
    assert r.piqp_solved == r.ref_solved == 8 and r.replay_mismatches == 0
    assert len(r.gaps) == 8 and r.max_gap < 1e-6


def test_the_step_splits_into_solve_and_overhead() -> None:
    r = bc.run_case(bc.Case("P3", 8, 2), 6, reference=False)
    n = 6 - r.warmup
    assert len(r.step_s) == len(r.solve_s) == len(r.piqp_update_s) == len(r.controller_s) == n
    assert r.ref_s == [] and r.gaps == []
    for step, solve, upd, py, node, over in zip(
        r.step_s, r.solve_s, r.piqp_update_s, r.python_s, r.node_s, r.overhead_s, strict=True
    ):
        assert over == pytest.approx(step - solve)
        assert over == pytest.approx(upd + py + node)  # PIQP update + controller Python + node
    assert len(r.overhead_ratios) == n


def test_interleaved_reference_checks_the_same_problems() -> None:
    r = bc.run_case(bc.Case("P3", 8, 2), 5, interleaved=True)
    assert r.piqp_solved == r.ref_solved == 5 and len(r.gaps) == 5 and r.max_gap < 1e-6
    assert len(r.ref_s) == 5 - r.warmup


def test_the_generated_scenario() -> None:
    sc = bc.case_scenario(bc.Case("P1", 30, 4))
    assert sc.timing.horizon == 30 and sc.faults == ()
    assert sc.neighbours(bc.ME) == (2, 3, 4, 5)
    assert all(len(sc.neighbours(v)) >= 2 for v in sc.vehicle_ids)
    with pytest.raises(ValueError, match="two neighbours"):
        bc.case_scenario(bc.Case("P1", 20, 1))
