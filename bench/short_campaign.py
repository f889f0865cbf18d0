"""The short family campaign: the shipped ``scenarios/campaign_families.toml`` cut to 4 s of
flight, with 3-5 vehicles, faults at 0.3-0.8 s and early commands, so that a draw flies in a
fraction of a second. It is the cluster benchmark's workload (:mod:`bench.campaign_cluster`) and
the tests' end-to-end campaign (they import it from here; ``bench`` imports nothing of
``tests``)."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

from agents.scenario import Scenario, parse_scenario

__all__ = [
    "FAMILIES_TOML",
    "SHORT_DURATION",
    "SHORT_FAMILIES",
    "SHORT_FAULT_TIME",
    "families_raw",
    "short_families_raw",
    "short_families_toml",
    "short_family_scenario",
]

FAMILIES_TOML = Path(__file__).resolve().parents[1] / "scenarios" / "campaign_families.toml"

SHORT_DURATION = 4.0  # s of flight
SHORT_FAULT_TIME = [0.3, 0.8]  # s, the range of ``[campaign] fault_time``

SHORT_FAMILIES: dict[str, Any] = {
    "vehicles": [3, 5],
    "command_time": [0.5, 1.0],
    "command_gap": [0.3, 1.0],
    "commands": [1, 2],
    "fault_duration": [0.5, 1.2],
    "restore_after_command": [0.1, 0.5],
    "flap_down": [0.2, 0.4],
    "flap_up": [0.2, 0.4],
}
"""``[campaign.families]`` keys of the short campaign (all times within its 4 s)."""


def families_raw() -> dict[str, Any]:
    """The shipped campaign file as parsed TOML."""
    return tomllib.loads(FAMILIES_TOML.read_text(encoding="utf-8"))


def short_families_raw(**families: Any) -> dict[str, Any]:
    """The shipped campaign shortened; ``families`` replaces keys of ``[campaign.families]``."""
    data = copy.deepcopy(families_raw())
    data["timing"]["duration"] = SHORT_DURATION
    data["campaign"]["fault_time"] = list(SHORT_FAULT_TIME)
    data["campaign"]["families"].update(SHORT_FAMILIES, **families)
    return data


def short_family_scenario() -> Scenario:
    """The short campaign as a scenario (its source: the shipped file)."""
    return parse_scenario(short_families_raw(), str(FAMILIES_TOML))


def short_families_toml(path: Path) -> Path:
    """Write the short campaign as a TOML file at ``path`` (the shipped text, its lines of the
    shortened keys replaced), for ``fleet campaign`` run as a command."""
    lines = []
    for line in FAMILIES_TOML.read_text(encoding="utf-8").splitlines():
        key = line.split("=", 1)[0].strip()
        if key == "duration":
            line = f"duration = {SHORT_DURATION}"
        elif key == "fault_time":
            line = f"fault_time = {SHORT_FAULT_TIME!r}"
        elif key in SHORT_FAMILIES:
            line = f"{key} = {SHORT_FAMILIES[key]!r}"
        lines.append(line)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
