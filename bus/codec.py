"""The one codec: :mod:`bus.messages` types <-> bytes on the wire (the only module that imports
msgpack).

Wire format (schema version 1): one msgpack map with short string keys. Every message carries
``"v": 1`` (schema version) and ``"k"`` (kind: ``"plan"``, ``"tele"``, ``"start"``, ``"stop"``,
``"fault"``, ``"hang"``). Scalars are plain msgpack values (int, float64, bool, str, nil); enums
travel as their string value; a numpy array travels as raw little-endian float64 ``bin`` plus an
explicit shape field (a list of ints). Field keys per kind::

    plan   s sender, b boot, q seq, n step, t sent_at [s], x/xs states + shape (H+1, 4),
           u/us inputs + shape (H, 2), m mode, r rate_limited, g degraded
    tele   s sender, b boot, n step, t [s], x/xs state + shape (4,), a/as applied + shape (2,),
           m mode, fn faulty_neighbours, ln lost_neighbours, ia info_age {"<id>": age [steps]},
           ms solve_ms [ms], qs qp_status, fo fast_ok, so slow_ok, dm deadline_misses,
           qf qp_failures, sl step_late_ms [ms], c counters {name: count}, p problem, fl fast_latency_ms [ms]
    start  e epoch [s, wall clock], id run_id
    stop   r reason, id run_id
    fault  i vehicle, ch channel, a action, lat latency [s] or nil, loss probability or nil,
           dup probability or nil, ro probability or nil, id run_id
    hang   i vehicle (a test fault: that vehicle's control loop blocks), id run_id

Decoding treats every payload as untrusted: the size is checked before unpacking, the unpacker
runs with tight container limits and no extension types, and then the exact field set, every
type, every array shape and every value range is checked. :func:`decode` raises only
:class:`DecodeError`, whose :class:`RejectReason` says why.

Value ranges accepted by :func:`decode` (with :data:`DEFAULT_LIMITS`):

* integer ids, boot, seq, step and cumulative counts: ``0 <= x <= 2**53`` (so they survive a
  float64 / JSON round trip); ``info_age`` values and ``counters`` values: ``|x| <= 2**53``;
* floats on the shared time axis, durations in ms, latencies and every array element: finite
  and ``|x| <= limits.max_abs`` (``latency`` also ``>= 0``, ``loss`` in ``[0, 1]``);
* ``StartMsg.epoch`` is a wall-clock time (``time.time()``), so it has its own bound
  ``0 <= epoch <= limits.max_epoch``.

Decoded arrays are fresh float64 copies (native byte order, C-contiguous) marked read-only with
``setflags(write=False)``: a received plan cannot be mutated by accident and shares no memory
with the payload. Call ``.copy()`` to get a writeable array. Round trips are bit-exact.
"""

from __future__ import annotations

import math
import numbers
import operator
import re
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, NoReturn, TypeVar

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
    """Bounds applied by :func:`decode`.

    ``max_bytes`` bytes per payload; ``max_horizon`` steps per plan; ``max_abs`` bound on the
    magnitude of every float (metres, m/s, m/s^2, seconds, milliseconds); ``max_epoch`` bound on
    ``StartMsg.epoch`` (seconds since the Unix epoch); ``max_str_len`` UTF-8 bytes per string;
    ``max_items`` elements per list or map inside a message.

    The unpacker's limits are derived from these: ``bin`` values up to the size of a
    ``max_horizon`` states array (``8 * 4 * (max_horizon + 1)`` bytes), ``str`` up to
    ``max_str_len``, arrays and maps up to ``max_items`` entries, no extension types at all. So a
    plan longer than ``max_horizon`` is rejected as SHAPE, or as MALFORMED when its states
    ``bin`` is already beyond the unpacker's limit.
    """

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

_KIND_PLAN = "plan"
_KIND_TELE = "tele"
_KIND_START = "start"
_KIND_STOP = "stop"
_KIND_FAULT = "fault"
_KIND_HANG = "hang"

_FIELDS: dict[str, frozenset[str]] = {
    _KIND_PLAN: frozenset({"v", "k", "s", "b", "q", "n", "t", "x", "xs", "u", "us", "m", "r", "g"}),
    _KIND_TELE: frozenset({"v", "k", "s", "b", "n", "t", "x", "xs", "a", "as", "m", "fn", "ln"})
    | frozenset({"ia", "ms", "qs", "fo", "so", "dm", "qf", "sl", "c", "p", "fl"}),
    _KIND_START: frozenset({"v", "k", "e", "id"}),
    _KIND_STOP: frozenset({"v", "k", "r", "id"}),
    _KIND_FAULT: frozenset({"v", "k", "i", "ch", "a", "lat", "loss", "dup", "ro", "id"}),
    _KIND_HANG: frozenset({"v", "k", "i", "id"}),
}
_MAX_FIELDS = max(len(f) for f in _FIELDS.values())
_ID_KEY_RE = re.compile(r"0|[1-9][0-9]{0,15}")

_LE_F64 = np.dtype("<f8")
# value -> member of the enums decoded (what ``Enum(value)`` returns for a known value)
_MEMBERS: dict[object, dict[str, Any]] = {
    e: {m.value: m for m in e} for e in (VehicleMode, Channel, FaultAction)
}
_E = TypeVar("_E")


# ---------------------------------------------------------------------------------------------
# encode


def _array(arr: FloatArray) -> tuple[bytes, list[int]]:
    if type(arr) is np.ndarray and arr.dtype is _LE_F64 and arr.flags.c_contiguous:
        return arr.tobytes(), list(arr.shape)  # the usual case: already what goes on the wire
    a = np.asarray(arr)
    if a.dtype.kind not in "fiu":  # no bool, complex, object or string arrays
        raise TypeError(f"expected a real array, got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=_LE_F64)
    return a.tobytes(), [int(d) for d in a.shape]


# Each converter returns a plain Python value, or raises TypeError. The ``type(x) is ...``
# fast paths return exactly what the general path would for such a value.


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


def _opt_float(value: float | None) -> float | None:
    return None if value is None else _float(value)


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


_MODE_VALUES: dict[object, str] = {m: m.value for m in VehicleMode}


def _mode(value: VehicleMode) -> str:
    if type(value) is VehicleMode:
        return _MODE_VALUES[value]
    return VehicleMode(value).value  # ValueError for an unknown value


def _pack(wire: dict[str, Any]) -> bytes:
    """msgpack of ``wire`` with the codec's options, by this thread's reusable packer (a
    packer is not thread-safe; one that failed is replaced, so no partial buffer survives)."""
    packer: msgpack.Packer | None = getattr(_PACKERS, "packer", None)
    if packer is None:
        packer = _PACKERS.packer = _new_packer()
    try:
        packed: bytes = packer.pack(wire)
    except BaseException:
        _PACKERS.packer = _new_packer()
        raise
    return packed


def _new_packer() -> msgpack.Packer:
    return msgpack.Packer(use_bin_type=True, use_single_float=False, strict_types=True)


_PACKERS = threading.local()


def encode(msg: Message) -> bytes:
    """Serialize ``msg``. Numpy scalars are accepted wherever a Python number or bool is
    expected, and arrays of any float dtype, byte order or memory layout.

    Encoding checks types, not value ranges or shapes: :func:`decode` is the single validator,
    so ``decode(encode(msg))`` is how a sender can check a message. Raises TypeError for an
    object that is not one of the message types or a field of the wrong type (or an int beyond
    64 bits), ValueError for a bad enum value.
    """
    wire: dict[str, Any]
    if isinstance(msg, PlanMsg):
        x, xs = _array(msg.states)
        u, us = _array(msg.inputs)
        wire = {
            "v": SCHEMA_VERSION,
            "k": _KIND_PLAN,
            "s": _int(msg.sender),
            "b": _int(msg.boot),
            "q": _int(msg.seq),
            "n": _int(msg.step),
            "t": _float(msg.sent_at),
            "x": x,
            "xs": xs,
            "u": u,
            "us": us,
            "m": _mode(msg.mode),
            "r": _bool(msg.rate_limited),
            "g": _bool(msg.degraded),
        }
    elif isinstance(msg, TelemetryMsg):
        x, xs = _array(msg.state)
        a, as_ = _array(msg.applied)
        wire = {
            "v": SCHEMA_VERSION,
            "k": _KIND_TELE,
            "s": _int(msg.sender),
            "b": _int(msg.boot),
            "n": _int(msg.step),
            "t": _float(msg.t),
            "x": x,
            "xs": xs,
            "a": a,
            "as": as_,
            "m": _mode(msg.mode),
            "fn": [_int(v) for v in msg.faulty_neighbours],
            "ln": [_int(v) for v in msg.lost_neighbours],
            "ia": {str(_int(k)): _int(v) for k, v in msg.info_age.items()},
            "ms": _float(msg.solve_ms),
            "qs": _str(msg.qp_status),
            "fo": _bool(msg.fast_ok),
            "so": _bool(msg.slow_ok),
            "dm": _int(msg.deadline_misses),
            "qf": _int(msg.qp_failures),
            "sl": _float(msg.step_late_ms),
            "p": _str(msg.problem),
            "fl": [_float(v) for v in msg.fast_latency_ms],
            "c": {_str(k): _int(v) for k, v in msg.counters.items()},
        }
    elif isinstance(msg, StartMsg):
        wire = {
            "v": SCHEMA_VERSION,
            "k": _KIND_START,
            "e": _float(msg.epoch),
            "id": _str(msg.run_id),
        }
    elif isinstance(msg, StopMsg):
        wire = {
            "v": SCHEMA_VERSION,
            "k": _KIND_STOP,
            "r": _str(msg.reason),
            "id": _str(msg.run_id),
        }
    elif isinstance(msg, FaultCmd):
        wire = {
            "v": SCHEMA_VERSION,
            "k": _KIND_FAULT,
            "i": _int(msg.vehicle),
            "ch": Channel(msg.channel).value,
            "a": FaultAction(msg.action).value,
            "lat": _opt_float(msg.latency),
            "loss": _opt_float(msg.loss),
            "dup": _opt_float(msg.duplicate),
            "ro": _opt_float(msg.reorder),
            "id": _str(msg.run_id),
        }
    elif isinstance(msg, HangCmd):
        wire = {
            "v": SCHEMA_VERSION,
            "k": _KIND_HANG,
            "i": _int(msg.vehicle),
            "id": _str(msg.run_id),
        }
    else:
        raise TypeError(f"not a bus message: {type(msg).__name__}")
    try:
        return _pack(wire)
    except (OverflowError, ValueError) as exc:  # e.g. an int beyond 64 bits
        raise TypeError(f"cannot encode {type(msg).__name__}: {exc}") from exc


# ---------------------------------------------------------------------------------------------
# decode


def _fail(reason: RejectReason, detail: str) -> NoReturn:
    raise DecodeError(reason, detail)


def _reject_ext(code: int, data: bytes) -> NoReturn:
    raise ValueError(f"extension type {code} not allowed")


class _Reader:
    """Typed access to one decoded wire map, raising DecodeError on the first problem."""

    __slots__ = ("_limits", "_wire")

    def __init__(self, wire: dict[str, Any], limits: DecodeLimits) -> None:
        self._wire = wire
        self._limits = limits

    def _raw(self, key: str) -> Any:
        return self._wire[key]  # presence is guaranteed by the field-set check

    def int_(self, key: str, *, signed: bool = False) -> int:
        return _check_int(self._raw(key), key, signed=signed)

    def float_(self, key: str, *, lo: float | None = None, hi: float | None = None) -> float:
        return _check_float(self._raw(key), key, self._limits, lo=lo, hi=hi)

    def opt_float(
        self, key: str, *, lo: float | None = None, hi: float | None = None
    ) -> float | None:
        return None if self._raw(key) is None else self.float_(key, lo=lo, hi=hi)

    def bool_(self, key: str) -> bool:
        value = self._raw(key)
        if not isinstance(value, bool):
            _fail(RejectReason.MALFORMED, f"{key}: expected bool, got {type(value).__name__}")
        return value

    def str_(self, key: str) -> str:
        value = self._raw(key)
        if not isinstance(value, str):
            _fail(RejectReason.MALFORMED, f"{key}: expected str, got {type(value).__name__}")
        return value

    def enum(self, key: str, enum: Callable[[str], _E]) -> _E:
        value = self.str_(key)
        members = _MEMBERS.get(enum)
        if members is not None:
            member = members.get(value)
            if member is not None:
                return member  # type: ignore[no-any-return]  # what enum(value) returns
        try:
            return enum(value)
        except ValueError:
            _fail(RejectReason.SCHEMA, f"{key}: unknown value {value!r}")

    def float_list(self, key: str) -> tuple[float, ...]:
        value = self._raw(key)
        if not isinstance(value, list):
            _fail(RejectReason.MALFORMED, f"{key}: expected list, got {type(value).__name__}")
        return tuple(_check_float(v, key, self._limits) for v in value)

    def int_list(self, key: str) -> tuple[int, ...]:
        value = self._raw(key)
        if not isinstance(value, list):
            _fail(RejectReason.MALFORMED, f"{key}: expected list, got {type(value).__name__}")
        return tuple(_check_int(v, key) for v in value)

    def str_map(self, key: str) -> Mapping[str, Any]:
        value = self._raw(key)
        if not isinstance(value, dict):
            _fail(RejectReason.MALFORMED, f"{key}: expected map, got {type(value).__name__}")
        for k in value:
            if not isinstance(k, str):
                _fail(RejectReason.MALFORMED, f"{key}: map key of type {type(k).__name__}")
        return value

    def shape(self, key: str) -> tuple[int, ...]:
        value = self._raw(key)
        if type(value) is list and all(type(d) is int for d in value):
            return tuple(value)  # (the general check below accepts exactly these and more)
        if not isinstance(value, list) or not all(
            isinstance(d, int) and not isinstance(d, bool) for d in value
        ):
            _fail(RejectReason.MALFORMED, f"{key}: shape must be a list of ints")
        return tuple(value)

    def array(self, key: str, shape_key: str, expected: tuple[int, ...]) -> FloatArray:
        raw = self._raw(key)
        shape = self.shape(shape_key)
        if not isinstance(raw, bytes):
            _fail(RejectReason.MALFORMED, f"{key}: expected bin, got {type(raw).__name__}")
        if shape != expected:
            _fail(RejectReason.SHAPE, f"{shape_key}: shape {shape}, expected {expected}")
        size = math.prod(expected)
        if len(raw) != 8 * size:
            _fail(RejectReason.SHAPE, f"{key}: {len(raw)} bytes for shape {expected}")
        arr: FloatArray = np.frombuffer(raw, dtype=_LE_F64).astype(np.float64).reshape(expected)
        # one pass for the usual case: max |x| is NaN when any element is, and +inf > max_abs;
        # only a failing array pays for telling NON_FINITE (checked first) from MAGNITUDE
        if size and not float(np.abs(arr).max()) <= self._limits.max_abs:
            if not np.isfinite(arr).all():
                _fail(RejectReason.NON_FINITE, f"{key}: NaN or Inf in array")
            _fail(RejectReason.MAGNITUDE, f"{key}: |value| > {self._limits.max_abs}")
        arr.setflags(write=False)
        return arr


def _check_int(value: Any, what: str, *, signed: bool = False) -> int:
    if type(value) is int and (-MAX_INT if signed else 0) <= value <= MAX_INT:
        return value  # the usual case (the checks below accept it)
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(RejectReason.MALFORMED, f"{what}: expected int, got {type(value).__name__}")
    lo = -MAX_INT if signed else 0
    if not lo <= value <= MAX_INT:
        _fail(RejectReason.MAGNITUDE, f"{what}: {value} outside [{lo}, {MAX_INT}]")
    return value


def _check_float(
    value: Any,
    what: str,
    limits: DecodeLimits,
    *,
    lo: float | None = None,
    hi: float | None = None,
) -> float:
    lo = -limits.max_abs if lo is None else lo
    hi = limits.max_abs if hi is None else hi
    if type(value) is float and lo <= value <= hi:
        return value  # the usual case: in range, hence finite (the bounds are finite)
    if isinstance(value, bool) or not isinstance(value, int | float):
        _fail(RejectReason.MALFORMED, f"{what}: expected number, got {type(value).__name__}")
    if isinstance(value, float) and not math.isfinite(value):
        _fail(RejectReason.NON_FINITE, f"{what}: {value}")
    if not lo <= value <= hi:
        _fail(RejectReason.MAGNITUDE, f"{what}: {value} outside [{lo}, {hi}]")
    return float(value)


def _decode_plan(r: _Reader, limits: DecodeLimits) -> PlanMsg:
    sender = r.int_("s")
    boot = r.int_("b")
    seq = r.int_("q")
    step = r.int_("n")
    sent_at = r.float_("t")
    us = r.shape("us")
    if len(us) != 2 or us[1] != 2:
        _fail(RejectReason.SHAPE, f"us: inputs shape {us}, expected (H, 2)")
    horizon = us[0]
    if not 1 <= horizon <= limits.max_horizon:
        _fail(RejectReason.SHAPE, f"us: horizon {horizon} outside [1, {limits.max_horizon}]")
    states = r.array("x", "xs", (horizon + 1, 4))
    inputs = r.array("u", "us", (horizon, 2))
    return PlanMsg(
        sender=sender,
        boot=boot,
        seq=seq,
        step=step,
        sent_at=sent_at,
        states=states,
        inputs=inputs,
        mode=r.enum("m", VehicleMode),
        rate_limited=r.bool_("r"),
        degraded=r.bool_("g"),
    )


def _decode_tele(r: _Reader, limits: DecodeLimits) -> TelemetryMsg:
    sender = r.int_("s")
    boot = r.int_("b")
    step = r.int_("n")
    t = r.float_("t")
    state = r.array("x", "xs", (4,))
    applied = r.array("a", "as", (2,))
    mode = r.enum("m", VehicleMode)
    faulty = r.int_list("fn")
    lost = r.int_list("ln")
    info_age: dict[int, int] = {}
    for k, v in r.str_map("ia").items():
        if _ID_KEY_RE.fullmatch(k) is None:
            _fail(RejectReason.MALFORMED, f"ia: key {k!r} is not a canonical vehicle id")
        info_age[_check_int(int(k), "ia key")] = _check_int(v, f"ia[{k}]", signed=True)
    counters = {k: _check_int(v, f"c[{k}]", signed=True) for k, v in r.str_map("c").items()}
    return TelemetryMsg(
        sender=sender,
        boot=boot,
        step=step,
        t=t,
        state=state,
        applied=applied,
        mode=mode,
        faulty_neighbours=faulty,
        lost_neighbours=lost,
        info_age=info_age,
        solve_ms=r.float_("ms"),
        qp_status=r.str_("qs"),
        fast_ok=r.bool_("fo"),
        slow_ok=r.bool_("so"),
        deadline_misses=r.int_("dm"),
        qp_failures=r.int_("qf"),
        step_late_ms=r.float_("sl"),
        problem=r.str_("p"),
        fast_latency_ms=r.float_list("fl"),
        counters=counters,
    )


def _decode_start(r: _Reader, limits: DecodeLimits) -> StartMsg:
    return StartMsg(epoch=r.float_("e", lo=0.0, hi=limits.max_epoch), run_id=r.str_("id"))


def _decode_stop(r: _Reader, limits: DecodeLimits) -> StopMsg:
    return StopMsg(reason=r.str_("r"), run_id=r.str_("id"))


def _decode_fault(r: _Reader, limits: DecodeLimits) -> FaultCmd:
    return FaultCmd(
        vehicle=r.int_("i"),
        channel=r.enum("ch", Channel),
        action=r.enum("a", FaultAction),
        latency=r.opt_float("lat", lo=0.0),
        loss=r.opt_float("loss", lo=0.0, hi=1.0),
        duplicate=r.opt_float("dup", lo=0.0, hi=1.0),
        reorder=r.opt_float("ro", lo=0.0, hi=1.0),
        run_id=r.str_("id"),
    )


def _decode_hang(r: _Reader, limits: DecodeLimits) -> HangCmd:
    return HangCmd(vehicle=r.int_("i"), run_id=r.str_("id"))


_DECODERS: dict[str, Callable[[_Reader, DecodeLimits], Message]] = {
    _KIND_PLAN: _decode_plan,
    _KIND_TELE: _decode_tele,
    _KIND_START: _decode_start,
    _KIND_STOP: _decode_stop,
    _KIND_FAULT: _decode_fault,
    _KIND_HANG: _decode_hang,
}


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


def _decode(payload: bytes, limits: DecodeLimits) -> Message:
    if not isinstance(payload, bytes | bytearray | memoryview):
        _fail(RejectReason.MALFORMED, f"payload is {type(payload).__name__}, not bytes")
    size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    if size > limits.max_bytes:
        _fail(RejectReason.OVERSIZE, f"{size} bytes > {limits.max_bytes}")
    wire = _unpack(bytes(payload), limits)
    if not isinstance(wire, dict):
        _fail(RejectReason.MALFORMED, f"top level is {type(wire).__name__}, not a map")
    # the usual case: the right version, a known kind and exactly its field names (all str,
    # since they equal a set of str); anything else takes the checks below, in their order
    version, kind = wire.get("v"), wire.get("k")
    if type(version) is int and version == SCHEMA_VERSION and type(kind) is str:
        fields = _FIELDS.get(kind)
        if fields is not None and fields == frozenset(wire):
            return _DECODERS[kind](_Reader(wire, limits), limits)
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
    decoder = _DECODERS.get(kind)
    if decoder is None:
        _fail(RejectReason.SCHEMA, f"unknown kind {kind!r}")
    expected = _FIELDS[kind]
    present = frozenset(wire)
    if present != expected:
        missing = sorted(expected - present)
        unknown = sorted(present - expected)
        _fail(RejectReason.SCHEMA, f"{kind}: missing fields {missing}, unknown fields {unknown}")
    return decoder(_Reader(wire, limits), limits)


def decode(payload: bytes, limits: DecodeLimits = DEFAULT_LIMITS) -> Message:
    """Parse and validate one untrusted payload.

    Raises :class:`DecodeError` (and nothing else) if the payload is rejected; see the module
    docstring for the wire format and the accepted ranges.
    """
    try:
        return _decode(payload, limits)
    except DecodeError:
        raise
    except Exception as exc:  # a validator bug must not crash the receiver
        raise DecodeError(
            RejectReason.MALFORMED, f"internal validation error: {type(exc).__name__}: {exc}"
        ) from exc
