"""The wire format: the field table :data:`WIRE` of every message kind.

Per kind (``plan``, ``tele``, ``start``, ``stop``, ``fault``, ``hang``): the message type of
:mod:`bus.messages` and its fields in wire order, each a short key, the message attribute it
carries (units those of :mod:`bus.messages`) and how it travels (:class:`Kind`). Encoding and
decoding are compiled from it in :mod:`bus.codec`. See ``docs/protocol.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum, StrEnum
from typing import Protocol

import numpy as np

from bus.decode_limits import DecodeLimits, RejectReason, reject
from bus.messages import (
    Channel,
    FaultAction,
    FaultCmd,
    HangCmd,
    Message,
    PlanMsg,
    StartMsg,
    StopMsg,
    TelemetryMsg,
    VehicleMode,
)

__all__ = [
    "FIELD_KEYS",
    "LE_F64",
    "MAX_FIELDS",
    "MAX_STEP_SET",
    "OPTIONAL_KEYS",
    "SCHEMA_VERSION",
    "WIRE",
    "Field",
    "Kind",
    "ShapeReader",
]

SCHEMA_VERSION = 1
MAX_STEP_SET = 16
"""The most steps one entry of a :attr:`Kind.STEP_SETS` field may list."""
LE_F64 = np.dtype("<f8")
"""The dtype of every array on the wire: little-endian float64."""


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
    STEP_SETS = "map id -> list of steps"  # steps >= -1 (-1: the start), at most MAX_STEP_SET


class ShapeReader(Protocol):
    """What a field's shape function reads: the decoder's limits and a checked shape."""

    limits: DecodeLimits

    def shape(self, key: str) -> tuple[int, ...]: ...


Shape = Callable[[ShapeReader], tuple[int, ...]]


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
    optional: bool = False  # absent from the wire map when the attribute is None


def _plan_horizon(r: ShapeReader) -> int:
    """The plan's horizon H, from its inputs' shape ``us`` = (H, 2), checked."""
    us = r.shape("us")
    if len(us) != 2 or us[1] != 2:
        reject(RejectReason.SHAPE, f"us: inputs shape {us}, expected (H, 2)")
    if not 1 <= us[0] <= r.limits.max_horizon:
        reject(RejectReason.SHAPE, f"us: horizon {us[0]} outside [1, {r.limits.max_horizon}]")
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
            Field("pa", "acks", Kind.STEP_SETS, optional=True),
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

FIELD_KEYS: dict[str, frozenset[str]] = {
    kind: frozenset(
        {"v", "k"}
        | {f.key for f in fields if not f.optional}
        | {f.shape_key for f in fields} - {""}
    )
    for kind, (_, fields) in WIRE.items()
}
"""Per kind: every key its wire map must have (``v``, ``k``, the fields and the shape keys)."""
OPTIONAL_KEYS: dict[str, frozenset[str]] = {
    kind: frozenset(f.key for f in fields if f.optional) for kind, (_, fields) in WIRE.items()
}
"""Per kind: the keys its wire map may have besides :data:`FIELD_KEYS`."""
MAX_FIELDS = max(len(FIELD_KEYS[kind] | OPTIONAL_KEYS[kind]) for kind in WIRE)
"""The most keys any kind's map has."""
