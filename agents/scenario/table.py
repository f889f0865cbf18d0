"""A table of the scenario file checked against its key set (:mod:`agents.scenario.key_sets`):
:class:`Table` records every unknown key (with a "did you mean" hint) and missing key, and its
typed readers record the errors of each key, so that :meth:`Table.close` reports them all at
once (:class:`~agents.scenario.readers.Errors`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from agents.scenario.keys import Key, KeySet
from agents.scenario.readers import (
    Errors,
    as_table,
    join,
    key_name,
    read_bool,
    read_float,
    read_int,
    read_vec2,
    shown,
)

__all__ = ["Table", "known"]

_T = TypeVar("_T")


def known(value: _T | None) -> _T:
    """A value read from a table that closed without an error (so never None)."""
    assert value is not None
    return value


class Table:
    """A table checked against its key set (:mod:`agents.scenario.key_sets`).

    Every unknown key (with a "did you mean" hint) and every missing required key is recorded in
    ``errors`` on construction, and the typed readers (:meth:`number`, :meth:`read` ...) record
    theirs there too and return None for an invalid or missing value, so that :meth:`close`
    reports every error of the table at once. A required key that an unknown key's first hint
    names (``hinted``) is not reported missing as well (``saftey`` says "did you mean
    'safety'?")."""

    def __init__(self, value: Any, path: str, keys: KeySet) -> None:
        self.path = path
        self.keys = keys
        self.data = as_table(value, path)
        self.errors = Errors()
        names = keys.names
        self.hinted: set[str] = set()
        hinted = self.hinted
        for key in self.data:
            if key in names:
                continue
            from agents.scenario.suggest import close_keys, did_you_mean  # an unknown key only

            found = close_keys(key, names)
            hinted.update(found[:1])
            hint = f", {did_you_mean(key, names)}" if found else ""
            expected = ", ".join(sorted(names))
            self.errors.add(
                join(path, key_name(key)), f"unknown key{hint} (expected one of: {expected})"
            )
        for key in keys.required:
            if key not in self.data and key not in hinted:
                self.errors.add(
                    join(path, key), "missing required key" + _misplaced(self.data, path, key)
                )
        for key in keys.keys:
            if key.needs and key.name in self.data and key.needs not in self.data:
                self.errors.add(join(path, key.name), f"only allowed with {key.needs}")
        given = [key for key in keys.one_of if key in self.data]
        if keys.one_of and not given and not hinted & set(keys.one_of):
            first, *others = keys.one_of
            self.errors.add(join(path, first), f"missing required key (or {' or '.join(others)})")
        elif len(given) > 1:
            self.errors.add(path or "<root>", f"give {' or '.join(given)}, not both")

    def p(self, key: str) -> str:
        return join(self.path, key)

    def has(self, key: str) -> bool:
        return key in self.data

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def read(self, name: str, reader: Callable[..., _T], /, *args: Any, **kwargs: Any) -> _T | None:
        """``reader(value, dotted key, *args, **kwargs)`` of key ``name``; None when it is
        absent or invalid (the error recorded)."""
        if name not in self.data:
            return None
        return self.errors.attempt(reader, self.data[name], self.p(name), *args, **kwargs)

    def check(self, check: Callable[..., _T], /, *args: Any, **kwargs: Any) -> _T | None:
        """``check(*args, **kwargs)`` of keys of this table, its error recorded."""
        return self.errors.attempt(check, *args, **kwargs)

    def _key(self, name: str, kind: str) -> Key:
        key = self.keys.key(name)
        assert key.kind == kind, f"{self.keys.name}.{name} is a {key.kind}, not a {kind}"
        return key

    def number(self, name: str) -> float | None:
        """A number within the key's bounds; its default when absent."""
        key = self._key(name, "number")
        if name not in self.data:
            return None if key.default is None else float(key.default)
        return self.read(name, read_float, **key.bounds)

    def integer(self, name: str) -> int | None:
        """An integer within the key's bounds; its default when absent."""
        key = self._key(name, "integer")
        if name not in self.data:
            return None if key.default is None else int(key.default)
        return self.read(name, read_int, ge=key.ge, le=key.le)

    def flag(self, name: str) -> bool | None:
        """A boolean; its default when absent."""
        key = self._key(name, "boolean")
        if name not in self.data:
            return None if key.default is None else bool(key.default)
        return self.read(name, read_bool)

    def pair(self, name: str, limit: float | None = None) -> tuple[float, float] | None:
        """An ``[x, y]`` pair, each within ``limit`` (default: the key's ``le``); its default
        when absent."""
        key = self._key(name, "pair")
        if name not in self.data:
            return None if key.default is None else (key.default[0], key.default[1])
        bound = key.le if limit is None else limit
        assert bound is not None
        return self.read(name, read_vec2, limit=bound)

    def close(self) -> None:
        """Raise every error of the table (:class:`~agents.scenario.readers.Invalid`), if it
        has one."""
        self.errors.raise_any()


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
