"""The decode checks of every field kind, compiled from the field table :data:`bus.wire.WIRE`.

:data:`DECODE_PLAN` gives per kind the message type and, per attribute, the check that reads
and validates its value from an unpacked wire map (:class:`FieldReader`): type, array shape and
range, rejecting with the first failing :class:`bus.decode_limits.RejectReason`. Ranges:
``docs/protocol.md``, "What decode accepts".
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

import numpy as np

from bus.decode_limits import MAX_INT, DecodeLimits, RejectReason, reject
from bus.messages import Channel, FaultAction, FloatArray, Message, VehicleMode
from bus.wire import LE_F64, MAX_STEP_SET, WIRE, Field, Kind

__all__ = ["DECODE_PLAN", "FieldReader"]

_ID_KEY_RE = re.compile(r"0|[1-9][0-9]{0,15}")
# value -> member of the enums decoded (what ``Enum(value)`` returns for a known value)
_MEMBERS: dict[type, dict[str, Any]] = {
    e: {m.value: m for m in e} for e in (VehicleMode, Channel, FaultAction)
}


def _check_int(value: Any, what: str, *, signed: bool = False) -> int:
    lo = -MAX_INT if signed else 0
    if type(value) is int and lo <= value <= MAX_INT:
        return value  # the usual case (the checks below accept it)
    if isinstance(value, bool) or not isinstance(value, int):
        reject(RejectReason.MALFORMED, f"{what}: expected int, got {type(value).__name__}")
    if not lo <= value <= MAX_INT:
        reject(RejectReason.MAGNITUDE, f"{what}: {value} outside [{lo}, {MAX_INT}]")
    return value


def _check_float(value: Any, what: str, lo: float, hi: float) -> float:
    if type(value) is float and lo <= value <= hi:
        return value  # the usual case: in range, hence finite (the bounds are finite)
    if isinstance(value, bool) or not isinstance(value, int | float):
        reject(RejectReason.MALFORMED, f"{what}: expected number, got {type(value).__name__}")
    if isinstance(value, float) and not math.isfinite(value):
        reject(RejectReason.NON_FINITE, f"{what}: {value}")
    if not lo <= value <= hi:
        reject(RejectReason.MAGNITUDE, f"{what}: {value} outside [{lo}, {hi}]")
    return float(value)


def _typed(value: Any, what: str, expected: type, name: str) -> Any:
    if not isinstance(value, expected):
        reject(RejectReason.MALFORMED, f"{what}: expected {name}, got {type(value).__name__}")
    return value


class FieldReader:
    """Typed, checked access to one decoded wire map (presence of every key is checked)."""

    __slots__ = ("limits", "wire")

    def __init__(self, wire: dict[str, Any], limits: DecodeLimits) -> None:
        self.wire = wire
        self.limits = limits

    def shape(self, key: str) -> tuple[int, ...]:
        value = self.wire[key]
        if type(value) is list and all(type(d) is int for d in value):
            return tuple(value)  # (the general check below accepts exactly these and more)
        if not isinstance(value, list) or not all(
            isinstance(d, int) and not isinstance(d, bool) for d in value
        ):
            reject(RejectReason.MALFORMED, f"{key}: shape must be a list of ints")
        return tuple(value)

    def array(self, f: Field) -> FloatArray:
        assert f.shape is not None
        expected = f.shape(self)
        raw, shape = self.wire[f.key], self.shape(f.shape_key)
        if not isinstance(raw, bytes):
            reject(RejectReason.MALFORMED, f"{f.key}: expected bin, got {type(raw).__name__}")
        if shape != expected:
            reject(RejectReason.SHAPE, f"{f.shape_key}: shape {shape}, expected {expected}")
        size = math.prod(expected)
        if len(raw) != 8 * size:
            reject(RejectReason.SHAPE, f"{f.key}: {len(raw)} bytes for shape {expected}")
        arr: FloatArray = np.frombuffer(raw, dtype=LE_F64).astype(np.float64).reshape(expected)
        # one pass for the usual case: max |x| is NaN when any element is, and +inf > max_abs;
        # only a failing array pays for telling NON_FINITE (checked first) from MAGNITUDE
        if size and not float(np.abs(arr).max()) <= self.limits.max_abs:
            if not np.isfinite(arr).all():
                reject(RejectReason.NON_FINITE, f"{f.key}: NaN or Inf in array")
            reject(RejectReason.MAGNITUDE, f"{f.key}: |value| > {self.limits.max_abs}")
        arr.setflags(write=False)
        return arr

    def enum(self, f: Field) -> Any:
        assert f.enum is not None
        value = _typed(self.wire[f.key], f.key, str, "str")
        member = _MEMBERS[f.enum].get(value)
        if member is None:
            reject(RejectReason.SCHEMA, f"{f.key}: unknown value {value!r}")
        return member

    def int_map(self, f: Field) -> dict[Any, int]:
        value = _typed(self.wire[f.key], f.key, dict, "map")
        for k in value:
            if not isinstance(k, str):
                reject(RejectReason.MALFORMED, f"{f.key}: map key of type {type(k).__name__}")
        if f.kind is Kind.COUNT_MAP:
            return {k: _check_int(v, f"{f.key}[{k}]", signed=True) for k, v in value.items()}
        out: dict[Any, int] = {}
        for k, v in value.items():
            if _ID_KEY_RE.fullmatch(k) is None:
                reject(RejectReason.MALFORMED, f"{f.key}: key {k!r} is not a canonical vehicle id")
            out[_check_int(int(k), f"{f.key} key")] = _check_int(v, f"{f.key}[{k}]", signed=True)
        return out

    def step_sets(self, f: Field) -> dict[int, tuple[int, ...]]:
        """A map of canonical vehicle ids to lists of at most ``MAX_STEP_SET`` steps (>= -1)."""
        value = _typed(self.wire[f.key], f.key, dict, "map")
        out: dict[int, tuple[int, ...]] = {}
        for k, steps in value.items():
            if not isinstance(k, str) or _ID_KEY_RE.fullmatch(k) is None:
                reject(RejectReason.MALFORMED, f"{f.key}: key {k!r} is not a canonical vehicle id")
            _typed(steps, f"{f.key}[{k}]", list, "list")
            if len(steps) > MAX_STEP_SET:
                reject(RejectReason.MAGNITUDE, f"{f.key}[{k}]: {len(steps)} > {MAX_STEP_SET} steps")
            checked = tuple(_check_int(s, f"{f.key}[{k}]", signed=True) for s in steps)
            if any(s < -1 for s in checked):
                reject(RejectReason.MAGNITUDE, f"{f.key}[{k}]: a step below -1")
            out[_check_int(int(k), f"{f.key} key")] = checked
        return out


def _field_reader(f: Field) -> Callable[[FieldReader], Any]:
    """The check of one field, compiled from its table entry (an optional field absent from
    the map reads as None)."""
    read = _present_reader(f)
    if not f.optional:
        return read
    key = f.key
    return lambda r: read(r) if key in r.wire else None


def _present_reader(f: Field) -> Callable[[FieldReader], Any]:
    """The check of one field present in the map."""
    key, kind = f.key, f.kind
    if kind is Kind.INT:
        return lambda r: _check_int(r.wire[key], key)
    if kind in (Kind.FLOAT, Kind.OPT_FLOAT):
        lo, hi, optional = f.lo, f.hi, kind is Kind.OPT_FLOAT

        def number(r: FieldReader) -> float | None:
            value, m = r.wire[key], r.limits.max_abs
            if optional and value is None:
                return None
            return _check_float(value, key, -m if lo is None else lo, m if hi is None else hi)

        return number
    if kind is Kind.EPOCH:
        return lambda r: _check_float(r.wire[key], key, 0.0, r.limits.max_epoch)
    if kind is Kind.BOOL:
        return lambda r: _typed(r.wire[key], key, bool, "bool")
    if kind is Kind.STR:
        return lambda r: _typed(r.wire[key], key, str, "str")
    if kind is Kind.ENUM:
        return lambda r: r.enum(f)
    if kind is Kind.ARRAY:
        return lambda r: r.array(f)
    if kind is Kind.INT_LIST:
        return lambda r: tuple(_check_int(v, key) for v in _typed(r.wire[key], key, list, "list"))
    if kind is Kind.FLOAT_LIST:

        def floats(r: FieldReader) -> tuple[float, ...]:
            m = r.limits.max_abs
            return tuple(
                _check_float(v, key, -m, m) for v in _typed(r.wire[key], key, list, "list")
            )

        return floats
    if kind is Kind.STEP_SETS:
        return lambda r: r.step_sets(f)
    return lambda r: r.int_map(f)


DECODE_PLAN: dict[
    str, tuple[Callable[..., Message], list[tuple[str, Callable[[FieldReader], Any]]]]
] = {
    kind: (cls, [(f.attr, _field_reader(f)) for f in fields])
    for kind, (cls, fields) in WIRE.items()
}
