"""The vocabulary of the scenario's key sets (:mod:`agents.scenario.key_sets`): a :class:`Key`
(name, kind, unit, meaning, required or its default, fixed bounds) and a :class:`KeySet` (the
keys of one table).

Bounds that depend on another key (``duration >= dt``, a velocity within ``v_max``) are checked
by the parsers and only described in a key's ``doc``. Units: s, m, m/s, m/s^2, degrees.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

__all__ = ["Key", "KeySet", "Kind", "number", "optional"]

Kind = Literal[
    "number",  # a finite float (an integer is fine)
    "integer",
    "boolean",
    "string",
    "name",  # a string that is one safe path component (readers.read_name)
    "choice",  # one of ``choices``
    "pair",  # [x, y] of numbers, each within the bounds
    "range",  # [low, high] of numbers within the bounds, low <= high
    "int_range",  # [low, high] of integers within the bounds, low <= high
    "id_pair",  # [i, j] of vehicle ids
    "table",  # a sub-table: the key set ``table``
    "tables",  # an array of tables, each of the key set ``table``
    "slots",  # a table vehicle id = [x, y]
    "id_map",  # a table vehicle id = vehicle id
    "ids_or_any",  # "any" or a non-empty list of distinct vehicle ids
    "weight_map",  # a table of ``choices`` = number within the bounds
    "choice_list",  # a non-empty list of distinct ``choices``
]


class Key(NamedTuple):
    """One key of a table (a named tuple: cheap to build at import, the vehicles load it). ``unit`` is ``""`` when it has none; ``required`` keys must be
    given, an optional one takes ``default`` (``None``: absent means "not set"). ``gt``/``ge``
    and ``lt``/``le`` bound a number (each element of a pair or range), ``needs`` names a key
    it is only allowed with."""

    name: str
    kind: Kind
    unit: str
    doc: str
    required: bool = True
    default: Any = None
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] = ()
    table: str = ""
    needs: str = ""

    @property
    def bounds(self) -> dict[str, float | None]:
        """The bounds as the readers' keyword arguments."""
        return {"gt": self.gt, "ge": self.ge, "lt": self.lt, "le": self.le}


class KeySet(NamedTuple):
    """The keys of one table (``name`` is its dotted path, ``[]`` for an entry of an array of
    tables); ``one_of`` lists keys of which exactly one must be given."""

    name: str
    doc: str
    keys: tuple[Key, ...]
    one_of: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(key.name for key in self.keys)

    @property
    def required(self) -> tuple[str, ...]:
        return tuple(key.name for key in self.keys if key.required)

    @property
    def optional(self) -> tuple[str, ...]:
        return tuple(key.name for key in self.keys if not key.required)

    def key(self, name: str) -> Key:
        for key in self.keys:
            if key.name == name:
                return key
        raise KeyError(f"{self.name} has no key {name!r}")


def number(name: str, unit: str, doc: str, **bounds: Any) -> Key:
    """A required number."""
    return Key(name, "number", unit, doc, **bounds)


def optional(name: str, kind: Kind, unit: str, doc: str, default: Any, **kw: Any) -> Key:
    """An optional key: ``default`` when left out (``None``: absent means "not set")."""
    return Key(name, kind, unit, doc, required=False, default=default, **kw)
