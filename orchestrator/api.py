"""The Python API: scenarios, simulated runs and the paper's three cases as numpy arrays.

::

    from orchestrator import api

    scenario = api.load("scenarios/paper_triangle.toml")
    run = api.simulate(scenario, algorithm="naive", faults=True, seed=1)
    run.positions          # (T, N, 2) m, world frame
    run.summary["min_distance"]
    cases = api.compare_cases(scenario)
    cases.verdicts         # {"fault-free": True, "algorithm 1": False, "algorithm 2": True}
    print(cases.table())

Every run is the deterministic simulated runner (:func:`orchestrator.sim.run_sim`, the vehicle
code of the live fleet on simulated time); the arrays are :class:`RunResult`'s (units, frames
and axes in :mod:`orchestrator.run_result`); :func:`load_run` reads any run folder
(``fleet sim``, ``fleet live``, a case of ``fleet compare``) back into one. See docs/api.md.
"""

from __future__ import annotations

import io
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.scenario import Algorithm, Scenario, load_scenario, parse_scenario
from orchestrator.compare import CASES, COMPARED_KEYS, case_scenarios, render_compare_table, slug
from orchestrator.pictures import write_pictures
from orchestrator.results import summarize
from orchestrator.run_folder import load_run
from orchestrator.run_result import RunResult, result_of_record
from orchestrator.sim import run_sim

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "CASES",
    "Algorithm",
    "Comparison",
    "RunResult",
    "Scenario",
    "build",
    "compare_cases",
    "distances_figure",
    "load",
    "load_run",
    "paths_figure",
    "simulate",
    "variant",
    "write_pictures",
]

ScenarioLike = Scenario | str | Path


def load(path: str | Path) -> Scenario:
    """The scenario of a TOML file (:class:`agents.scenario.ScenarioError` if invalid)."""
    return load_scenario(path)


def build(data: Mapping[str, Any]) -> Scenario:
    """A scenario from a dict in the TOML file's layout (``Scenario.to_dict`` gives one)."""
    return parse_scenario(data)


def variant(
    scenario: ScenarioLike,
    *,
    algorithm: Algorithm | str | None = None,
    faults: bool = True,
    seed: int | None = None,
) -> Scenario:
    """``scenario`` (or the file it names) flown with ``algorithm`` ("naive" = the paper's
    Algorithm 1, "reconfigurable" = Algorithm 2, "paper"; None: the scenario's), without its
    fault script when ``faults`` is False, with another ``seed`` when given."""
    sc = scenario if isinstance(scenario, Scenario) else load(scenario)
    if algorithm is not None:
        sc = sc.with_algorithm(algorithm)
    if not faults:
        sc = sc.without_faults()
    if seed is not None:
        sc = sc.with_seed(seed)
    return sc


def simulate(
    scenario: ScenarioLike,
    *,
    algorithm: Algorithm | str | None = None,
    faults: bool = True,
    seed: int | None = None,
) -> RunResult:
    """Fly :func:`variant` of ``scenario`` in simulated time; the same arguments give the same
    arrays and summary."""
    return result_of_record(
        run_sim(variant(scenario, algorithm=algorithm, faults=faults, seed=seed))
    )


@dataclass(frozen=True)
class Comparison(Mapping[str, RunResult]):
    """The paper's three cases (:data:`CASES`), label -> :class:`RunResult`, on identical
    conditions (:mod:`orchestrator.compare`)."""

    runs: dict[str, RunResult]
    d_min: float  # m

    def __getitem__(self, label: str) -> RunResult:
        return self.runs[label]

    def __iter__(self) -> Iterator[str]:
        return iter(self.runs)

    def __len__(self) -> int:
        return len(self.runs)

    @property
    def verdicts(self) -> dict[str, bool]:
        """Per case: every pair stayed at or above ``d_min`` (``compare.json``'s verdicts)."""
        return {label: run.safe for label, run in self.runs.items()}

    def as_dict(self) -> dict[str, Any]:
        """The comparison in ``compare.json``'s layout (without its ``plot`` entry)."""
        first = next(iter(self.runs.values())).scenario
        cases: dict[str, dict[str, Any]] = {}
        for label, run in self.runs.items():
            entry = {key: run.summary[key] for key in COMPARED_KEYS}
            entry.update(
                algorithm=run.summary["algorithm"], faults=run.summary["faults"], dir=slug(label)
            )
            cases[label] = entry
        return {
            "scenario": first.name,
            "seed": first.seed,
            "d_min": round(self.d_min, 6),
            "case_order": list(self.runs),
            "cases": cases,
            "verdicts": self.verdicts,
        }

    def table(self, width: int = 100) -> str:
        """The terminal table of ``fleet compare``, as plain text ``width`` columns wide."""
        from rich.console import Console

        buffer = io.StringIO()
        Console(file=buffer, width=width, color_system=None).print(
            render_compare_table(self.as_dict())
        )
        return buffer.getvalue()


def compare_cases(scenario: ScenarioLike, *, seed: int | None = None) -> Comparison:
    """Fly the paper's three cases of ``scenario`` (with ``seed`` when given) in simulated
    time: fault-free (Algorithm 2 without the faults), Algorithm 1 and Algorithm 2."""
    sc = variant(scenario, seed=seed)
    runs = {}
    for label, case in case_scenarios(sc).items():
        record = run_sim(case)
        runs[label] = result_of_record(record, summarize(record))
    return Comparison(runs, sc.safety.d_min)


def paths_figure(result: RunResult) -> Figure:
    """The x-y picture of a run (``paths.png``, :mod:`orchestrator.plot_paths`); matplotlib."""
    from orchestrator.plot_paths import paths_figure as figure

    return figure(result)


def distances_figure(result: RunResult) -> Figure:
    """The distance picture of a run (``distances.png``, :mod:`orchestrator.plot_timeline`)."""
    from orchestrator.plot_timeline import distances_figure as figure

    return figure(result)
