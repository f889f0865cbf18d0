"""Write a scenario back to TOML with ``tomli-w`` (the stdlib reads TOML but does not write it).

``to_toml(scenario)`` writes exactly the layout :meth:`Scenario.to_dict` describes, so that
``load_scenario`` of the written file gives back an equal scenario (relative formations are
written as their resolved slots). Used for the ``scenario.toml`` of every run folder and to
generate scenarios (benchmarks, campaigns, tests) that vehicle processes then load by path.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w

from agents.scenario import Scenario

__all__ = ["dumps", "to_toml", "write_scenario"]


def _refuse_non_finite(node: Any) -> None:
    """ValueError for a nan or infinite number anywhere in ``node``: TOML can write them, but
    no scenario holds one (the loader rejects them), so one here is a bug upstream."""
    if isinstance(node, float) and not math.isfinite(node):
        raise ValueError(f"cannot write a non-finite number to a scenario: {node}")
    if isinstance(node, Mapping):
        for value in node.values():
            _refuse_non_finite(value)
    elif isinstance(node, list | tuple):
        for value in node:
            _refuse_non_finite(value)


def dumps(data: Mapping[str, Any]) -> str:
    """TOML text of a scenario-shaped dict (:meth:`Scenario.to_dict`)."""
    _refuse_non_finite(data)
    return tomli_w.dumps(data)


def to_toml(scenario: Scenario) -> str:
    return dumps(scenario.to_dict())


def write_scenario(scenario: Scenario, path: Path) -> Path:
    path.write_text(to_toml(scenario), encoding="utf-8")
    return path
