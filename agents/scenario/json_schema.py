"""A JSON Schema (draft 2020-12) of the scenario file, built from its key sets
(:mod:`agents.scenario.key_sets`): each table an object of its known keys (no others), each key
with its type, fixed bounds, meaning and unit (``description``), and its default or as required.
Editors and Taplo validate and complete scenario files with it (``fleet schema``,
``scenarios/README.md``).

The schema holds what can be checked key by key; the rules between keys (``duration >= dt``,
linked slots ``d_min`` apart, the process-fault order ...) are the loader's alone, so a file the
schema accepts may still be rejected by ``fleet check``. Not imported by the vehicles.
"""

from __future__ import annotations

from typing import Any

from agents.scenario.key_sets import all_key_sets
from agents.scenario.keys import Key, KeySet
from agents.scenario.limits import MAX_NAME_LENGTH
from agents.scenario.readers import NAME_PATTERN
from agents.scenario.tables import ProcessAction
from bus.messages import FaultAction

__all__ = ["DRAFT", "scenario_schema"]

DRAFT = "https://json-schema.org/draft/2020-12/schema"

_ID = {"type": "string", "pattern": "^[0-9]+$"}
"""A vehicle id as a table key (TOML keys are strings)."""


def _bounds(key: Key) -> dict[str, float]:
    names = {"gt": "exclusiveMinimum", "ge": "minimum", "lt": "exclusiveMaximum", "le": "maximum"}
    return {names[b]: value for b, value in key.bounds.items() if value is not None}


def _pair(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items, "minItems": 2, "maxItems": 2}


def _value(key: Key) -> dict[str, Any]:
    """The schema of one key's value."""
    number = {"type": "number", **_bounds(key)}
    integer = {"type": "integer", **_bounds(key)}
    kind = key.kind
    if kind in ("number", "integer"):
        return number if kind == "number" else integer
    if kind in ("boolean", "string"):
        return {"type": kind}
    if kind == "name":
        return {"type": "string", "pattern": f"^{NAME_PATTERN}$", "maxLength": MAX_NAME_LENGTH}
    if kind == "choice":
        return {"type": "string", "enum": list(key.choices)}
    if kind in ("pair", "range"):
        return _pair(number)
    if kind == "int_range":
        return _pair(integer)
    if kind == "id_pair":
        return _pair({"type": "integer"})
    if kind == "table":
        return {"$ref": f"#/$defs/{key.table}"}
    if kind == "tables":
        return {"type": "array", "items": {"$ref": f"#/$defs/{_def(key.table)}"}}
    if kind == "slots":
        return {"type": "object", "propertyNames": _ID, "additionalProperties": _pair(number)}
    if kind == "id_map":
        return {"type": "object", "propertyNames": _ID, "additionalProperties": {"type": "integer"}}
    if kind == "ids_or_any":
        ids = {"type": "array", "items": {"type": "integer"}, "minItems": 1, "uniqueItems": True}
        return {"anyOf": [{"const": "any"}, ids]}
    if kind == "weight_map":
        weights = {name: number for name in key.choices}
        return {"type": "object", "properties": weights, "additionalProperties": False}
    assert kind == "choice_list", kind
    items = {"type": "string", "enum": list(key.choices)}
    return {"type": "array", "items": items, "minItems": 1, "uniqueItems": True}


def _def(table: str) -> str:
    """The ``$defs`` name of a key set: an entry of an array of tables without its ``[]``."""
    return table.removesuffix("[]")


def _description(key: Key) -> str:
    return f"{key.doc} [{key.unit}]" if key.unit else key.doc


def _property(key: Key) -> dict[str, Any]:
    out: dict[str, Any] = {"description": _description(key), **_value(key)}
    if not key.required and key.default is not None:
        out["default"] = key.default
    return out


def _object(keys: KeySet) -> dict[str, Any]:
    """One table: its keys, the required ones, no others; ``one_of`` and ``needs`` as
    ``oneOf`` and ``dependentRequired``."""
    out: dict[str, Any] = {
        "type": "object",
        "description": keys.doc,
        "properties": {key.name: _property(key) for key in keys.keys},
        "additionalProperties": False,
    }
    if keys.required:
        out["required"] = list(keys.required)
    if keys.one_of:
        out["oneOf"] = [{"required": [name]} for name in keys.one_of]
    needs = {key.name: [key.needs] for key in keys.keys if key.needs}
    if needs:
        out["dependentRequired"] = needs
    return out


def _fault_rules() -> dict[str, Any]:
    """``[[faults]]``: a channel action needs a channel, a process action has none, and only
    ``degrade`` takes the degrade keys."""
    channel_actions = [a.value for a in FaultAction]
    process_actions = [a.value for a in ProcessAction]
    degrade_keys = ["latency", "loss", "duplicate", "reorder"]
    without_degrade = {"not": {"anyOf": [{"required": [k]} for k in degrade_keys]}}
    return {
        "allOf": [
            {"if": _action_in(channel_actions), "then": {"required": ["channel"]}},
            {"if": _action_in(process_actions), "then": {"not": {"required": ["channel"]}}},
            {
                "if": _action_in([*channel_actions, *process_actions], but="degrade"),
                "then": without_degrade,
            },
        ]
    }


def _action_in(actions: list[str], but: str = "") -> dict[str, Any]:
    """An entry whose ``action`` is one of ``actions`` (other than ``but``)."""
    chosen = [a for a in actions if a != but]
    return {"required": ["action"], "properties": {"action": {"enum": chosen}}}


def scenario_schema() -> dict[str, Any]:
    """The JSON Schema of a scenario file (a plain, JSON-serialisable dict)."""
    top, *tables = all_key_sets()
    defs = {_def(keys.name): _object(keys) for keys in tables}
    defs["faults"] |= _fault_rules()
    return {"$schema": DRAFT, "title": "drhc-fleet scenario", **_object(top), "$defs": defs}
