"""The codec: exact round trips, the pinned wire format, and rejection of hostile payloads.

Crafting hostile payloads needs a msgpack packer, so this test (unlike production code outside
bus.codec) imports msgpack directly.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import struct
import threading
import tracemalloc
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from bus.codec import (
    DEFAULT_LIMITS,
    MAX_INT,
    WIRE,
    DecodeError,
    DecodeLimits,
    RejectReason,
    decode,
    encode,
)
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
from bus.wire import OPTIONAL_KEYS

# -- strategies --------------------------------------------------------------------------------

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
u53 = st.integers(min_value=0, max_value=MAX_INT)
s53 = st.integers(min_value=-MAX_INT, max_value=MAX_INT)
small_text = st.text(max_size=30)


def float_arrays(shape: tuple[int, ...]) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, shape, elements=finite)


plane_acks = st.dictionaries(
    st.integers(min_value=0, max_value=MAX_INT),
    st.lists(st.integers(min_value=-1, max_value=MAX_INT), max_size=16).map(tuple),
    max_size=8,
)


@st.composite
def plans(draw: st.DrawFn, max_horizon: int = 12) -> PlanMsg:
    h = draw(st.integers(min_value=1, max_value=max_horizon))
    return PlanMsg(
        sender=draw(u53),
        boot=draw(u53),
        seq=draw(u53),
        step=draw(u53),
        sent_at=draw(finite),
        states=draw(float_arrays((h + 1, 4))),
        inputs=draw(float_arrays((h, 2))),
        mode=draw(st.sampled_from(VehicleMode)),
        rate_limited=draw(st.booleans()),
        degraded=draw(st.booleans()),
        acks=draw(st.one_of(st.none(), plane_acks)),
    )


telemetries = st.builds(
    TelemetryMsg,
    sender=u53,
    boot=u53,
    step=u53,
    t=finite,
    state=float_arrays((4,)),
    applied=float_arrays((2,)),
    mode=st.sampled_from(VehicleMode),
    faulty_neighbours=st.lists(u53, max_size=8).map(tuple),
    lost_neighbours=st.lists(u53, max_size=8).map(tuple),
    info_age=st.dictionaries(u53, s53, max_size=8),
    solve_ms=finite,
    qp_status=small_text,
    fast_ok=st.booleans(),
    slow_ok=st.booleans(),
    deadline_misses=u53,
    qp_failures=u53,
    step_late_ms=finite,
    counters=st.dictionaries(small_text, s53, max_size=8),
)
starts = st.builds(StartMsg, epoch=st.floats(min_value=0.0, max_value=1e10), run_id=small_text)
stops = st.builds(StopMsg, reason=small_text, run_id=small_text)
faults = st.builds(
    FaultCmd,
    vehicle=u53,
    channel=st.sampled_from(Channel),
    action=st.sampled_from(FaultAction),
    latency=st.none() | st.floats(min_value=0.0, max_value=1e6),
    loss=st.none() | st.floats(min_value=0.0, max_value=1.0),
    duplicate=st.none() | st.floats(min_value=0.0, max_value=1.0),
    reorder=st.none() | st.floats(min_value=0.0, max_value=1.0),
    run_id=small_text,
)
hangs = st.builds(HangCmd, vehicle=u53, run_id=small_text)
messages: st.SearchStrategy[Message] = st.one_of(plans(), telemetries, starts, stops, faults, hangs)


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def assert_same(a: Message, b: Message) -> None:
    """Field-by-field equality, floats and arrays compared bit for bit (so -0.0 != 0.0)."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray), f.name
            assert y.dtype == np.float64, f.name
            assert y.shape == x.shape, f.name
            assert y.astype("<f8").tobytes() == x.astype("<f8").tobytes(), f.name
        elif isinstance(x, float):
            assert type(y) is float, f.name
            assert _bits(y) == _bits(x), f.name
        else:
            assert type(y) is type(x), f.name
            assert y == x, f.name
            if isinstance(x, dict):
                assert [type(k) for k in y] == [type(k) for k in x], f.name


def wire(msg: Message) -> dict[str, Any]:
    out = msgpack.unpackb(encode(msg), raw=False)
    assert isinstance(out, dict)
    return out


def pack(obj: Any) -> bytes:
    out = msgpack.packb(obj, use_bin_type=True)
    assert isinstance(out, bytes)
    return out


def reject_reason(payload: bytes, limits: DecodeLimits = DEFAULT_LIMITS) -> RejectReason:
    with pytest.raises(DecodeError) as info:
        decode(payload, limits)
    assert not info.value.detail.startswith("internal"), info.value.detail
    return info.value.reason


def sample_plan(h: int = 3) -> PlanMsg:
    states = np.arange((h + 1) * 4, dtype=np.float64).reshape(h + 1, 4) * 0.5 - 1.0
    inputs = np.linspace(-2.0, 2.0, h * 2).reshape(h, 2)
    return PlanMsg(7, 12345, 9, 40, 4.0, states, inputs, VehicleMode.NEIGHBOUR_FAULTY, True)


def sample_tele() -> TelemetryMsg:
    return TelemetryMsg(
        sender=2,
        boot=99,
        step=5,
        t=0.5,
        state=np.array([1.0, -2.0, 0.25, 0.0]),
        applied=np.array([0.1, -0.1]),
        mode=VehicleMode.FAULTY,
        faulty_neighbours=(1, 3),
        lost_neighbours=(4,),
        info_age={1: 0, 3: 2},
        solve_ms=3.5,
        qp_status="solved",
        fast_ok=False,
        slow_ok=True,
        deadline_misses=1,
        qp_failures=0,
        step_late_ms=0.2,
        counters={"rx": 10, "rejected_stale": 2},
    )


SAMPLES: list[Message] = [
    sample_plan(),
    sample_tele(),
    StartMsg(epoch=1.7e9, run_id="run-42"),
    StopMsg(reason="done"),
    FaultCmd(vehicle=3, channel=Channel.FAST, action=FaultAction.DEGRADE, latency=0.3, loss=0.1),
    FaultCmd(2, Channel.FAST, FaultAction.DEGRADE, duplicate=0.1, reorder=0.25),
]


# -- round trips -------------------------------------------------------------------------------


@settings(max_examples=300)
@given(messages)
def test_round_trip_is_exact(msg: Message) -> None:
    payload = encode(msg)
    assert isinstance(payload, bytes)
    assert len(payload) <= DEFAULT_LIMITS.max_bytes
    back = decode(payload)
    assert_same(msg, back)
    assert encode(back) == payload  # canonical: re-encoding gives the same bytes


@settings(max_examples=30)
@given(plans(max_horizon=200))
def test_round_trip_plans_up_to_max_horizon(msg: PlanMsg) -> None:
    assert_same(msg, decode(encode(msg)))


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_samples(msg: Message) -> None:
    assert_same(msg, decode(encode(msg)))


def test_special_floats_survive_bitwise() -> None:
    tiny = 5e-324  # smallest subnormal
    states = np.array([[-0.0, tiny, -tiny, 1e6], [-1e6, 0.1, 1 / 3, math.pi]])
    msg = PlanMsg(0, 0, 0, 0, -0.0, states, np.array([[tiny, -0.0]]))
    back = decode(encode(msg))
    assert isinstance(back, PlanMsg)
    assert back.states.tobytes() == states.tobytes()
    assert _bits(back.sent_at) == _bits(-0.0)


def test_plan_at_max_horizon_fits_in_max_bytes() -> None:
    h = DEFAULT_LIMITS.max_horizon
    msg = PlanMsg(1, 2, 3, 4, 5.0, np.full((h + 1, 4), -1e6), np.full((h, 2), 1e6))
    payload = encode(msg)
    assert len(payload) < DEFAULT_LIMITS.max_bytes
    back = decode(payload)
    assert isinstance(back, PlanMsg)
    assert back.horizon == h


def test_decoded_arrays_are_read_only_native_copies() -> None:
    payload = encode(sample_plan())
    back = decode(payload)
    assert isinstance(back, PlanMsg)
    for arr in (back.states, back.inputs):
        assert not arr.flags.writeable
        assert arr.flags.c_contiguous
        assert arr.dtype == np.float64
        assert arr.dtype.isnative
        assert not np.shares_memory(arr, np.frombuffer(payload, dtype=np.uint8))
        with pytest.raises(ValueError):
            arr[0, 0] = 1.0
        writable = arr.copy()
        writable[0, 0] = 42.0
        assert writable[0, 0] == 42.0


def test_encode_accepts_numpy_scalars_and_odd_arrays() -> None:
    base = sample_plan(2)
    states_big_endian = base.states.astype(">f8")
    inputs_strided = np.repeat(base.inputs, 2, axis=0)[::2]  # a non-contiguous view
    assert not inputs_strided.flags.c_contiguous
    odd = PlanMsg(
        sender=np.int64(7),  # type: ignore[arg-type]
        boot=np.uint32(12345),  # type: ignore[arg-type]
        seq=np.int16(9),  # type: ignore[arg-type]
        step=np.int64(40),  # type: ignore[arg-type]
        sent_at=np.float64(4.0),
        states=states_big_endian,
        inputs=inputs_strided,
        mode=base.mode,
        rate_limited=np.bool_(True),  # type: ignore[arg-type]
    )
    assert encode(odd) == encode(base)
    tele = dataclasses.replace(
        sample_tele(),
        state=sample_tele().state.astype(np.float32),
        faulty_neighbours=(np.int64(1), np.int64(3)),  # type: ignore[arg-type]
        info_age={np.int64(1): np.int64(0), 3: 2},  # type: ignore[dict-item]
    )
    assert encode(tele) == encode(sample_tele())


def test_encode_rejects_non_messages_and_unrepresentable_values() -> None:
    with pytest.raises(TypeError):
        encode("hello")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        encode(dataclasses.replace(sample_plan(), seq=2**64))
    bad_fields: list[tuple[Message, dict[str, Any]]] = [
        (sample_plan(), {"seq": 1.5}),
        (sample_plan(), {"sender": True}),
        (sample_plan(), {"sent_at": "4.0"}),
        (sample_plan(), {"rate_limited": 1}),
        (sample_plan(), {"states": sample_plan().states.astype(complex)}),
        (sample_plan(), {"inputs": np.array([["a", "b"]])}),
        (sample_tele(), {"qp_status": None}),
        (sample_tele(), {"counters": {1: 2}}),
        (sample_tele(), {"faulty_neighbours": (1.0,)}),
        (StartMsg(1.0, "r"), {"epoch": None}),
        (SAMPLES[4], {"loss": "0.1"}),
    ]
    for msg, change in bad_fields:
        with pytest.raises(TypeError):
            encode(dataclasses.replace(msg, **change))  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        encode(dataclasses.replace(sample_plan(), mode="panic"))  # type: ignore[arg-type]


# -- the wire format ---------------------------------------------------------------------------


def test_wire_format_is_pinned() -> None:
    assert wire(StopMsg("bye", "r1")) == {"v": 1, "k": "stop", "r": "bye", "id": "r1"}
    assert wire(HangCmd(3, "r1")) == {"v": 1, "k": "hang", "i": 3, "id": "r1"}
    assert wire(StartMsg(1.5, "r1")) == {"v": 1, "k": "start", "e": 1.5, "id": "r1"}
    assert wire(FaultCmd(2, Channel.SLOW, FaultAction.FAIL, run_id="r1")) == {
        "v": 1,
        "k": "fault",
        "i": 2,
        "ch": "slow",
        "a": "fail",
        "lat": None,
        "loss": None,
        "dup": None,
        "ro": None,
        "id": "r1",
    }
    plan = sample_plan(3)
    w = wire(plan)
    assert set(w) == {"v", "k", "s", "b", "q", "n", "t", "x", "xs", "u", "us", "m", "r", "g"}
    assert (w["v"], w["k"], w["s"], w["b"], w["q"], w["n"], w["t"]) == (
        1,
        "plan",
        7,
        12345,
        9,
        40,
        4.0,
    )
    assert w["x"] == plan.states.astype("<f8").tobytes()
    assert w["xs"] == [4, 4]
    assert w["u"] == plan.inputs.astype("<f8").tobytes()
    assert w["us"] == [3, 2]
    assert (w["m"], w["r"]) == ("neighbour_faulty", True)
    t = wire(sample_tele())
    assert t["k"] == "tele"
    assert t["ia"] == {"1": 0, "3": 2}
    assert t["c"] == {"rx": 10, "rejected_stale": 2}
    assert t["fn"] == [1, 3]
    assert (t["xs"], t["as"]) == ([4], [2])


# sha256 of encode(SAMPLES[i]) as the codec produced it before its fast paths: the
# bytes on the wire must never change without a schema version bump
PINNED_SHA256 = [
    "8a782bbca18514cb881bcfa2dbcac2546232da5581de385f1e7fa67566025418",
    "3a4652ce2614474f2e6e2542ee04cc15eb6c8b1a6cade1c7700b78c35668b4df",
    "acb28001617cc14e53c2305fcf94f2df1e39d689564db974806fe4ca56feb35f",
    "f3cdb8d590ae1889f28c3ad4b960a0696c750ea464acbbf09c46c04e037cadfc",
    "cd48a3b2d3d58d7db08b4cfa5616432f21971a3070e98baff46712e7e8a7b8cd",
    "9f64dd1f8d85953c22619be7d1061c0e1b7b4dc6804b2f60d82da46c3934bc07",
]
PINNED_PLAN_H1 = (
    "8ea17601a16ba4706c616ea17307a162cd3039a17109a16e28a174cb4010000000000000a178c440000000000000"
    "f0bf000000000000e0bf0000000000000000000000000000e03f000000000000f03f000000000000f83f00000000"
    "000000400000000000000440a27873920204a175c41000000000000000c00000000000000040a27573920102a16d"
    "b06e65696768626f75725f6661756c7479a172c3a167c2"
)


def test_wire_bytes_are_pinned() -> None:
    assert encode(sample_plan(1)).hex() == PINNED_PLAN_H1
    assert [hashlib.sha256(encode(m)).hexdigest() for m in SAMPLES] == PINNED_SHA256


def _reference_wire(msg: Message) -> dict[str, Any]:
    """The wire map of ``msg`` built the plain way (every value converted explicitly), in the
    codec's key order."""

    def arr(a: np.ndarray) -> tuple[bytes, list[int]]:
        b = np.ascontiguousarray(a, dtype="<f8")
        return b.tobytes(), [int(d) for d in b.shape]

    if isinstance(msg, PlanMsg):
        x, xs = arr(msg.states)
        u, us = arr(msg.inputs)
        plan: dict[str, Any] = {
            "v": 1,
            "k": "plan",
            "s": int(msg.sender),
            "b": int(msg.boot),
            "q": int(msg.seq),
            "n": int(msg.step),
            "t": float(msg.sent_at),
            "x": x,
            "xs": xs,
            "u": u,
            "us": us,
            "m": VehicleMode(msg.mode).value,
            "r": bool(msg.rate_limited),
            "g": bool(msg.degraded),
        }
        if msg.acks is not None:
            plan["pa"] = {str(int(k)): [int(t) for t in v] for k, v in msg.acks.items()}
        return plan
    if isinstance(msg, TelemetryMsg):
        x, xs = arr(msg.state)
        a, as_ = arr(msg.applied)
        return {
            "v": 1,
            "k": "tele",
            "s": int(msg.sender),
            "b": int(msg.boot),
            "n": int(msg.step),
            "t": float(msg.t),
            "x": x,
            "xs": xs,
            "a": a,
            "as": as_,
            "m": VehicleMode(msg.mode).value,
            "fn": [int(v) for v in msg.faulty_neighbours],
            "ln": [int(v) for v in msg.lost_neighbours],
            "ia": {str(int(k)): int(v) for k, v in msg.info_age.items()},
            "ms": float(msg.solve_ms),
            "qs": str(msg.qp_status),
            "fo": bool(msg.fast_ok),
            "so": bool(msg.slow_ok),
            "dm": int(msg.deadline_misses),
            "qf": int(msg.qp_failures),
            "sl": float(msg.step_late_ms),
            "p": str(msg.problem),
            "fl": [float(v) for v in msg.fast_latency_ms],
            "c": {str(k): int(v) for k, v in msg.counters.items()},
        }
    if isinstance(msg, StartMsg):
        return {"v": 1, "k": "start", "e": float(msg.epoch), "id": str(msg.run_id)}
    if isinstance(msg, StopMsg):
        return {"v": 1, "k": "stop", "r": str(msg.reason), "id": str(msg.run_id)}
    if isinstance(msg, HangCmd):
        return {"v": 1, "k": "hang", "i": int(msg.vehicle), "id": str(msg.run_id)}
    assert isinstance(msg, FaultCmd)
    return {
        "v": 1,
        "k": "fault",
        "i": int(msg.vehicle),
        "ch": Channel(msg.channel).value,
        "a": FaultAction(msg.action).value,
        "lat": None if msg.latency is None else float(msg.latency),
        "loss": None if msg.loss is None else float(msg.loss),
        "dup": None if msg.duplicate is None else float(msg.duplicate),
        "ro": None if msg.reorder is None else float(msg.reorder),
        "id": str(msg.run_id),
    }


@settings(max_examples=300)
@given(messages)
def test_encode_is_msgpack_of_the_plain_wire_map(msg: Message) -> None:
    """The encoder's fast paths (plain ints, floats, bools, native contiguous float64 arrays,
    a reused packer) produce the bytes of the plain conversion, byte for byte."""
    expected = msgpack.packb(
        _reference_wire(msg), use_bin_type=True, use_single_float=False, strict_types=True
    )
    assert encode(msg) == expected


def test_encode_after_a_failed_encode_is_unaffected() -> None:
    """The reused packer leaves nothing behind from an encode that raised."""
    good = sample_tele()
    expected = encode(good)
    for bad in (
        dataclasses.replace(sample_plan(), seq=2**64),
        dataclasses.replace(good, counters={"rx": 2**70}),
        dataclasses.replace(good, counters={"rx": "1"}),  # type: ignore[dict-item]
    ):
        with pytest.raises(TypeError):
            encode(bad)
        assert encode(good) == expected


def test_encode_from_several_threads_gives_the_same_bytes() -> None:
    msgs = [sample_plan(h) for h in range(1, 9)] + [sample_tele()]
    expected = [encode(m) for m in msgs]
    errors: list[str] = []

    def work() -> None:
        for _ in range(200):
            for m, e in zip(msgs, expected, strict=True):
                if encode(m) != e:
                    errors.append(type(m).__name__)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []


def test_encode_takes_the_general_path_for_odd_values() -> None:
    """Values outside the fast paths (an ndarray subclass, float32, a non-native byte order,
    a Fortran-ordered array, a str-valued mode, a str subclass) encode to the same bytes."""

    class Arr(np.ndarray):
        pass

    class Text(str):
        pass

    base = sample_plan(3)
    odd = dataclasses.replace(
        base,
        states=np.asfortranarray(base.states),
        inputs=base.inputs.view(Arr),
        mode="neighbour_faulty",  # type: ignore[arg-type]
    )
    assert encode(odd) == encode(base)
    tele = sample_tele()
    odd_tele = dataclasses.replace(
        tele,
        state=tele.state.astype(">f8"),
        qp_status=Text("solved"),
        problem=Text("P1"),
        counters={Text("rx"): 10, "rejected_stale": 2},
    )
    assert encode(odd_tele) == encode(tele)


def test_decode_accepts_int_for_float_fields() -> None:
    w = wire(sample_plan())
    w["t"] = 4
    back = decode(pack(w))
    assert isinstance(back, PlanMsg)
    assert back.sent_at == 4.0
    assert type(back.sent_at) is float


def test_decode_accepts_bytearray_and_memoryview() -> None:
    payload = encode(sample_tele())
    assert_same(decode(bytearray(payload)), sample_tele())  # type: ignore[arg-type]
    assert_same(decode(memoryview(payload)), sample_tele())  # type: ignore[arg-type]


# -- every reject reason from a crafted payload --------------------------------------------------


def _mutated(msg: Message, **changes: Any) -> bytes:
    w = wire(msg)
    for key, value in changes.items():
        if value is _DELETE:
            del w[key]
        else:
            w[key] = value
    return pack(w)


_DELETE = object()
_P = sample_plan(3)
_T = sample_tele()
_F = SAMPLES[4]
_S = SAMPLES[2]


def _bin(values: list[float]) -> bytes:
    return np.array(values, dtype="<f8").tobytes()


CASES: list[tuple[str, Callable[[], bytes], RejectReason]] = [
    # OVERSIZE
    ("oversize-zeros", lambda: b"\x00" * (64 * 1024 + 1), RejectReason.OVERSIZE),
    ("oversize-nesting", lambda: b"\x91" * 100_000, RejectReason.OVERSIZE),
    # MALFORMED: not msgpack, trailing bytes, wrong types
    ("empty", lambda: b"", RejectReason.MALFORMED),
    ("never-used-byte", lambda: b"\xc1", RejectReason.MALFORMED),
    ("truncated", lambda: encode(_P)[:-1], RejectReason.MALFORMED),
    ("trailing-bytes", lambda: encode(_P) + b"\xc0", RejectReason.MALFORMED),
    ("two-messages", lambda: encode(StopMsg()) + encode(StopMsg()), RejectReason.MALFORMED),
    ("top-level-list", lambda: pack([1, "plan"]), RejectReason.MALFORMED),
    ("top-level-int", lambda: pack(1), RejectReason.MALFORMED),
    ("bin-field-name", lambda: pack({b"v": 1, "k": "stop", "r": ""}), RejectReason.MALFORMED),
    ("int-field-name", lambda: pack({1: 1}), RejectReason.MALFORMED),
    ("bad-utf8", lambda: b"\x83\xa1v\x01\xa1k\xa4stop\xa1r\xa2\xff\xfe", RejectReason.MALFORMED),
    ("version-as-str", lambda: _mutated(_P, v="1"), RejectReason.MALFORMED),
    ("version-as-bool", lambda: _mutated(_P, v=True), RejectReason.MALFORMED),
    ("version-as-float", lambda: _mutated(_P, v=1.0), RejectReason.MALFORMED),
    ("bin-twin-of-a-field", lambda: pack({**wire(_P), b"g": False}), RejectReason.MALFORMED),
    ("kind-as-int", lambda: _mutated(_P, k=1), RejectReason.MALFORMED),
    ("sender-bool", lambda: _mutated(_P, s=True), RejectReason.MALFORMED),
    ("sender-float", lambda: _mutated(_P, s=7.0), RejectReason.MALFORMED),
    ("sender-nil", lambda: _mutated(_P, s=None), RejectReason.MALFORMED),
    ("time-str", lambda: _mutated(_P, t="4.0"), RejectReason.MALFORMED),
    ("time-bool", lambda: _mutated(_P, t=False), RejectReason.MALFORMED),
    ("rate-limited-int", lambda: _mutated(_P, r=1), RejectReason.MALFORMED),
    ("states-as-list", lambda: _mutated(_P, x=[0.0] * 16), RejectReason.MALFORMED),
    ("states-as-str", lambda: _mutated(_P, x="abc"), RejectReason.MALFORMED),
    ("shape-as-str", lambda: _mutated(_P, xs="4,4"), RejectReason.MALFORMED),
    ("shape-float-dims", lambda: _mutated(_P, xs=[4.0, 4.0]), RejectReason.MALFORMED),
    ("mode-as-int", lambda: _mutated(_P, m=0), RejectReason.MALFORMED),
    ("status-as-bin", lambda: _mutated(_T, qs=b"solved"), RejectReason.MALFORMED),
    ("neighbours-not-list", lambda: _mutated(_T, fn=3), RejectReason.MALFORMED),
    ("neighbours-floats", lambda: _mutated(_T, fn=[1.0]), RejectReason.MALFORMED),
    ("info-age-list", lambda: _mutated(_T, ia=[1, 2]), RejectReason.MALFORMED),
    ("info-age-key-text", lambda: _mutated(_T, ia={"one": 1}), RejectReason.MALFORMED),
    ("info-age-key-padded", lambda: _mutated(_T, ia={"01": 1}), RejectReason.MALFORMED),
    ("info-age-key-negative", lambda: _mutated(_T, ia={"-1": 1}), RejectReason.MALFORMED),
    ("info-age-value-float", lambda: _mutated(_T, ia={"1": 1.5}), RejectReason.MALFORMED),
    ("info-age-int-key", lambda: _mutated(_T, ia={1: 1}), RejectReason.MALFORMED),
    ("counters-bin-key", lambda: _mutated(_T, c={b"rx": 1}), RejectReason.MALFORMED),
    ("counters-value-str", lambda: _mutated(_T, c={"rx": "1"}), RejectReason.MALFORMED),
    ("fault-latency-str", lambda: _mutated(_F, lat="0.3"), RejectReason.MALFORMED),
    ("start-run-id-int", lambda: _mutated(_S, id=3), RejectReason.MALFORMED),
    ("ext-type", lambda: _mutated(_P, t=msgpack.ExtType(5, b"abc")), RejectReason.MALFORMED),
    ("timestamp-ext", lambda: _mutated(_P, t=msgpack.Timestamp(1, 0)), RejectReason.MALFORMED),
    ("long-string", lambda: _mutated(_T, qs="x" * 2000), RejectReason.MALFORMED),
    # VERSION
    ("version-2", lambda: _mutated(_P, v=2), RejectReason.VERSION),
    ("version-0", lambda: _mutated(_T, v=0), RejectReason.VERSION),
    ("version-neg", lambda: pack({"v": -1}), RejectReason.VERSION),
    ("version-2-other-fields", lambda: pack({"v": 2, "whatever": []}), RejectReason.VERSION),
    # SCHEMA
    ("empty-map", lambda: pack({}), RejectReason.SCHEMA),
    ("missing-version", lambda: _mutated(_P, v=_DELETE), RejectReason.SCHEMA),
    ("missing-kind", lambda: _mutated(_P, k=_DELETE), RejectReason.SCHEMA),
    ("unknown-kind", lambda: _mutated(_P, k="telemetry"), RejectReason.SCHEMA),
    ("wrong-kind", lambda: _mutated(_P, k="stop"), RejectReason.SCHEMA),
    ("missing-field", lambda: _mutated(_P, r=_DELETE), RejectReason.SCHEMA),
    ("missing-optional", lambda: _mutated(_F, lat=_DELETE), RejectReason.SCHEMA),
    ("unknown-field", lambda: _mutated(_P, extra=1), RejectReason.SCHEMA),
    ("bad-mode", lambda: _mutated(_P, m="panic"), RejectReason.SCHEMA),
    ("mode-by-name", lambda: _mutated(_T, m="NORMAL"), RejectReason.SCHEMA),
    ("bad-channel", lambda: _mutated(_F, ch="medium"), RejectReason.SCHEMA),
    ("bad-action", lambda: _mutated(_F, a="explode"), RejectReason.SCHEMA),
    # SHAPE
    ("states-rows", lambda: _mutated(_P, xs=[3, 4]), RejectReason.SHAPE),
    ("states-cols", lambda: _mutated(_P, xs=[4, 2], x=_bin([0.0] * 8)), RejectReason.SHAPE),
    ("states-ndim", lambda: _mutated(_P, xs=[16]), RejectReason.SHAPE),
    ("inputs-cols", lambda: _mutated(_P, us=[2, 3]), RejectReason.SHAPE),
    ("inputs-ndim", lambda: _mutated(_P, us=[6]), RejectReason.SHAPE),
    ("states-short-bin", lambda: _mutated(_P, x=_bin([0.0] * 15)), RejectReason.SHAPE),
    ("inputs-long-bin", lambda: _mutated(_P, u=_bin([0.0] * 7)), RejectReason.SHAPE),
    (
        "horizon-zero",
        lambda: _mutated(_P, xs=[1, 4], x=_bin([0.0] * 4), us=[0, 2], u=b""),
        RejectReason.SHAPE,
    ),
    ("horizon-negative", lambda: _mutated(_P, us=[-1, 2]), RejectReason.SHAPE),
    ("horizon-too-long", lambda: _mutated(_P, us=[201, 2]), RejectReason.SHAPE),
    ("tele-state-5", lambda: _mutated(_T, xs=[5], x=_bin([0.0] * 5)), RejectReason.SHAPE),
    ("tele-applied-2d", lambda: _mutated(_T, **{"as": [1, 2]}), RejectReason.SHAPE),
    # NON_FINITE
    ("states-nan", lambda: _mutated(_P, x=_bin([math.nan] + [0.0] * 15)), RejectReason.NON_FINITE),
    ("inputs-inf", lambda: _mutated(_P, u=_bin([0.0] * 5 + [-math.inf])), RejectReason.NON_FINITE),
    (
        "states-huge-and-nan",  # non-finite is checked before the magnitude
        lambda: _mutated(_P, x=_bin([2e6] + [0.0] * 14 + [math.nan])),
        RejectReason.NON_FINITE,
    ),
    (
        "states-inf-inputs-huge",  # the states are checked before the inputs
        lambda: _mutated(_P, x=_bin([math.inf] + [0.0] * 15), u=_bin([2e6] + [0.0] * 5)),
        RejectReason.NON_FINITE,
    ),
    ("time-nan", lambda: _mutated(_P, t=math.nan), RejectReason.NON_FINITE),
    ("solve-ms-inf", lambda: _mutated(_T, ms=math.inf), RejectReason.NON_FINITE),
    (
        "tele-state-nan",
        lambda: _mutated(_T, x=_bin([0.0, math.nan, 0.0, 0.0])),
        RejectReason.NON_FINITE,
    ),
    ("latency-nan", lambda: _mutated(_F, lat=math.nan), RejectReason.NON_FINITE),
    ("epoch-inf", lambda: _mutated(_S, e=-math.inf), RejectReason.NON_FINITE),
    # MAGNITUDE
    ("states-huge", lambda: _mutated(_P, x=_bin([2e6] + [0.0] * 15)), RejectReason.MAGNITUDE),
    (
        "states-huge-inputs-nan",  # the states are checked before the inputs
        lambda: _mutated(_P, x=_bin([-2e6] + [0.0] * 15), u=_bin([math.nan] + [0.0] * 5)),
        RejectReason.MAGNITUDE,
    ),
    (
        "inputs-huge",
        lambda: _mutated(_P, u=_bin([0.0] * 5 + [-1.0000001e6])),
        RejectReason.MAGNITUDE,
    ),
    ("time-huge", lambda: _mutated(_P, t=1e7), RejectReason.MAGNITUDE),
    ("time-huge-int", lambda: _mutated(_P, t=2**64 - 1), RejectReason.MAGNITUDE),
    ("step-negative", lambda: _mutated(_P, n=-1), RejectReason.MAGNITUDE),
    ("seq-too-big", lambda: _mutated(_P, q=MAX_INT + 1), RejectReason.MAGNITUDE),
    ("sender-negative", lambda: _mutated(_P, s=-5), RejectReason.MAGNITUDE),
    ("boot-u64", lambda: _mutated(_P, b=2**64 - 1), RejectReason.MAGNITUDE),
    ("neighbour-negative", lambda: _mutated(_T, ln=[-1]), RejectReason.MAGNITUDE),
    ("info-age-key-huge", lambda: _mutated(_T, ia={str(MAX_INT + 1): 1}), RejectReason.MAGNITUDE),
    ("info-age-value-huge", lambda: _mutated(_T, ia={"1": -(2**60)}), RejectReason.MAGNITUDE),
    ("counter-huge", lambda: _mutated(_T, c={"rx": 2**60}), RejectReason.MAGNITUDE),
    ("misses-negative", lambda: _mutated(_T, dm=-1), RejectReason.MAGNITUDE),
    ("loss-above-one", lambda: _mutated(_F, loss=1.5), RejectReason.MAGNITUDE),
    ("loss-negative", lambda: _mutated(_F, loss=-0.1), RejectReason.MAGNITUDE),
    ("latency-negative", lambda: _mutated(_F, lat=-0.1), RejectReason.MAGNITUDE),
    ("latency-huge", lambda: _mutated(_F, lat=1e9), RejectReason.MAGNITUDE),
    ("epoch-negative", lambda: _mutated(_S, e=-1.0), RejectReason.MAGNITUDE),
    ("epoch-far-future", lambda: _mutated(_S, e=1e11), RejectReason.MAGNITUDE),
    ("vehicle-negative", lambda: _mutated(_F, i=-2), RejectReason.MAGNITUDE),
]

_A = dataclasses.replace(sample_plan(3), acks={2: (-1, 38, 39)})
CASES += [
    ("acks-not-map", lambda: _mutated(_A, pa=[1, 2]), RejectReason.MALFORMED),
    ("acks-id-not-canonical", lambda: _mutated(_A, pa={"02": [1]}), RejectReason.MALFORMED),
    ("acks-steps-not-list", lambda: _mutated(_A, pa={"2": 3}), RejectReason.MALFORMED),
    ("acks-step-float", lambda: _mutated(_A, pa={"2": [1.0]}), RejectReason.MALFORMED),
    ("acks-step-below-start", lambda: _mutated(_A, pa={"2": [-2]}), RejectReason.MAGNITUDE),
    ("acks-too-many", lambda: _mutated(_A, pa={"2": list(range(17))}), RejectReason.MAGNITUDE),
    ("acks-unknown-twin", lambda: _mutated(_A, pb={"2": [1]}), RejectReason.SCHEMA),
]


def test_plane_acks_are_optional_on_the_wire() -> None:
    """Absent (the option off) they leave the plan's wire map and bytes as they were; present
    they round-trip as a map of ids to step tuples."""
    assert "pa" not in wire(sample_plan(3))
    assert wire(_A)["pa"] == {"2": [-1, 38, 39]}
    back = decode(encode(_A))
    assert isinstance(back, PlanMsg) and back.acks == {2: (-1, 38, 39)}
    assert decode(encode(sample_plan(3))).acks is None  # type: ignore[union-attr]


RESERVED = {
    RejectReason.SENDER_MISMATCH,
    RejectReason.STALE,
    RejectReason.FUTURE,
    RejectReason.DUPLICATE,
    RejectReason.OLD_BOOT,
    RejectReason.BOOT_CONFLICT,
    RejectReason.EQUIVOCATION,
}


@pytest.mark.parametrize(
    ("build", "expected"), [(b, r) for _, b, r in CASES], ids=[c[0] for c in CASES]
)
def test_crafted_payload_rejected_with_reason(
    build: Callable[[], bytes], expected: RejectReason
) -> None:
    assert reject_reason(build()) is expected


def test_every_decode_reason_is_exercised() -> None:
    assert {r for _, _, r in CASES} == set(RejectReason) - RESERVED
    assert {r.value for r in RejectReason} == {
        "oversize",
        "malformed",
        "version",
        "schema",
        "shape",
        "non_finite",
        "magnitude",
        "sender_mismatch",
        "stale",
        "future",
        "duplicate",
        "old_boot",
        "boot_conflict",
        "equivocation",
    }


def test_boundaries_are_accepted() -> None:
    ok = [
        _mutated(_P, q=MAX_INT, s=0, n=0, t=-1e6),
        _mutated(_P, x=_bin([1e6, -1e6] + [0.0] * 14)),
        _mutated(_S, e=1e10),
        _mutated(_S, e=0),
        _mutated(_F, loss=1.0, lat=0.0),
        _mutated(_F, loss=0, lat=None),
        _mutated(_T, ia={}, c={}, fn=[], ln=[], qs=""),
        _mutated(_T, ia={str(MAX_INT): -MAX_INT}),
    ]
    for payload in ok:
        assert isinstance(decode(payload), PlanMsg | StartMsg | FaultCmd | TelemetryMsg)


def test_size_limit_is_inclusive() -> None:
    payload = encode(sample_plan())
    n = len(payload)
    assert_same(decode(payload, DecodeLimits(max_bytes=n)), sample_plan())
    assert reject_reason(payload, DecodeLimits(max_bytes=n - 1)) is RejectReason.OVERSIZE


def test_custom_limits() -> None:
    big = dataclasses.replace(sample_plan(), sent_at=11.0)
    assert reject_reason(encode(big), DecodeLimits(max_abs=10.0)) is RejectReason.MAGNITUDE
    long_plan = sample_plan(6)
    assert reject_reason(encode(long_plan), DecodeLimits(max_horizon=5)) in {
        RejectReason.SHAPE,
        RejectReason.MALFORMED,
    }
    assert reject_reason(_mutated(_P, us=[6, 2]), DecodeLimits(max_horizon=5)) is RejectReason.SHAPE
    assert isinstance(decode(encode(long_plan), DecodeLimits(max_horizon=6)), PlanMsg)
    tele = dataclasses.replace(sample_tele(), faulty_neighbours=tuple(range(20)))
    assert reject_reason(encode(tele), DecodeLimits(max_items=10)) is RejectReason.MALFORMED
    assert (
        reject_reason(encode(StopMsg("x" * 20)), DecodeLimits(max_str_len=10))
        is RejectReason.MALFORMED
    )


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_bytes": 0},
        {"max_horizon": -1},
        {"max_items": True},
        {"max_str_len": 1.5},
        {"max_abs": 0.0},
        {"max_abs": math.inf},
        {"max_epoch": math.nan},
    ],
)
def test_bad_limits_raise(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        DecodeLimits(**kwargs)


def test_decode_error_carries_reason_and_detail() -> None:
    err = DecodeError(RejectReason.SHAPE, "xs: wrong")
    assert err.reason is RejectReason.SHAPE
    assert err.detail == "xs: wrong"
    assert str(err) == "shape: xs: wrong"
    assert isinstance(err, Exception)


def test_non_bytes_payload_is_malformed() -> None:
    assert reject_reason("not bytes") is RejectReason.MALFORMED  # type: ignore[arg-type]
    assert reject_reason(None) is RejectReason.MALFORMED  # type: ignore[arg-type]


# -- decoder bombs -----------------------------------------------------------------------------

BOMBS: list[tuple[str, bytes, DecodeLimits]] = [
    ("deep-array-nesting", b"\x91" * 60_000, DEFAULT_LIMITS),
    ("deep-array-nesting-large-limit", b"\x91" * 1_000_000, DecodeLimits(max_bytes=2_000_000)),
    ("deep-map-nesting", b"\x81\xa1a" * 20_000 + b"\x01", DEFAULT_LIMITS),
    ("array32-header", b"\xdd\xff\xff\xff\xff", DEFAULT_LIMITS),
    ("map32-header", b"\xdf\xff\xff\xff\xff", DEFAULT_LIMITS),
    ("str32-header", b"\xdb\xff\xff\xff\xff" + b"a" * 100, DEFAULT_LIMITS),
    ("bin32-header", b"\xc6\xff\xff\xff\xff" + b"\x00" * 100, DEFAULT_LIMITS),
    ("ext32-header", b"\xc9\xff\xff\xff\xff\x01", DEFAULT_LIMITS),
    ("array16-of-nils", b"\xdc\xea\x60" + b"\xc0" * 60_000, DEFAULT_LIMITS),
    ("map-with-many-keys", pack({str(i): i for i in range(5000)}), DEFAULT_LIMITS),
    ("bin-just-over-limit", pack({"v": 1, "x": b"\x00" * 6500}), DEFAULT_LIMITS),
    (
        "huge-array-in-field",
        b"\x83"
        + pack("v")
        + pack(1)
        + pack("k")
        + pack("tele")
        + pack("fn")
        + b"\xdd\x7f\xff\xff\xff",
        DEFAULT_LIMITS,
    ),
    ("ext-type", pack(msgpack.ExtType(1, b"boom")), DEFAULT_LIMITS),
    ("ext-zero-length", b"\xc7\x00\x05", DEFAULT_LIMITS),
    ("timestamp", pack(msgpack.Timestamp(10, 5)), DEFAULT_LIMITS),
    ("int-keys", pack({1: 2, 3: 4}), DEFAULT_LIMITS),
    ("nil-key", b"\x81\xc0\x01", DEFAULT_LIMITS),
    ("float-key", b"\x81\xcb" + struct.pack(">d", 1.5) + b"\x01", DEFAULT_LIMITS),
    ("array-key", b"\x81\x91\x01\x01", DEFAULT_LIMITS),
    ("map-key", b"\x81\x81\xa1a\x01\x01", DEFAULT_LIMITS),
    ("nested-int-key", pack({"v": 1, "k": "tele", "c": {5: 1}}), DEFAULT_LIMITS),
]


@pytest.mark.parametrize(
    ("payload", "limits"), [(p, lim) for _, p, lim in BOMBS], ids=[b[0] for b in BOMBS]
)
def test_decoder_bombs_rejected_within_bounded_memory(payload: bytes, limits: DecodeLimits) -> None:
    """A bomb is refused before it is built: what decoding allocates stays within a small
    multiple of the payload (its copy and little more; measured: at most 1.05x + 3 KB), never what the
    headers claim (4 G entries). The time it takes is a figure of ``python -m bench``
    (``bench/decoder_bombs.py``), not an assertion."""
    tracemalloc.start()
    try:
        reason = reject_reason(payload, limits)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert reason is RejectReason.MALFORMED
    assert peak <= 2 * len(payload) + 2**16, f"peak {peak} bytes for {len(payload)}"


# -- fuzzing -----------------------------------------------------------------------------------


def _decode_or_reject(payload: bytes) -> Message | None:
    """decode must either succeed or raise DecodeError from a real check (never a crash that
    was only caught by the safety net)."""
    try:
        msg = decode(payload)
    except DecodeError as err:
        assert isinstance(err.reason, RejectReason)
        assert err.reason not in RESERVED
        assert not err.detail.startswith("internal"), err.detail
        return None
    # Whatever decodes is a valid message: it re-encodes and decodes to itself.
    assert_same(msg, decode(encode(msg)))
    return msg


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=1024))
def test_fuzz_arbitrary_bytes(payload: bytes) -> None:
    _decode_or_reject(payload)


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(messages, st.data())
def test_fuzz_mutated_valid_messages(msg: Message, data: st.DataObject) -> None:
    payload = bytearray(encode(msg))
    kind = data.draw(st.sampled_from(["flip", "truncate", "append", "splice"]))
    if kind == "flip":
        for pos in data.draw(
            st.lists(st.integers(0, len(payload) * 8 - 1), min_size=1, max_size=8)
        ):
            payload[pos // 8] ^= 1 << (pos % 8)
    elif kind == "truncate":
        del payload[data.draw(st.integers(0, len(payload) - 1)) :]
    elif kind == "append":
        payload += data.draw(st.binary(min_size=1, max_size=64))
    else:
        at = data.draw(st.integers(0, len(payload)))
        payload[at:at] = data.draw(st.binary(min_size=1, max_size=16))
    result = _decode_or_reject(bytes(payload))
    if kind in ("truncate", "append"):
        assert result is None  # a strict prefix or suffix-extended message is never valid


msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats()
    | st.text(max_size=12)
    | st.binary(max_size=80),
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=4), inner, max_size=5)
    ),
    max_leaves=12,
)


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(messages, st.data())
def test_fuzz_structurally_mutated_messages(msg: Message, data: st.DataObject) -> None:
    w = wire(msg)
    action = data.draw(st.sampled_from(["replace", "delete", "add"]))
    if action == "replace":
        w[data.draw(st.sampled_from(sorted(w)))] = data.draw(msgpack_values)
    elif action == "delete":
        deleted = data.draw(st.sampled_from(sorted(w)))
        del w[deleted]
    else:
        w[data.draw(st.text(max_size=4).filter(lambda k: k not in w))] = data.draw(msgpack_values)
    result = _decode_or_reject(pack(w))
    if action == "delete" and deleted in OPTIONAL_KEYS.get(str(w.get("k")), frozenset()):
        assert isinstance(result, PlanMsg) and result.acks is None  # an optional field
    elif action in ("delete", "add"):
        assert result is None


def test_the_field_table_carries_every_attribute_once() -> None:
    """Each kind of ``WIRE`` names every attribute of its message type exactly once, under keys
    (and array shape keys) that are unique within the kind and never ``v`` or ``k``."""
    for kind, (cls, fields) in WIRE.items():
        attrs = [f.attr for f in fields]
        assert sorted(attrs) == sorted(f.name for f in dataclasses.fields(cls)), kind  # type: ignore[arg-type]
        keys = [f.key for f in fields] + [f.shape_key for f in fields if f.shape_key]
        assert len(keys) == len(set(keys)) and not {"v", "k"} & set(keys), kind
