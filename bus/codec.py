"""The one codec: :mod:`bus.messages` types <-> msgpack bytes (the only module importing msgpack).

The wire format is the field table :data:`WIRE`: per message kind, its fields in wire order, each
a short key, the message attribute and how the value travels. Every message is one msgpack map
that starts with ``"v"`` (schema version) and ``"k"`` (kind); arrays travel as little-endian
float64 ``bin`` plus a shape list. Decoding trusts nothing: size first, an unpacker with tight
limits, then the exact field set, every type, shape and range; :func:`decode` raises only
:class:`DecodeError`. Ranges: ``docs/protocol.md``. One module of ~600 lines on purpose: the
table, its converters and its checks are read together.
"""

from __future__ import annotations

import math
import numbers
import operator
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, StrEnum
from typing import Any, NoReturn

import msgpack
import numpy as np

from bus.messages import (
    Channel,
    FaultAction,
    FaultCmd,
    FloatArray,
    HangCmd,
    Message,
    PlanMsg,
    StartMsg,
    StopMsg,
    TelemetryMsg,
    VehicleMode,
)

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

SCHEMA_VERSION = 1
MAX_INT = 2**53
"""Largest magnitude of any integer field on the wire."""


class RejectReason(StrEnum):
    """Why an incoming message was rejected: the single list shared by the codec and the
    receiving node (which adds the last seven after a message decoded cleanly)."""

    OVERSIZE = "oversize"  # payload longer than limits.max_bytes
    MALFORMED = "malformed"  # not msgpack, trailing bytes, a value of the wrong type
    VERSION = "version"  # unknown schema version
    SCHEMA = "schema"  # missing/unknown field, unknown kind, bad enum value
    SHAPE = "shape"  # array size/shape mismatch, horizon out of range
    NON_FINITE = "non_finite"  # NaN or Inf anywhere
    MAGNITUDE = "magnitude"  # a value out of its range (|x| > max_abs, negative step, ...)
    # Reserved for the receiving node (never raised by decode):
    SENDER_MISMATCH = "sender_mismatch"  # sender field differs from the id in the key
    STALE = "stale"  # older than the receiver accepts
    FUTURE = "future"  # from the receiver's future
    DUPLICATE = "duplicate"  # same (boot, seq) already seen
    OLD_BOOT = "old_boot"  # from a previous incarnation of the sender
    BOOT_CONFLICT = "boot_conflict"  # another boot of a sender whose adopted boot still talks
    EQUIVOCATION = "equivocation"  # another plan already heard under its (boot, seq) or step


class DecodeError(Exception):
    """A payload was rejected; ``reason`` is machine-readable, ``detail`` for humans."""

    def __init__(self, reason: RejectReason, detail: str) -> None:
        super().__init__(reason, detail)
        self.reason = reason
        self.detail = detail

    def __str__(self) -> str:
        return f"{self.reason.value}: {self.detail}"


@dataclass(frozen=True, slots=True)
class DecodeLimits:
    """Bounds applied by :func:`decode`: ``max_bytes`` per payload, ``max_horizon`` steps per
    plan, ``max_abs`` on every float (m, m/s, m/s^2, s, ms), ``max_epoch`` on a start epoch
    (s since the Unix epoch), ``max_str_len`` UTF-8 bytes per string, ``max_items`` per list or
    map. The unpacker's own limits derive from them (see ``docs/protocol.md``)."""

    max_bytes: int = 64 * 1024
    max_horizon: int = 200
    max_abs: float = 1e6
    max_epoch: float = 1e10
    max_str_len: int = 1024
    max_items: int = 256

    def __post_init__(self) -> None:
        for name in ("max_bytes", "max_horizon", "max_str_len", "max_items"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        for name in ("max_abs", "max_epoch"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")


DEFAULT_LIMITS = DecodeLimits()


def _fail(reason: RejectReason, detail: str) -> NoReturn:
    raise DecodeError(reason, detail)


# ---- the field table ----------------------------------------------------------------------


class Kind(Enum):
    """How one field travels (its encode converter and its decode check)."""

    INT = "int"  # 0 <= x <= 2^53
    FLOAT = "float"  # finite, within [lo, hi] (default +-max_abs)
    OPT_FLOAT = "float or nil"
    EPOCH = "epoch"  # a wall-clock time: 0 <= x <= max_epoch
    BOOL = "bool"
    STR = "str"
    ENUM = "enum"  # the member's string value
    ARRAY = "array"  # float64 bin under ``key``, its shape (list of ints) under ``shape_key``
    INT_LIST = "list of int"
    FLOAT_LIST = "list of float"
    AGE_MAP = "map id -> signed int"  # keys: canonical decimal vehicle ids
    COUNT_MAP = "map str -> signed int"


Shape = Callable[["_Reader"], tuple[int, ...]]


@dataclass(frozen=True, slots=True)
class Field:
    """One wire field: its key, the message attribute it carries and how."""

    key: str
    attr: str
    kind: Kind
    enum: type[StrEnum] | None = None
    shape_key: str = ""
    shape: Shape | None = None  # the expected array shape, read from the reader if needed
    lo: float | None = None
    hi: float | None = None


def _plan_horizon(r: _Reader) -> int:
    """The plan's horizon H, from its inputs' shape ``us`` = (H, 2), checked."""
    us = r.shape("us")
    if len(us) != 2 or us[1] != 2:
        _fail(RejectReason.SHAPE, f"us: inputs shape {us}, expected (H, 2)")
    if not 1 <= us[0] <= r.limits.max_horizon:
        _fail(RejectReason.SHAPE, f"us: horizon {us[0]} outside [1, {r.limits.max_horizon}]")
    return us[0]


def _fixed(*shape: int) -> Shape:
    return lambda r: shape


def _array(key: str, attr: str, shape_key: str, shape: Shape) -> Field:
    return Field(key, attr, Kind.ARRAY, shape_key=shape_key, shape=shape)


_I, _F, _B, _S = Kind.INT, Kind.FLOAT, Kind.BOOL, Kind.STR

WIRE: dict[str, tuple[Callable[..., Message], tuple[Field, ...]]] = {
    "plan": (
        PlanMsg,
        (
            Field("s", "sender", _I),
            Field("b", "boot", _I),
            Field("q", "seq", _I),
            Field("n", "step", _I),
            Field("t", "sent_at", _F),  # s, shared time axis
            _array("x", "states", "xs", lambda r: (_plan_horizon(r) + 1, 4)),  # m, m/s
            _array("u", "inputs", "us", lambda r: (_plan_horizon(r), 2)),  # m/s^2
            Field("m", "mode", Kind.ENUM, VehicleMode),
            Field("r", "rate_limited", _B),
            Field("g", "degraded", _B),
        ),
    ),
    "tele": (
        TelemetryMsg,
        (
            Field("s", "sender", _I),
            Field("b", "boot", _I),
            Field("n", "step", _I),
            Field("t", "t", _F),  # s
            _array("x", "state", "xs", _fixed(4)),  # m, m/s
            _array("a", "applied", "as", _fixed(2)),  # m/s^2
            Field("m", "mode", Kind.ENUM, VehicleMode),
            Field("fn", "faulty_neighbours", Kind.INT_LIST),
            Field("ln", "lost_neighbours", Kind.INT_LIST),
            Field("ia", "info_age", Kind.AGE_MAP),  # steps
            Field("ms", "solve_ms", _F),  # ms
            Field("qs", "qp_status", _S),
            Field("fo", "fast_ok", _B),
            Field("so", "slow_ok", _B),
            Field("dm", "deadline_misses", _I),
            Field("qf", "qp_failures", _I),
            Field("sl", "step_late_ms", _F),  # ms
            Field("p", "problem", _S),
            Field("fl", "fast_latency_ms", Kind.FLOAT_LIST),  # ms
            Field("c", "counters", Kind.COUNT_MAP),
        ),
    ),
    "start": (StartMsg, (Field("e", "epoch", Kind.EPOCH), Field("id", "run_id", _S))),
    "stop": (StopMsg, (Field("r", "reason", _S), Field("id", "run_id", _S))),
    "fault": (
        FaultCmd,
        (
            Field("i", "vehicle", _I),
            Field("ch", "channel", Kind.ENUM, Channel),
            Field("a", "action", Kind.ENUM, FaultAction),
            Field("lat", "latency", Kind.OPT_FLOAT, lo=0.0),  # s
            Field("loss", "loss", Kind.OPT_FLOAT, lo=0.0, hi=1.0),
            Field("dup", "duplicate", Kind.OPT_FLOAT, lo=0.0, hi=1.0),
            Field("ro", "reorder", Kind.OPT_FLOAT, lo=0.0, hi=1.0),
            Field("id", "run_id", _S),
        ),
    ),
    "hang": (HangCmd, (Field("i", "vehicle", _I), Field("id", "run_id", _S))),
}
"""Per kind: the message type and its fields in wire order (the msgpack map's key order)."""

_KEYS: dict[str, frozenset[str]] = {
    kind: frozenset({"v", "k"} | {f.key for f in fields} | {f.shape_key for f in fields} - {""})
    for kind, (_, fields) in WIRE.items()
}
_MAX_FIELDS = max(len(keys) for keys in _KEYS.values())


# ---- encode -------------------------------------------------------------------------------

_LE_F64 = np.dtype("<f8")


def _bin(arr: FloatArray) -> tuple[bytes, list[int]]:
    if type(arr) is np.ndarray and arr.dtype is _LE_F64 and arr.flags.c_contiguous:
        return arr.tobytes(), list(arr.shape)  # the usual case: already what goes on the wire
    a = np.asarray(arr)
    if a.dtype.kind not in "fiu":  # no bool, complex, object or string arrays
        raise TypeError(f"expected a real array, got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=_LE_F64)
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
}

# per kind, compiled from the table once: (key, shape key or "", attribute getter, converter)
_ENCODE_PLAN: dict[object, tuple[str, list[tuple[str, str, Callable[[Any], Any], Any]]]] = {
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
    for key, shape_key, get, convert in fields:
        if shape_key:
            wire[key], wire[shape_key] = convert(get(msg))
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
        _fail(RejectReason.MALFORMED, f"{what}: expected int, got {type(value).__name__}")
    if not lo <= value <= MAX_INT:
        _fail(RejectReason.MAGNITUDE, f"{what}: {value} outside [{lo}, {MAX_INT}]")
    return value


def _check_float(value: Any, what: str, lo: float, hi: float) -> float:
    if type(value) is float and lo <= value <= hi:
        return value  # the usual case: in range, hence finite (the bounds are finite)
    if isinstance(value, bool) or not isinstance(value, int | float):
        _fail(RejectReason.MALFORMED, f"{what}: expected number, got {type(value).__name__}")
    if isinstance(value, float) and not math.isfinite(value):
        _fail(RejectReason.NON_FINITE, f"{what}: {value}")
    if not lo <= value <= hi:
        _fail(RejectReason.MAGNITUDE, f"{what}: {value} outside [{lo}, {hi}]")
    return float(value)


def _typed(value: Any, what: str, expected: type, name: str) -> Any:
    if not isinstance(value, expected):
        _fail(RejectReason.MALFORMED, f"{what}: expected {name}, got {type(value).__name__}")
    return value


class _Reader:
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
            _fail(RejectReason.MALFORMED, f"{key}: shape must be a list of ints")
        return tuple(value)

    def array(self, f: Field) -> FloatArray:
        assert f.shape is not None
        expected = f.shape(self)
        raw, shape = self.wire[f.key], self.shape(f.shape_key)
        if not isinstance(raw, bytes):
            _fail(RejectReason.MALFORMED, f"{f.key}: expected bin, got {type(raw).__name__}")
        if shape != expected:
            _fail(RejectReason.SHAPE, f"{f.shape_key}: shape {shape}, expected {expected}")
        size = math.prod(expected)
        if len(raw) != 8 * size:
            _fail(RejectReason.SHAPE, f"{f.key}: {len(raw)} bytes for shape {expected}")
        arr: FloatArray = np.frombuffer(raw, dtype=_LE_F64).astype(np.float64).reshape(expected)
        # one pass for the usual case: max |x| is NaN when any element is, and +inf > max_abs;
        # only a failing array pays for telling NON_FINITE (checked first) from MAGNITUDE
        if size and not float(np.abs(arr).max()) <= self.limits.max_abs:
            if not np.isfinite(arr).all():
                _fail(RejectReason.NON_FINITE, f"{f.key}: NaN or Inf in array")
            _fail(RejectReason.MAGNITUDE, f"{f.key}: |value| > {self.limits.max_abs}")
        arr.setflags(write=False)
        return arr

    def enum(self, f: Field) -> Any:
        assert f.enum is not None
        value = _typed(self.wire[f.key], f.key, str, "str")
        member = _MEMBERS[f.enum].get(value)
        if member is None:
            _fail(RejectReason.SCHEMA, f"{f.key}: unknown value {value!r}")
        return member

    def int_map(self, f: Field) -> dict[Any, int]:
        value = _typed(self.wire[f.key], f.key, dict, "map")
        for k in value:
            if not isinstance(k, str):
                _fail(RejectReason.MALFORMED, f"{f.key}: map key of type {type(k).__name__}")
        if f.kind is Kind.COUNT_MAP:
            return {k: _check_int(v, f"{f.key}[{k}]", signed=True) for k, v in value.items()}
        out: dict[Any, int] = {}
        for k, v in value.items():
            if _ID_KEY_RE.fullmatch(k) is None:
                _fail(RejectReason.MALFORMED, f"{f.key}: key {k!r} is not a canonical vehicle id")
            out[_check_int(int(k), f"{f.key} key")] = _check_int(v, f"{f.key}[{k}]", signed=True)
        return out


def _field_reader(f: Field) -> Callable[[_Reader], Any]:
    """The check of one field, compiled from its table entry."""
    key, kind = f.key, f.kind
    if kind is Kind.INT:
        return lambda r: _check_int(r.wire[key], key)
    if kind in (Kind.FLOAT, Kind.OPT_FLOAT):
        lo, hi, optional = f.lo, f.hi, kind is Kind.OPT_FLOAT

        def number(r: _Reader) -> float | None:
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

        def floats(r: _Reader) -> tuple[float, ...]:
            m = r.limits.max_abs
            return tuple(
                _check_float(v, key, -m, m) for v in _typed(r.wire[key], key, list, "list")
            )

        return floats
    return lambda r: r.int_map(f)


_DECODE_PLAN: dict[
    str, tuple[Callable[..., Message], list[tuple[str, Callable[[_Reader], Any]]]]
] = {
    kind: (cls, [(f.attr, _field_reader(f)) for f in fields])
    for kind, (cls, fields) in WIRE.items()
}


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
            max_map_len=max(limits.max_items, _MAX_FIELDS),
            max_ext_len=0,
            ext_hook=_reject_ext,
        )
    except Exception as exc:  # ExtraData, StackError, ValueError, TypeError, RecursionError...
        _fail(RejectReason.MALFORMED, f"{type(exc).__name__}: {exc}")


def _kind_of(wire: dict[Any, Any]) -> str:
    """The kind of a wire map whose field names, version or kind are not the usual ones, or
    the first reason it is rejected, in this order."""
    for key in wire:
        if not isinstance(key, str):
            _fail(RejectReason.MALFORMED, f"field name of type {type(key).__name__}")
    if "v" not in wire:
        _fail(RejectReason.SCHEMA, "missing schema version 'v'")
    version = wire["v"]
    if isinstance(version, bool) or not isinstance(version, int):
        _fail(RejectReason.MALFORMED, f"v: expected int, got {type(version).__name__}")
    if version != SCHEMA_VERSION:
        _fail(RejectReason.VERSION, f"schema version {version}, expected {SCHEMA_VERSION}")
    if "k" not in wire:
        _fail(RejectReason.SCHEMA, "missing kind 'k'")
    kind = wire["k"]
    if not isinstance(kind, str):
        _fail(RejectReason.MALFORMED, f"k: expected str, got {type(kind).__name__}")
    if kind not in WIRE:
        _fail(RejectReason.SCHEMA, f"unknown kind {kind!r}")
    expected, present = _KEYS[kind], frozenset(wire)
    if present != expected:
        missing, unknown = sorted(expected - present), sorted(present - expected)
        _fail(RejectReason.SCHEMA, f"{kind}: missing fields {missing}, unknown fields {unknown}")
    return kind


def _decode(payload: bytes, limits: DecodeLimits) -> Message:
    if not isinstance(payload, bytes | bytearray | memoryview):
        _fail(RejectReason.MALFORMED, f"payload is {type(payload).__name__}, not bytes")
    size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    if size > limits.max_bytes:
        _fail(RejectReason.OVERSIZE, f"{size} bytes > {limits.max_bytes}")
    wire = _unpack(bytes(payload), limits)
    if not isinstance(wire, dict):
        _fail(RejectReason.MALFORMED, f"top level is {type(wire).__name__}, not a map")
    version, kind = wire.get("v"), wire.get("k")
    usual = type(version) is int and version == SCHEMA_VERSION and type(kind) is str
    if not (usual and kind in _KEYS and _KEYS[kind] == frozenset(wire)):
        kind = _kind_of(wire)
    cls, readers = _DECODE_PLAN[kind]
    r = _Reader(wire, limits)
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
