"""Typed readers of the scenario loader: each takes a raw value parsed from TOML (or JSON) and its
dotted key path, and returns the checked value or raises :class:`Invalid` naming the path.

:mod:`orchestrator.scenario` builds the schema from these; it turns :class:`Invalid` into its
public ``ScenarioError``. Nothing here knows the schema itself.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from enum import StrEnum
from typing import Any, NoReturn, TypeVar

__all__ = [
    "Invalid",
    "Table",
    "as_table",
    "check_range",
    "describe",
    "fail",
    "fmt",
    "join",
    "read_enum",
    "read_float",
    "read_int",
    "read_str",
    "read_tables",
    "read_vec2",
    "slot_key",
]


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


def describe(value: Any) -> str:
    """``<type> <repr>``, the repr cut to 60 characters."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


def fmt(x: float) -> str:
    return f"{x:g}"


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
                fail(join(path, str(key)), f"unknown key (expected one of: {expected})")
        for key in required:
            if key not in self.data:
                fail(join(path, key), "missing required key")

    def p(self, key: str) -> str:
        return join(self.path, key)

    def has(self, key: str) -> bool:
        return key in self.data

    def __getitem__(self, key: str) -> Any:
        return self.data[key]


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
    fail(path, f"must be {rule} (got {raw!r})")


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
    value = float(raw)
    if not math.isfinite(value):
        fail(path, f"must be finite (got {raw!r})")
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
        fail(path, f"must be one of: {choices} (got {raw!r})")


def read_vec2(raw: Any, path: str) -> tuple[float, float]:
    if isinstance(raw, str) or not isinstance(raw, Sequence) or len(raw) != 2:
        fail(path, f"must be a pair of numbers [x, y] (got {describe(raw)})")
    return (read_float(raw[0], f"{path}[0]"), read_float(raw[1], f"{path}[1]"))


def read_tables(raw: Any, path: str) -> list[Mapping[Any, Any]]:
    """An array of tables (``[[path]]``)."""
    if isinstance(raw, str) or not isinstance(raw, Sequence):
        fail(path, f"must be an array of tables [[{path}]] (got {describe(raw)})")
    return [as_table(item, f"{path}[{index}]") for index, item in enumerate(raw)]


_SLOT_KEY = re.compile(r"[0-9]+")


def slot_key(key: Any, path: str) -> int:
    """A ``slots`` key: a vehicle id, as an int or its decimal string."""
    if isinstance(key, int) and not isinstance(key, bool):
        return key
    if isinstance(key, str) and _SLOT_KEY.fullmatch(key):
        return int(key)
    fail(path, f"slot keys must be vehicle ids (got {key!r})")
