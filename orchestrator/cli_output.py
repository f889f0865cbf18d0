"""What the ``fleet`` subcommands share: exit codes, the one-line error, the scenario variant
of the run options and the terminal summary of a run (``docs/orchestrator.md``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.text import Text

from agents.scenario import Algorithm, Scenario
from orchestrator import cli_types

__all__ = [
    "DEFAULT_FOLDER",
    "EXIT_CODES_HELP",
    "EXIT_INTERRUPTED",
    "EXIT_INVALID",
    "EXIT_IO",
    "EXIT_OK",
    "EXIT_VIOLATION",
    "RecordFlag",
    "add_fail_on_violation",
    "configure_run",
    "error",
    "linked_violation",
    "print_summary",
    "sim_variant",
    "violation_exit",
]

EXIT_OK = 0
EXIT_IO = 1
EXIT_VIOLATION = 1  # with --fail-on-violation: a linked pair went below d_min
EXIT_INVALID = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT

DEFAULT_FOLDER = "runs/%s/<scenario name>/<time>, a new one per run, and .../latest"

EXIT_CODES_HELP = """exit codes:
  0    the run completed, whatever its safety verdict (see --fail-on-violation)
  1    a linked pair went below d_min (with --fail-on-violation); a result cannot be
       written; a live run cannot start
  2    an invalid scenario or usage (one 'error:' line on stderr)
  130  interrupted (128 + the signal's number)"""
"""The exit codes, as every ``--help`` shows them (``docs/orchestrator.md``)."""


def error(message: str) -> None:
    """The one ``error:`` line of a refused command, on stderr."""
    print(f"error: {message}", file=sys.stderr)


def _fmt(value: float | None, unit: str = "m") -> str:
    return "–" if value is None else f"{value:.3f} {unit}"


class RecordFlag(argparse.Action):
    """``--record``: a flag refused while parsing when the ``mcap`` package is missing (the
    ``record`` extra), so that no run starts that cannot write its recording."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=False, **kwargs)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        from orchestrator.recording import mcap_missing

        problem = mcap_missing()
        if problem is not None:
            parser.error(problem)
        setattr(namespace, self.dest, True)


def configure_run(p: argparse.ArgumentParser, *, kind: str = "sim") -> None:
    """The options of a run (``sim``, ``live``): scenario, algorithm, faults, seed (simulated
    runs only: live processes are not seeded), folder, recording, ``--fail-on-violation``."""
    p.add_argument("scenario", type=Path, help="scenario TOML file")
    p.add_argument(
        "--algorithm",
        choices=[a.value for a in Algorithm],
        help="override the scenario's algorithm (naive = paper Alg. 1, reconfigurable = Alg. 2,"
        " paper = Problem 3 exactly as the paper writes it)",
    )
    p.add_argument("--no-faults", action="store_true", help="drop the fault script")
    if kind == "sim":
        p.add_argument("--seed", type=cli_types.seed, help="override the scenario's seed")
    p.add_argument("--out", type=Path, help=f"run folder (default: {DEFAULT_FOLDER % kind})")
    p.add_argument(
        "--record",
        action=RecordFlag,
        help="also write recording.mcap in the run folder (Foxglove, PlotJuggler; needs the"
        " mcap package: pip install '.[record]'; docs/recording.md)",
    )
    add_no_pictures(p)
    add_fail_on_violation(p, "the run")


def add_no_pictures(p: argparse.ArgumentParser) -> None:
    """``--no-pictures``: skip ``paths.png`` and ``distances.png`` (``fleet plot`` draws them
    later from the folder); for scripts that only read the result files."""
    p.add_argument(
        "--no-pictures",
        action="store_true",
        help="do not draw paths.png and distances.png (fleet plot RUN_DIR draws them later)",
    )


def add_fail_on_violation(p: argparse.ArgumentParser, what: str) -> None:
    """``--fail-on-violation``: exit 1 when ``what`` brought a linked pair below d_min."""
    p.add_argument(
        "--fail-on-violation",
        action="store_true",
        help=f"exit 1 when a linked pair came below d_min in {what} (for CI scripts)",
    )


def violation_exit(args: argparse.Namespace, violated: list[str]) -> int:
    """The exit code of a finished command: :data:`EXIT_VIOLATION` when ``--fail-on-violation``
    was given and ``violated`` (what went below d_min) is not empty, after saying so."""
    if getattr(args, "fail_on_violation", False) and violated:
        error("--fail-on-violation: a linked pair came below d_min in " + ", ".join(violated))
        return EXIT_VIOLATION
    return EXIT_OK


def linked_violation(summary: dict[str, Any]) -> bool:
    """Whether the run of ``summary`` brought a linked pair below its ``d_min``."""
    linked = summary.get("min_distance_linked")
    return linked is not None and linked < summary["d_min"]


def sim_variant(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """``scenario`` with the options ``--algorithm``, ``--no-faults`` and ``--seed`` applied."""
    if args.algorithm is not None:
        scenario = scenario.with_algorithm(args.algorithm)
    if args.no_faults:
        scenario = scenario.without_faults()
    if getattr(args, "seed", None) is not None:
        scenario = scenario.with_seed(args.seed)
    return scenario


def print_summary(console: Console, summary: dict[str, Any], out: Path) -> None:
    """A run's summary on the terminal: verdict, formation error, detections, QP failures."""
    d_min = summary["d_min"]
    min_distance = summary["min_distance"]
    safe = min_distance is not None and min_distance >= d_min
    verdict = (
        "no verdict: nothing flown" if min_distance is None else ("safe" if safe else "VIOLATED")
    )
    faults = "with faults" if summary["faults"] else "no faults"
    cut = summary.get("interrupted")
    steps = f"{cut['steps_flown']} of {cut['of_steps']}" if cut else f"{summary['steps']}"
    console.print(
        Text.assemble(
            (summary["scenario"], "bold"),
            f"  {summary['algorithm']}, {faults}, seed {summary['seed']},"
            f" {steps} steps of {summary['dt']:g} s",
        )
    )
    console.print(
        Text.assemble(
            "min distance ",
            (_fmt(min_distance), "bold green" if safe else "bold red"),
            f" (d_min {d_min:g} m, {verdict}), ",
            f"steps below d_min: {summary['steps_below_d_min']}",
        )
    )
    console.print(
        f"formation error: RMS {_fmt(summary['formation_error_rms'])},"
        f" final {_fmt(summary['formation_error_final'])}"
    )
    groups: dict[tuple[int, float], list[str]] = {}
    for d in summary["detections"]:
        who = f"{d['vehicle']} (own)" if d["vehicle"] == d["suspect"] else f"{d['vehicle']}"
        seen = f"in {d['latency_s']:.2f} s" if d["latency_s"] is not None else "missed"
        if d["latency_s"] is None and not d.get("expected", True):
            lasted = d["restored_at"] - d["injected_at"]
            seen = f"not expected (restored after {lasted:.2f} s, within T_c + dt)"
        groups.setdefault((d["suspect"], d["injected_at"]), []).append(f"{who} {seen}")
    for (suspect, at), parts in groups.items():
        console.print(f"fault of {suspect} at {at:g} s detected by: " + ", ".join(parts))
    console.print(
        f"QP failures {summary['qp_failures']}, fallback steps {summary['fallback_steps']}"
    )
    console.print(f"results: {out}")
