"""The one codec: :mod:`bus.messages` types <-> msgpack bytes (the only module importing msgpack).

Encoding and decoding are compiled once from the field table :data:`bus.wire.WIRE`; every
message is one msgpack map starting with ``"v"`` and ``"k"``, arrays little-endian float64
``bin`` plus a shape list. :func:`decode` trusts nothing (size, unpacker limits, field set,
types, shapes, ranges: :mod:`bus.decode_limits`) and raises only :class:`DecodeError`. See
``docs/protocol.md``.
"""

from __future__ import annotations

import numbers
import operator
import threading
from collections.abc import Callable
from enum import StrEnum
from typing import Any, NoReturn

import msgpack
import numpy as np

from bus.decode_limits import (
    DEFAULT_LIMITS,
    MAX_INT,
    DecodeError,
    DecodeLimits,
    RejectReason,
    reject,
)
from bus.field_checks import DECODE_PLAN, FieldReader
from bus.messages import FloatArray, Message
from bus.wire import FIELD_KEYS, LE_F64, MAX_FIELDS, OPTIONAL_KEYS, SCHEMA_VERSION, WIRE, Kind

__all__ = [
    "DEFAULT_LIMITS",
    "MAX_INT",
    "SCHEMA_VERSION",
    "WIRE",
    "DecodeError",
    "DecodeLimits",
    "RejectReason",
    "decode",
    "encode",
]

# ---- encode -------------------------------------------------------------------------------


def _bin(arr: FloatArray) -> tuple[bytes, list[int]]:
    if type(arr) is np.ndarray and arr.dtype is LE_F64 and arr.flags.c_contiguous:
        return arr.tobytes(), list(arr.shape)  # the usual case: already what goes on the wire
    a = np.asarray(arr)
    if a.dtype.kind not in "fiu":  # no bool, complex, object or string arrays
        raise TypeError(f"expected a real array, got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=LE_F64)
    return a.tobytes(), [int(d) for d in a.shape]


# Each converter returns a plain Python value or raises TypeError (ValueError for an unknown
# enum value). The ``type(x) is ...`` fast paths return exactly what the general path would.


def _int(value: int) -> int:
    if type(value) is int:
        return value
    if isinstance(value, bool | np.bool_):
        raise TypeError(f"expected an int, got {value!r}")
    return operator.index(value)  # TypeError for floats, strings, None...


def _float(value: float) -> float:
    if type(value) is float:
        return value
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise TypeError(f"expected a real number, got {value!r}")
    return float(value)


def _bool(value: bool) -> bool:
    if value is True or value is False:
        return value
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"expected a bool, got {value!r}")
    return bool(value)


def _str(value: str) -> str:
    if type(value) is str:
        return value
    if not isinstance(value, str):
        raise TypeError(f"expected a str, got {value!r}")
    return str.__str__(value)  # a plain str, also for str subclasses


def _enum_encoder(enum: type[StrEnum]) -> Callable[[Any], str]:
    def convert(value: Any) -> str:
        return str(value.value if type(value) is enum else enum(value).value)

    return convert


_ENCODERS: dict[Kind, Callable[[Any], Any]] = {
    Kind.INT: _int,
    Kind.FLOAT: _float,
    Kind.OPT_FLOAT: lambda v: None if v is None else _float(v),
    Kind.EPOCH: _float,
    Kind.BOOL: _bool,
    Kind.STR: _str,
    Kind.INT_LIST: lambda v: [_int(x) for x in v],
    Kind.FLOAT_LIST: lambda v: [_float(x) for x in v],
    Kind.AGE_MAP: lambda v: {str(_int(k)): _int(x) for k, x in v.items()},
    Kind.COUNT_MAP: lambda v: {_str(k): _int(x) for k, x in v.items()},
    Kind.STEP_SETS: lambda v: {str(_int(k)): [_int(x) for x in s] for k, s in v.items()},
}

# per kind, compiled from the table once: (key, shape key or "", attribute getter, converter,
# optional: left out when None)
_ENCODE_PLAN: dict[object, tuple[str, list[tuple[str, str, Callable[[Any], Any], Any, bool]]]] = {
    cls: (
        kind,
        [
            (
                f.key,
                f.shape_key,
                operator.attrgetter(f.attr),
                _bin
                if f.kind is Kind.ARRAY
                else _enum_encoder(f.enum)
                if f.enum is not None
                else _ENCODERS[f.kind],
                f.optional,
            )
            for f in fields
        ],
    )
    for kind, (cls, fields) in WIRE.items()
}


def _wire_map(msg: Message) -> dict[str, Any]:
    compiled = _ENCODE_PLAN.get(type(msg))
    if compiled is None:  # a subclass of a message type, or no message
        compiled = next((c for t, c in _ENCODE_PLAN.items() if isinstance(msg, t)), None)  # type: ignore[arg-type]
        if compiled is None:
            raise TypeError(f"not a bus message: {type(msg).__name__}")
    kind, fields = compiled
    wire: dict[str, Any] = {"v": SCHEMA_VERSION, "k": kind}
    for key, shape_key, get, convert, optional in fields:
        if shape_key:
            wire[key], wire[shape_key] = convert(get(msg))
        elif optional:
            value = get(msg)
            if value is not None:
                wire[key] = convert(value)
        else:
            wire[key] = convert(get(msg))
    return wire


def _new_packer() -> msgpack.Packer:
    return msgpack.Packer(use_bin_type=True, use_single_float=False, strict_types=True)


_PACKERS = threading.local()


def _pack(wire: dict[str, Any]) -> bytes:
    """msgpack of ``wire`` by this thread's reusable packer (a packer is not thread-safe; one
    that failed is replaced, so no partial buffer survives)."""
    packer: msgpack.Packer | None = getattr(_PACKERS, "packer", None)
    if packer is None:
        packer = _PACKERS.packer = _new_packer()
    try:
        packed: bytes = packer.pack(wire)
    except BaseException:
        _PACKERS.packer = _new_packer()
        raise
    return packed


def encode(msg: Message) -> bytes:
    """Serialize ``msg``; numpy scalars and arrays of any real dtype, byte order or layout are
    accepted. Checks types only (:func:`decode` is the one validator). Raises TypeError for a
    non-message or a field of the wrong type (or an int beyond 64 bits), ValueError for an
    unknown enum value."""
    wire = _wire_map(msg)
    try:
        return _pack(wire)
    except (OverflowError, ValueError) as exc:  # e.g. an int beyond 64 bits
        raise TypeError(f"cannot encode {type(msg).__name__}: {exc}") from exc


# ---- decode -------------------------------------------------------------------------------


def _reject_ext(code: int, data: bytes) -> NoReturn:
    raise ValueError(f"extension type {code} not allowed")


def _unpack(payload: bytes, limits: DecodeLimits) -> Any:
    max_bin = 8 * 4 * (limits.max_horizon + 1)  # the largest array: states, (H+1, 4) float64
    try:
        return msgpack.unpackb(
            payload,
            raw=False,
            strict_map_key=True,
            use_list=True,
            max_bin_len=max_bin,
            max_str_len=limits.max_str_len,
            max_array_len=limits.max_items,
            max_map_len=max(limits.max_items, MAX_FIELDS),
            max_ext_len=0,
            ext_hook=_reject_ext,
        )
    except Exception as exc:  # ExtraData, StackError, ValueError, TypeError, RecursionError...
        reject(RejectReason.MALFORMED, f"{type(exc).__name__}: {exc}")


def _kind_of(wire: dict[Any, Any]) -> str:
    """The kind of a wire map whose field names, version or kind are not the usual ones, or
    the first reason it is rejected, in this order."""
    for key in wire:
        if not isinstance(key, str):
            reject(RejectReason.MALFORMED, f"field name of type {type(key).__name__}")
    if "v" not in wire:
        reject(RejectReason.SCHEMA, "missing schema version 'v'")
    version = wire["v"]
    if isinstance(version, bool) or not isinstance(version, int):
        reject(RejectReason.MALFORMED, f"v: expected int, got {type(version).__name__}")
    if version != SCHEMA_VERSION:
        reject(RejectReason.VERSION, f"schema version {version}, expected {SCHEMA_VERSION}")
    if "k" not in wire:
        reject(RejectReason.SCHEMA, "missing kind 'k'")
    kind = wire["k"]
    if not isinstance(kind, str):
        reject(RejectReason.MALFORMED, f"k: expected str, got {type(kind).__name__}")
    if kind not in WIRE:
        reject(RejectReason.SCHEMA, f"unknown kind {kind!r}")
    expected, present = FIELD_KEYS[kind], frozenset(wire)
    if present - OPTIONAL_KEYS[kind] != expected:
        missing, unknown = sorted(expected - present), sorted(present - expected)
        reject(RejectReason.SCHEMA, f"{kind}: missing fields {missing}, unknown fields {unknown}")
    return kind


def _decode(payload: bytes, limits: DecodeLimits) -> Message:
    if not isinstance(payload, bytes | bytearray | memoryview):
        reject(RejectReason.MALFORMED, f"payload is {type(payload).__name__}, not bytes")
    size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    if size > limits.max_bytes:
        reject(RejectReason.OVERSIZE, f"{size} bytes > {limits.max_bytes}")
    wire = _unpack(bytes(payload), limits)
    if not isinstance(wire, dict):
        reject(RejectReason.MALFORMED, f"top level is {type(wire).__name__}, not a map")
    version, kind = wire.get("v"), wire.get("k")
    usual = type(version) is int and version == SCHEMA_VERSION and type(kind) is str
    if not (usual and kind in FIELD_KEYS and FIELD_KEYS[kind] == frozenset(wire)):
        kind = _kind_of(wire)
    cls, readers = DECODE_PLAN[kind]
    r = FieldReader(wire, limits)
    return cls(**{attr: read(r) for attr, read in readers})


def decode(payload: bytes, limits: DecodeLimits = DEFAULT_LIMITS) -> Message:
    """Parse and validate one untrusted payload; raises :class:`DecodeError` (and nothing
    else) when it is rejected."""
    try:
        return _decode(payload, limits)
    except DecodeError:
        raise
    except Exception as exc:  # a validator bug must not crash the receiver
        raise DecodeError(
            RejectReason.MALFORMED, f"internal validation error: {type(exc).__name__}: {exc}"
        ) from exc
