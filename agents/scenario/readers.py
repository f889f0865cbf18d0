"""Typed readers of the scenario loader: each reader takes a raw value parsed from TOML (or
JSON) and its dotted key path, and returns the checked value or raises :class:`Invalid` naming
the path.

The section parsers (``agents/scenario/parse_*.py``) build the schema from these;
:mod:`agents.scenario.loader` turns :class:`Invalid` into its public ``ScenarioError``. The
bounds they pass the readers are in :mod:`agents.scenario.limits`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from enum import StrEnum
from typing import Any, NoReturn, TypeVar

from agents.scenario.limits import MAX_NAME_LENGTH

__all__ = [
    "Invalid",
    "Table",
    "as_table",
    "check_range",
    "describe",
    "fail",
    "fmt",
    "join",
    "key_name",
    "read_enum",
    "read_float",
    "read_int",
    "read_name",
    "read_str",
    "read_tables",
    "read_vec2",
    "shown",
    "slot_key",
]

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


class Invalid(Exception):
    """An invalid value: ``path`` (dotted key) and ``reason``."""

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(path, reason)
        self.path = path
        self.reason = reason


def fail(path: str, reason: str) -> NoReturn:
    raise Invalid(path, reason)


def join(path: str, key: str) -> str:
    """The dotted path of ``key`` inside the table at ``path`` (``""`` is the root)."""
    return key if not path else f"{path}.{key}"


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]{1,60}")


def key_name(key: Any) -> str:
    """A table key as a path element: a bare key as it is, any other quoted and cut
    (:func:`shown`), so a message stays one short line."""
    text = str(key)
    return text if _BARE_KEY.fullmatch(text) else shown(text)


def describe(value: Any) -> str:
    """``<type> <repr>``, the repr cut to 60 characters (:func:`shown`)."""
    return f"{type(value).__name__} {shown(value)}"


def fmt(x: float) -> str:
    """A bound or value for a message: integers exactly, floats with ``%g``."""
    return str(x) if isinstance(x, int) else f"{x:g}"


def shown(raw: Any) -> str:
    """``repr(raw)`` for a message, cut to 60 characters; never raises (an integer too long to
    print is shown by its number of digits, a too deeply nested value by its type)."""
    if isinstance(raw, int) and not isinstance(raw, bool) and abs(raw).bit_length() > 200:
        return f"an integer of about {int(abs(raw).bit_length() * math.log10(2)) + 1} digits"
    try:
        text = repr(raw)
    except (RecursionError, ValueError):
        return f"a deeply nested {type(raw).__name__}"
    return text if len(text) <= 60 else text[:57] + "..."


def as_table(value: Any, path: str) -> Mapping[Any, Any]:
    if not isinstance(value, Mapping):
        fail(path or "<root>", f"must be a table (got {describe(value)})")
    return value


class Table:
    """A table whose keys were checked against the schema."""

    def __init__(
        self, value: Any, path: str, required: Sequence[str], optional: Sequence[str] = ()
    ) -> None:
        self.path = path
        self.data = as_table(value, path)
        allowed = set(required) | set(optional)
        for key in self.data:
            if key not in allowed:
                expected = ", ".join(sorted(allowed))
                fail(join(path, key_name(key)), f"unknown key (expected one of: {expected})")
        for key in required:
            if key not in self.data:
                fail(join(path, key), "missing required key" + _misplaced(self.data, path, key))

    def p(self, key: str) -> str:
        return join(self.path, key)

    def has(self, key: str) -> bool:
        return key in self.data

    def __getitem__(self, key: str) -> Any:
        return self.data[key]


def _misplaced(data: Mapping[Any, Any], path: str, key: str) -> str:
    """A hint for a ``key`` missing from the table at ``path`` that one of its sub-tables (or an
    entry of one of its arrays of tables) holds: in TOML, a key written below a ``[table]``
    header belongs to that table."""
    for name, value in data.items():
        where = join(path, str(name))
        if isinstance(value, Mapping):
            entries = [(where, value)]
        elif isinstance(value, list):
            entries = [(f"{where}[{i}]", v) for i, v in enumerate(value) if isinstance(v, Mapping)]
        else:
            continue
        for found, table in entries:
            if key in table:
                first = "; top-level keys go before the first header" if not path else ""
                return (
                    f" (but {found}.{key} = {shown(table[key])} is there: in TOML a key written"
                    f" below a [table] header belongs to that table{first})"
                )
    return ""


def check_range(
    value: float,
    raw: Any,
    path: str,
    gt: float | None,
    ge: float | None,
    lt: float | None,
    le: float | None,
) -> None:
    lower = (gt, "(") if gt is not None else (ge, "[") if ge is not None else None
    upper = (lt, ")") if lt is not None else (le, "]") if le is not None else None
    ok = (
        (gt is None or value > gt)
        and (ge is None or value >= ge)
        and (lt is None or value < lt)
        and (le is None or value <= le)
    )
    if ok:
        return
    if lower is not None and upper is not None:
        assert lower[0] is not None and upper[0] is not None
        rule = f"in {lower[1]}{fmt(lower[0])}, {fmt(upper[0])}{upper[1]}"
    elif lower is not None:
        assert lower[0] is not None
        rule = f"{'>' if lower[1] == '(' else '>='} {fmt(lower[0])}"
    else:
        assert upper is not None and upper[0] is not None
        rule = f"{'<' if upper[1] == ')' else '<='} {fmt(upper[0])}"
    fail(path, f"must be {rule} (got {shown(raw)})")


def read_float(
    raw: Any,
    path: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        fail(path, f"must be a number (got {describe(raw)})")
    try:
        value = float(raw)
    except OverflowError:  # an int beyond the float range
        value = math.inf
    if not math.isfinite(value):
        fail(path, f"must be finite (got {shown(raw)})")
    check_range(value, raw, path, gt, ge, lt, le)
    return value


def read_int(raw: Any, path: str, *, ge: int | None = None, le: int | None = None) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int):
        fail(path, f"must be an integer (got {describe(raw)})")
    check_range(raw, raw, path, None, ge, None, le)
    return raw


def read_str(raw: Any, path: str) -> str:
    if not isinstance(raw, str):
        fail(path, f"must be a string (got {describe(raw)})")
    return raw


_E = TypeVar("_E", bound=StrEnum)


def read_enum(raw: Any, path: str, cls: type[_E]) -> _E:
    choices = ", ".join(f'"{member.value}"' for member in cls)
    if not isinstance(raw, str):
        fail(path, f"must be one of: {choices} (got {describe(raw)})")
    try:
        return cls(raw)
    except ValueError:
        fail(path, f"must be one of: {choices} (got {shown(raw)})")


def read_vec2(raw: Any, path: str, *, limit: float) -> tuple[float, float]:
    """A pair ``[x, y]`` with ``|x|, |y| <= limit``."""
    if isinstance(raw, str) or not isinstance(raw, Sequence) or len(raw) != 2:
        fail(path, f"must be a pair of numbers [x, y] (got {describe(raw)})")
    x = read_float(raw[0], f"{path}[0]", ge=-limit, le=limit)
    return (x, read_float(raw[1], f"{path}[1]", ge=-limit, le=limit))


def read_name(raw: Any, path: str) -> str:
    """A name that is safe as one path component (``runs/sim/<name>``): 1 to
    :data:`MAX_NAME_LENGTH` letters, digits, ``_``, ``-`` and ``.``, not starting with ``.`` or
    ``-`` (so never ``.``, ``..``, absolute, hidden or an option)."""
    name = read_str(raw, path)
    if not name.strip():
        fail(path, f"must be a non-empty string (got {shown(name)})")
    if len(name) > MAX_NAME_LENGTH or _NAME.fullmatch(name) is None:
        fail(
            path,
            f"must be a file name of 1 to {MAX_NAME_LENGTH} letters, digits, '_', '-' and '.',"
            f" starting with a letter, digit or '_' (got {shown(name)})",
        )
    return name


def read_tables(raw: Any, path: str) -> list[Mapping[Any, Any]]:
    """An array of tables (``[[path]]``)."""
    if isinstance(raw, str) or not isinstance(raw, Sequence):
        fail(path, f"must be an array of tables [[{path}]] (got {describe(raw)})")
    return [as_table(item, f"{path}[{index}]") for index, item in enumerate(raw)]


_SLOT_KEY = re.compile(r"[0-9]{1,30}")


def slot_key(key: Any, path: str) -> int:
    """A ``slots`` key: a vehicle id, as an int or its decimal string."""
    if isinstance(key, int) and not isinstance(key, bool):
        return key
    if isinstance(key, str) and _SLOT_KEY.fullmatch(key):
        return int(key)
    fail(path, f"slot keys must be vehicle ids (got {shown(key)})")
