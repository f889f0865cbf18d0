"""Write a scenario back to TOML (the stdlib reads TOML but does not write it).

``to_toml(scenario)`` emits exactly the layout :meth:`Scenario.to_dict` describes, so that
``load_scenario`` of the written file gives back an equal scenario. Used to generate scenarios
(benchmarks, campaigns, tests) that vehicle processes then load by path.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agents.scenario import Scenario


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write a non-finite number to a scenario: {v}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def dumps(data: Mapping[str, Any]) -> str:
    """TOML text of a scenario-shaped dict: scalars first, then tables, then arrays of tables."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    arrays: list[tuple[str, list[Mapping[str, Any]]]] = []
    for k, v in data.items():
        if isinstance(v, Mapping):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v):
            arrays.append((k, v))
        elif isinstance(v, list) and not v:
            continue  # an empty array of tables (e.g. no faults) is simply absent
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, table in tables:
        lines += ["", f"[{_key(k)}]"]
        lines += [f"{_key(a)} = {_value(b)}" for a, b in table.items() if b is not None]
    for k, entries in arrays:
        for entry in entries:
            lines += ["", f"[[{_key(k)}]]"]
            lines += [f"{_key(a)} = {_value(b)}" for a, b in entry.items() if b is not None]
    return "\n".join(lines) + "\n"


def to_toml(scenario: Scenario) -> str:
    return dumps(scenario.to_dict())


def write_scenario(scenario: Scenario, path: Path) -> Path:
    path.write_text(to_toml(scenario))
    return path
