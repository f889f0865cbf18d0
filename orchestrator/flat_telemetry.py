"""Telemetry rows as flat scalar columns: ``telemetry.csv`` and the MCAP telemetry channels.

One row per vehicle and step, built from the JSON row of ``telemetry.jsonl``
(:func:`orchestrator.results.telemetry_row`, the same rounded values) and the row's message
counters: the state ``[px, py, vx, vy]`` (m, m/s, world frame, at ``t``) becomes ``px, py, vx,
vy``, the applied input (m/s^2 over ``[t, t + dt)``) ``ux, uy``, and the per-neighbour fields
one column per vehicle id of the fleet (``info_age_<j>``, ``faulty_<j>``, ``lost_<j>``). The
columns and their units: ``docs/api.md``, "telemetry.csv".
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "COUNTER_COLUMNS",
    "TELEMETRY_CSV",
    "FlatValue",
    "flat_columns",
    "flat_row",
    "write_telemetry_csv",
]

TELEMETRY_CSV = "telemetry.csv"

FlatValue = float | int | str | bool | None

_STATE = ("px", "py", "vx", "vy")
_INPUT = ("ux", "uy")
_COPIED = (
    "mode", "problem", "qp_status", "solve_ms", "step_late_ms", "fast_ok", "slow_ok",
    "deadline_misses", "qp_failures",
)  # fmt: skip
"""Columns taken as they are from the JSON row."""
_SCALARS = ("t", "step", "vehicle", *_STATE, *_INPUT, *_COPIED)

COUNTER_COLUMNS = {
    "plans_sent": "sent",
    "plans_received": "received",
    "plans_rejected": "rejected",
    "lost_packets": "lost_packets",
}
"""Column -> the telemetry counter it carries (cumulative over the vehicle's boot)."""


def flat_columns(ids: Sequence[int]) -> tuple[str, ...]:
    """The columns of a fleet with vehicle ids ``ids``, in order."""
    per_vehicle = [f"{name}_{j}" for j in ids for name in ("info_age", "faulty", "lost")]
    return (*_SCALARS, *COUNTER_COLUMNS, *per_vehicle)


def _at(values: Sequence[Any] | None, n: int) -> Any:
    return values[n] if values is not None and n < len(values) else None


def flat_row(
    row: Mapping[str, Any], counters: Mapping[str, int], ids: Sequence[int]
) -> dict[str, FlatValue]:
    """The flat row of a JSON telemetry ``row`` and its ``counters`` for the fleet ``ids``;
    ``None`` where the row has no value (a counter it does not carry; ``info_age_<j>``,
    ``faulty_<j>`` and ``lost_<j>`` of the vehicle itself)."""
    me = row["vehicle"]
    out: dict[str, FlatValue] = {"t": row["t"], "step": row["step"], "vehicle": me}
    for n, name in enumerate(_STATE):
        out[name] = _at(row.get("state"), n)
    for n, name in enumerate(_INPUT):
        out[name] = _at(row.get("applied"), n)
    for name in _COPIED:
        out[name] = row.get(name)
    for column, counter in COUNTER_COLUMNS.items():
        value = counters.get(counter)
        out[column] = None if value is None else int(value)
    ages = row.get("info_age", {})
    faulty = set(row.get("faulty_neighbours", ()))
    lost = set(row.get("lost_neighbours", ()))
    for j in ids:
        own = j == me
        age = ages.get(str(j))
        out[f"info_age_{j}"] = None if own or age is None else int(age)
        out[f"faulty_{j}"] = None if own else j in faulty
        out[f"lost_{j}"] = None if own else j in lost
    return out


def _cell(value: FlatValue) -> str | int | float:
    """A CSV cell: booleans as 1 / 0 (plottable), ``None`` as an empty cell."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return int(value)
    return value


def write_telemetry_csv(
    path: Path, rows: Iterable[Mapping[str, FlatValue]], ids: Sequence[int]
) -> None:
    """Write the flat ``rows`` (of :func:`flat_row`) to ``path`` with a header line."""
    columns = flat_columns(ids)
    with Path(path).open("w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(c)) for c in columns])
