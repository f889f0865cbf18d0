"""orchestrator package: scenarios, the sim and live runners, campaigns, the ``fleet`` CLI.

The stated Python API is :mod:`orchestrator.api` (docs/api.md); its names are also reachable
from the package itself, ``from orchestrator import simulate``, imported on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from orchestrator.api import (
        Comparison,
        RunResult,
        build,
        compare_cases,
        load,
        load_run,
        simulate,
        variant,
    )

__all__ = [
    "Comparison",
    "RunResult",
    "build",
    "compare_cases",
    "load",
    "load_run",
    "simulate",
    "variant",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("orchestrator.api"), name)
    raise AttributeError(f"module 'orchestrator' has no attribute {name!r}")
