"""Tests for the campaign tables (orchestrator/campaign_tables.py): both fit 100 columns, no cell
cut or wrapped, and every figure shown is the report's."""

from __future__ import annotations

import copy
import io
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from fractions import Fraction
from typing import Any

from rich.console import Console
from rich.measure import Measurement
from rich.table import Table

from orchestrator.campaign_tables import (
    TABLE_WIDTH,
    fmt_m,
    rate_cell,
    render_campaign_table,
    render_family_table,
)
from tests.orchestrator.campaign_reports import family_report_of, triangle_report

WIDTH = 100


def rendered(table: Table) -> list[str]:
    """``table`` as a console of ``WIDTH`` columns prints it, line by line."""
    console = Console(width=WIDTH, record=True, file=io.StringIO())
    console.print(table)
    lines = console.export_text().splitlines()
    assert Measurement.get(console, console.options, table).maximum <= WIDTH
    assert max(len(line) for line in lines) <= WIDTH
    assert not any("…" in line for line in lines)
    return lines


def row_pattern(cells: Sequence[str]) -> re.Pattern[str]:
    """A line holding exactly ``cells``, in order, between the column rules."""
    return re.compile(r"^\s*" + r"\s*│\s*".join(re.escape(c) for c in cells) + r"\s*$")


def assert_rows(lines: list[str], rows: Iterator[list[str]]) -> int:
    """Each expected row on a line of its own, in order; returns how many."""
    at = 0
    count = 0
    for cells in rows:
        pattern = row_pattern(cells)
        found = next((n for n in range(at, len(lines)) if pattern.match(lines[n])), None)
        assert found is not None, f"row {cells} not shown after line {at}:\n" + "\n".join(lines)
        at = found + 1
        count += 1
    return count


def rate(cell: Mapping[str, Any], runs: int) -> str:
    """The rate in % rounded down to 0.1 (only no failure is 100.0 %), and the count."""
    free = cell["collision_free"]
    return f"{math.floor(Fraction(1000 * free, runs)) / 10:.1f} % ({free}/{runs})"


def m3(value: float | None) -> str:
    """A distance in mm, rounded down (a distance below d_min never shows as d_min)."""
    return "–" if value is None else f"{math.floor(Fraction(repr(value)) * 1000) / 1000:.3f}"


def m2(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def plural(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def triangle_rows(report: Mapping[str, Any]) -> Iterator[list[str]]:
    summary = report["summary"]
    groups = [(f"delay {g['delay_steps']}", g) for g in summary["by_delay"]]
    for name, group in [*groups, ("all", summary["all"])]:
        yield [name, plural(group["runs"], "run"), "", "", "", "", ""]
        for short, label in (("Alg. 1", "algorithm 1"), ("Alg. 2", "algorithm 2")):
            c = group[label]
            yield [
                short,
                rate(c, group["runs"]),
                m3(c["min_distance_min"]),
                m2(c["formation_error_rms_mean"]),
                f"{m2(c['detection_latency_mean'])} / {m2(c['detection_latency_max'])}",
                f"{c['false_alarms']} ({c['runs_with_false_alarms']})",
                f"{c['qp_failures']} / {c['fallback_steps']}",
            ]


def family_rows(report: Mapping[str, Any]) -> Iterator[list[str]]:
    summary = report["summary"]
    groups = [(g["family"], g) for g in summary["by_family"]]
    for name, group in [*groups, ("all", summary["all"])]:
        yield [name, plural(group["draws"], "draw"), "", "", "", ""]
        for label in ("fault-free", "algorithm 1", "paper", "algorithm 2"):
            c = group[label]
            if not c["runs"]:
                continue
            yield [
                label,
                rate(c, c["runs"]),
                m3(c["min_distance_linked_min"]),
                f"{c['qp_failures']} / {c['fallback_steps']}",
                m2(c["formation_error_rms_mean"]),
                f"{m2(c['formation_error_final_mean'])} / {m2(c['formation_error_final_max'])}",
            ]


def test_the_triangle_table_fits_100_columns_and_shows_the_reports_figures() -> None:
    report = triangle_report(8)
    lines = rendered(render_campaign_table(report))
    groups = len(report["summary"]["by_delay"]) + 1
    assert assert_rows(lines, triangle_rows(report)) == 3 * groups
    text = "\n".join(lines)
    assert "missed in all runs: Alg. 1 0, Alg. 2 0" in " ".join(text.split())
    assert "Alg. 1 / 2: Algorithm 1 / 2" in text  # the legend of the abbreviations


def test_the_family_table_fits_100_columns_and_shows_the_reports_figures() -> None:
    report = family_report_of(10, first=4)
    lines = rendered(render_family_table(report))
    families = report["summary"]["by_family"]
    assert len(families) >= 3
    shown = assert_rows(lines, family_rows(report))
    assert shown == sum(1 + sum(1 for k, v in g.items() if isinstance(v, dict) and v["runs"])
                        for g in [*families, report["summary"]["all"]])  # fmt: skip
    assert report["summary"]["all"]["paper"]["errors"] == 1


def _widest(report: dict[str, Any], groups: list[Mapping[str, Any]], labels: Sequence[str]) -> None:
    """Every group of ``report`` at the largest figures :data:`TABLE_WIDTH` promises."""
    for group in groups:
        for key in ("runs", "draws"):
            if key in group:
                group[key] = 9999
        for label in labels:
            cell = group[label]
            cell.update(runs=9999, collision_free=9998, qp_failures=99999, fallback_steps=99999)
            for key in ("false_alarms",):
                cell[key] = 99999
            for key in ("runs_with_false_alarms",):
                if key in cell:
                    cell[key] = 9999
            for key in ("min_distance_min", "min_distance_linked_min"):
                if key in cell:
                    cell[key] = 0.001
            for key in ("formation_error_rms_mean", "formation_error_final_mean"):
                if key in cell:
                    cell[key] = 99.99
            cell["formation_error_final_max"] = 99.99
            cell["detection_latency_mean"] = cell["detection_latency_max"] = 9.99


def test_both_tables_fit_at_the_largest_figures_they_promise() -> None:
    assert TABLE_WIDTH == WIDTH
    triangle = copy.deepcopy(triangle_report(4))
    triangle["run_count"] = 9999
    summary = triangle["summary"]
    summary["by_delay"][0]["delay_steps"] = 10
    _widest(triangle, [*summary["by_delay"], summary["all"]], ("algorithm 1", "algorithm 2"))
    lines = rendered(render_campaign_table(triangle))
    assert assert_rows(lines, triangle_rows(triangle)) > 0
    assert "99.9 % (9998/9999)" in "\n".join(lines)  # not 100.0 %: one run failed

    families = copy.deepcopy(family_report_of(4, first=4))
    families["run_count"] = 9999
    summary = families["summary"]
    summary["by_family"][0]["family"] = "recovery-mid-manoeuvre"  # the longest name
    cases = ("fault-free", "algorithm 1", "paper", "algorithm 2")
    _widest(families, [*summary["by_family"], summary["all"]], cases)
    assert assert_rows(rendered(render_family_table(families)), family_rows(families)) > 0


def test_rates_and_distances_are_rounded_towards_the_failure() -> None:
    assert fmt_m(3.9996) == "3.999" and fmt_m(4.1) == "4.100" and fmt_m(None) == "–"
    assert str(rate_cell({"collision_free": 1999}, 2000)) == " 99.9 % (1999/2000)"
    assert str(rate_cell({"collision_free": 7}, 7)) == "100.0 % (7/7)"
