"""The shipped family campaign (``scenarios/campaign_families.toml``) on a 4 s run with small
fleets and early events, so that end-to-end tests fly each family in a fraction of a second."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

FAMILIES_TOML = Path(__file__).resolve().parents[2] / "scenarios" / "campaign_families.toml"

SHORT_DURATION = 4.0  # s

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
    data["campaign"]["fault_time"] = [0.3, 0.8]
    data["campaign"]["families"].update(SHORT_FAMILIES, **families)
    return data


def short_families_toml(path: Path) -> Path:
    """Write the short campaign as a TOML file (the shipped text, its lines replaced)."""
    lines = []
    for line in FAMILIES_TOML.read_text(encoding="utf-8").splitlines():
        key = line.split("=", 1)[0].strip()
        if key == "duration":
            line = f"duration = {SHORT_DURATION}"
        elif key == "fault_time":
            line = "fault_time = [0.3, 0.8]"
        elif key in SHORT_FAMILIES:
            line = f"{key} = {SHORT_FAMILIES[key]!r}"
        lines.append(line)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
