"""The keys of ``[campaign]`` and ``[campaign.families]`` (:mod:`agents.scenario.keys`), part of
:func:`agents.scenario.key_sets.all_key_sets` (imported on demand: only ``fleet campaign`` reads them); the defaults of ``[campaign.families]`` are those of
:class:`~agents.scenario.family_spec.FamilySpec`. Units: s, m, m/s, degrees.
"""

from __future__ import annotations

from typing import Any

from agents.scenario.family_spec import FAMILIES, TOPOLOGIES, VEHICLES_LIMITS, FamilySpec
from agents.scenario.keys import Key, KeySet, Kind, optional
from agents.scenario.limits import MAX_TIME

__all__ = ["CAMPAIGN_KEY_SETS"]

_FAMILY_DEFAULTS = FamilySpec().to_dict()
_PROBABILITY: dict[str, Any] = {"ge": 0.0, "lt": 1.0}
_POSITIVE: dict[str, Any] = {"gt": 0.0, "le": MAX_TIME}


def _family(name: str, kind: Kind, unit: str, doc: str, **kw: Any) -> Key:
    """A key of ``[campaign.families]``, its default the :class:`FamilySpec` one."""
    return optional(name, kind, unit, doc, _FAMILY_DEFAULTS[name], **kw)


CAMPAIGN_KEY_SETS: tuple[KeySet, ...] = (
    KeySet(
        "campaign",
        "Ranges of a Monte Carlo safety campaign (fleet campaign only).",
        (
            Key("fault_time", "range", "s", "Within [0, timing.duration].", ge=0.0, le=MAX_TIME),
            optional("faulty", "ids_or_any", "", "Vehicles that may fail.", "any"),
            optional(
                "faulty_count", "int_range", "vehicles", "Vehicles failing per run.", [1, 1], ge=0
            ),
            optional("delay_steps", "int_range", "steps", "Within [1, max_age].", None, ge=1),
            optional("fast_loss", "range", "", "Fast-channel loss.", None, **_PROBABILITY),
            optional("slow_loss", "range", "", "Slow-channel loss.", None, **_PROBABILITY),
            optional("formation_scale", "range", "", "Scale of formations[0].", None, gt=0.0),
            optional(
                "formation_rotation", "range", "degrees", "Rotation.", None, ge=-180.0, le=180.0
            ),
            optional("command_time", "range", "s", "Within (0, duration].", None, **_POSITIVE),
            optional(
                "families", "table", "", "Draw scenario families.", None, table="campaign.families"
            ),
        ),
    ),
    KeySet(
        "campaign.families",
        "A campaign over scenario families (every key has a default).",
        (
            _family(
                "weights",
                "weight_map",
                "",
                "family = weight >= 0 (how often it is drawn).",
                ge=0.0,
                le=1e6,
                choices=FAMILIES,
            ),
            _family(
                "vehicles",
                "int_range",
                "vehicles",
                "Fleet size.",
                ge=VEHICLES_LIMITS[0],
                le=VEHICLES_LIMITS[1],
            ),
            _family("topologies", "choice_list", "", "Graphs a draw may take.", choices=TOPOLOGIES),
            _family("chords", "int_range", "links", "Chords added to a ring.", ge=0, le=100),
            _family("spacing", "range", "m", ">= d_min: nearest initial slots.", ge=0.0, le=1e3),
            _family("speed", "range", "m/s", "<= v_max: cruise speed.", ge=0.0),
            _family("margin", "range", "m", "Linked slots >= d_min + margin.", gt=0.0, le=100.0),
            _family("commands", "int_range", "commands", "Commands per draw.", ge=0, le=20),
            _family("command_time", "range", "s", "The first command.", **_POSITIVE),
            _family("command_gap", "range", "s", "From one command to the next.", **_POSITIVE),
            _family("scale", "range", "", "Factor per command.", gt=0.0, le=100.0),
            _family("rotation", "range", "degrees", "Per command.", ge=-180.0, le=180.0),
            _family("permute", "number", "", "Probability of a slot swap.", ge=0.0, le=1.0),
            _family("fault_duration", "range", "s", "How long a fault lasts.", **_POSITIVE),
            _family("restore_after_command", "range", "s", "recovery-mid-manoeuvre.", **_POSITIVE),
            _family("flaps", "int_range", "cycles", "flapping: cycles.", ge=1, le=100),
            _family("flap_down", "range", "s", "flapping: each failure.", **_POSITIVE),
            _family("flap_up", "range", "s", "flapping: each recovered stretch.", **_POSITIVE),
            _family(
                "all_algorithms_first",
                "integer",
                "runs",
                "Runs also flown with Algorithm 1 and the paper variant.",
                ge=0,
                le=10**9,
            ),
        ),
    ),
)
"""``[campaign]`` and its ``[campaign.families]`` sub-table."""
