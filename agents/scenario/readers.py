"""Typed readers of the scenario loader: each reader takes a raw value parsed from TOML (or
JSON) and its dotted key path, and returns the checked value or raises :class:`Invalid` naming
the path.

The section parsers (``agents/scenario/parse_*.py``) build the schema from these, through a
:class:`~agents.scenario.table.Table` per table, which collects the errors of its keys
(:class:`Errors`), so that a file's errors are reported together;
:mod:`agents.scenario.loader` turns :class:`Invalid` into its public ``ScenarioError``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from enum import StrEnum
from typing import Any, NoReturn, TypeVar

from agents.scenario.limits import MAX_NAME_LENGTH

__all__ = [
    "NAME_PATTERN",
    "Errors",
    "Invalid",
    "as_table",
    "check_range",
    "describe",
    "fail",
    "fmt",
    "join",
    "key_name",
    "read_bool",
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

NAME_PATTERN = r"[A-Za-z0-9_][A-Za-z0-9_.-]*"
"""A scenario name (:func:`read_name`): one safe path component."""

_NAME = re.compile(NAME_PATTERN)


class Invalid(Exception):
    """Invalid values: ``errors`` holds ``(dotted key, reason)`` pairs, the first of them also as
    ``path`` and ``reason``."""

    def __init__(self, path: str, reason: str, *more: tuple[str, str]) -> None:
        super().__init__(path, reason, *more)
        self.path = path
        self.reason = reason
        self.errors: tuple[tuple[str, str], ...] = ((path, reason), *more)

    @classmethod
    def of(cls, errors: Sequence[tuple[str, str]]) -> Invalid:
        """One exception for several errors (at least one)."""
        (path, reason), *more = errors
        return cls(path, reason, *more)


_T = TypeVar("_T")


class Errors:
    """The errors of independent checks, collected so that a file's errors are all reported at
    once: :meth:`attempt` runs a check and keeps what it raised, :meth:`raise_any` raises them
    together."""

    def __init__(self) -> None:
        self.found: list[tuple[str, str]] = []

    def __len__(self) -> int:
        return len(self.found)

    def add(self, path: str, reason: str) -> None:
        self.found.append((path, reason))

    def extend(self, other: Errors) -> None:
        self.found.extend(other.found)

    def attempt(self, check: Callable[..., _T], /, *args: Any, **kwargs: Any) -> _T | None:
        """``check(*args, **kwargs)``, or None when it raised :class:`Invalid` (kept)."""
        try:
            return check(*args, **kwargs)
        except Invalid as exc:
            self.found.extend(exc.errors)
            return None

    def raise_any(self) -> None:
        """Raise every error collected, as one :class:`Invalid`, if there is one."""
        if self.found:
            raise Invalid.of(self.found)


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


def read_int(raw: Any, path: str, *, ge: float | None = None, le: float | None = None) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int):
        fail(path, f"must be an integer (got {describe(raw)})")
    check_range(raw, raw, path, None, ge, None, le)
    return raw


def read_bool(raw: Any, path: str) -> bool:
    if not isinstance(raw, bool):
        fail(path, f"must be true or false (got {describe(raw)})")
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
