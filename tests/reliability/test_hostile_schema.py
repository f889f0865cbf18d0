"""Schema violations through the receiving node, and the guard in front of the solver.

Every hostile payload goes through :meth:`agents.vehicle.VehicleNode.on_payload`, exactly as the
live runtime and the simulated runner feed it, and must be rejected and counted under its
reason (also in the telemetry counters the orchestrator sums into ``summary.json``). Then a
non-finite plan is pushed straight into the node's held plans, past every check, to show that
the controller never hands a non-finite value to the QP (``agents.qp._require_finite`` raises
if one gets there; here a spy proves every QP update saw finite data).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

import agents.qp as qp_mod
from agents.mission import mission_for
from agents.qp import _require_finite
from agents.qp_data import QpData
from agents.scenario import load_scenario
from agents.vehicle import VehicleNode
from bus.codec import RejectReason, encode
from bus.messages import Channel, PlanMsg, TelemetryMsg, VehicleMode

REPO = Path(__file__).resolve().parents[2]
SCENARIO = load_scenario(REPO / "scenarios" / "paper_triangle.toml")
H = SCENARIO.timing.horizon
MAX_AGE = SCENARIO.reconfiguration.max_age
DT = SCENARIO.timing.dt
ME, SENDER = 1, 2  # vehicle 1 hears vehicles 2 and 3
K = 30  # the step the receiving node is at
BOOT = 4242


def make_node() -> VehicleNode:
    node = VehicleNode(mission_for(SCENARIO, ME), boot=1)
    node._k = K  # as control(K, ...) leaves it; what on_plan compares steps against
    return node


def plan(**changes: Any) -> PlanMsg:
    fields: dict[str, Any] = {
        "sender": SENDER,
        "boot": BOOT,
        "seq": 100,
        "step": K,
        "sent_at": K * DT,
        "states": np.tile([10.0, 0.0, 1.0, 0.0], (H + 1, 1)),
        "inputs": np.zeros((H, 2)),
        "mode": VehicleMode.NORMAL,
        "rate_limited": False,
    }
    fields.update(changes)
    return PlanMsg(**fields)


def wire_with(**changes: Any) -> bytes:
    """A valid plan's wire map with raw field values replaced (or deleted with None-key)."""
    w = msgpack.unpackb(encode(plan()), raw=False)
    for key, value in changes.items():
        if value is _DELETE:
            del w[key]
        else:
            w[key] = value
    out: bytes = msgpack.packb(w, use_bin_type=True)
    return out


_DELETE = object()


def f32(shape: tuple[int, ...]) -> bytes:
    return np.zeros(shape, dtype="<f4").tobytes()


def _tele() -> bytes:
    return encode(
        TelemetryMsg(
            sender=SENDER,
            boot=BOOT,
            step=K,
            t=K * DT,
            state=np.zeros(4),
            applied=np.zeros(2),
            mode=VehicleMode.NORMAL,
            faulty_neighbours=(),
            lost_neighbours=(),
            info_age={},
            solve_ms=1.0,
            qp_status="solved",
            fast_ok=True,
            slow_ok=True,
            deadline_misses=0,
            qp_failures=0,
        )
    )


def _nan_states() -> PlanMsg:
    s = plan().states.copy()
    s[3, 1] = np.nan
    return plan(states=s)


# (case id, payload builder, key sender, expected reason)
CASES: list[tuple[str, Callable[[], bytes], int, RejectReason]] = [
    # non-finite values anywhere
    ("nan-in-states", lambda: encode(_nan_states()), SENDER, RejectReason.NON_FINITE),
    (
        "inf-in-inputs",
        lambda: encode(plan(inputs=np.full((H, 2), np.inf))),
        SENDER,
        RejectReason.NON_FINITE,
    ),
    (
        "neg-inf-in-inputs",
        lambda: encode(plan(inputs=np.full((H, 2), -np.inf))),
        SENDER,
        RejectReason.NON_FINITE,
    ),
    ("nan-sent-at", lambda: encode(plan(sent_at=float("nan"))), SENDER, RejectReason.NON_FINITE),
    ("inf-sent-at", lambda: encode(plan(sent_at=float("inf"))), SENDER, RejectReason.NON_FINITE),
    # wrong shape or dtype
    (
        "states-3-columns",
        lambda: encode(plan(states=np.zeros((H + 1, 3)))),
        SENDER,
        RejectReason.SHAPE,
    ),
    (
        "states-one-row-short",
        lambda: encode(plan(states=np.zeros((H, 4)))),
        SENDER,
        RejectReason.SHAPE,
    ),
    ("inputs-3-columns", lambda: encode(plan(inputs=np.zeros((H, 3)))), SENDER, RejectReason.SHAPE),
    ("shape-says-more-than-bytes", lambda: wire_with(xs=[H + 2, 4]), SENDER, RejectReason.SHAPE),
    ("float32-states", lambda: wire_with(x=f32((H + 1, 4))), SENDER, RejectReason.SHAPE),
    ("states-as-list", lambda: wire_with(x=[0.0] * ((H + 1) * 4)), SENDER, RejectReason.MALFORMED),
    ("shape-of-floats", lambda: wire_with(xs=[H + 1.0, 4.0]), SENDER, RejectReason.MALFORMED),
    ("seq-as-float", lambda: wire_with(q=100.0), SENDER, RejectReason.MALFORMED),
    ("sender-as-str", lambda: wire_with(s="2"), SENDER, RejectReason.MALFORMED),
    ("bool-as-int", lambda: wire_with(r=1), SENDER, RejectReason.MALFORMED),
    (
        "horizon-10-not-20",
        lambda: encode(plan(states=np.zeros((11, 4)), inputs=np.zeros((10, 2)))),
        SENDER,
        RejectReason.SHAPE,
    ),
    (
        "horizon-0",
        lambda: wire_with(x=b"", xs=[1, 4], u=b"", us=[0, 2]),
        SENDER,
        RejectReason.SHAPE,
    ),
    # absurd magnitudes
    (
        "position-1e7",
        lambda: encode(plan(states=np.full((H + 1, 4), 1e7))),
        SENDER,
        RejectReason.MAGNITUDE,
    ),
    (
        "input-minus-1e9",
        lambda: encode(plan(inputs=np.full((H, 2), -1e9))),
        SENDER,
        RejectReason.MAGNITUDE,
    ),
    ("sent-at-1e12", lambda: encode(plan(sent_at=1e12)), SENDER, RejectReason.MAGNITUDE),
    ("negative-seq", lambda: wire_with(q=-1), SENDER, RejectReason.MAGNITUDE),
    ("negative-step", lambda: wire_with(n=-5), SENDER, RejectReason.MAGNITUDE),
    ("seq-2**60", lambda: wire_with(q=2**60), SENDER, RejectReason.MAGNITUDE),
    ("boot-2**63", lambda: wire_with(b=2**63), SENDER, RejectReason.MAGNITUDE),
    # stamps from the future or too old (against the receiver's step K)
    ("step-from-the-future", lambda: encode(plan(step=K + 2)), SENDER, RejectReason.FUTURE),
    ("step-far-future", lambda: encode(plan(step=K + 10_000)), SENDER, RejectReason.FUTURE),
    ("step-too-old", lambda: encode(plan(step=K - MAX_AGE - 1)), SENDER, RejectReason.STALE),
    ("step-zero", lambda: encode(plan(step=0)), SENDER, RejectReason.STALE),
    # sender id not matching the key
    (
        "sender-field-3-on-key-2",
        lambda: encode(plan(sender=3)),
        SENDER,
        RejectReason.SENDER_MISMATCH,
    ),
    ("not-a-neighbour", lambda: encode(plan(sender=7)), 7, RejectReason.SENDER_MISMATCH),
    ("own-id", lambda: encode(plan(sender=ME)), ME, RejectReason.SENDER_MISMATCH),
    # unknown version, kind, fields, enum values
    ("version-2", lambda: wire_with(v=2), SENDER, RejectReason.VERSION),
    ("version-0", lambda: wire_with(v=0), SENDER, RejectReason.VERSION),
    ("version-missing", lambda: wire_with(v=_DELETE), SENDER, RejectReason.SCHEMA),
    ("version-as-str", lambda: wire_with(v="1"), SENDER, RejectReason.MALFORMED),
    ("unknown-kind", lambda: wire_with(k="plan2"), SENDER, RejectReason.SCHEMA),
    ("extra-field", lambda: wire_with(zz=1), SENDER, RejectReason.SCHEMA),
    ("missing-field", lambda: wire_with(r=_DELETE), SENDER, RejectReason.SCHEMA),
    ("unknown-mode", lambda: wire_with(m="hover"), SENDER, RejectReason.SCHEMA),
    ("telemetry-on-a-plan-key", _tele, SENDER, RejectReason.SCHEMA),
]


@pytest.mark.parametrize(
    ("build", "key_sender", "reason"),
    [(b, s, r) for _, b, s, r in CASES],
    ids=[c[0] for c in CASES],
)
@pytest.mark.parametrize("channel", [Channel.FAST, Channel.SLOW])
def test_schema_violation_rejected_and_counted(
    build: Callable[[], bytes], key_sender: int, reason: RejectReason, channel: Channel
) -> None:
    node = make_node()
    assert node.on_payload(channel, key_sender, build(), K * DT) is False
    assert dict(node.rejected) == {reason.value: 1}
    assert node.received == 0
    assert node._plans == {}
    # the node still accepts the real thing afterwards (nothing poisoned)
    assert node.on_payload(channel, SENDER, encode(plan()), K * DT) is True


def test_all_violations_counted_by_reason_in_telemetry() -> None:
    node = make_node()
    for _, build, key_sender, _reason in CASES:
        node.on_payload(Channel.FAST, key_sender, build(), K * DT)
    expected: dict[str, int] = {}
    for _, _, _, reason in CASES:
        expected[reason.value] = expected.get(reason.value, 0) + 1
    assert dict(node.rejected) == expected
    out = node.control(K, K * DT, mission_for(SCENARIO, ME).initial_state())
    counters = out.telemetry.counters
    assert counters["rejected"] == len(CASES)
    for reason, n in expected.items():
        assert counters[f"rejected_{reason}"] == n
    print(f"\n[schema] {len(CASES)} violations, by reason: {dict(sorted(expected.items()))}")


def test_boundaries_still_accepted() -> None:
    # the largest allowed magnitudes, the oldest and newest allowed steps
    ok = [
        plan(seq=1, step=K + 1),
        plan(seq=2, step=K - MAX_AGE + 1),
        plan(seq=3, states=np.full((H + 1, 4), 1e6), step=K + 1),
    ]
    for p in ok:  # each on its own node: together they are no real sender's sequence
        node = make_node()
        node.on_payload(Channel.SLOW, SENDER, encode(p), K * DT)
        assert node.rejected == {}, (p.seq, node.rejected)


# -- nothing non-finite reaches the solver ----------------------------------------------------


@pytest.fixture
def qp_spy(monkeypatch: pytest.MonkeyPatch) -> list[bool]:
    """Wrap DrhcQp.update: record for every call whether all its data was finite (then run the
    real update, whose own _require_finite would raise)."""
    seen: list[bool] = []
    real = qp_mod.DrhcQp.update

    def spy(self: qp_mod.DrhcQp, data: QpData) -> None:
        try:
            _require_finite(data)
        except ValueError:
            seen.append(False)
        else:
            seen.append(True)
        real(self, data)

    monkeypatch.setattr(qp_mod.DrhcQp, "update", spy)
    return seen


def _inject(node: VehicleNode, j: int, states: np.ndarray, step: int) -> None:
    # straight into the held plans: past the codec and every receiver check
    bad = PlanMsg(j, 9, 1, step, step * DT, states, np.zeros((H, 2)))
    node._plans[(j, Channel.FAST)] = bad
    node._plans[(j, Channel.SLOW)] = bad


@pytest.mark.parametrize("poison", ["nan", "inf", "-inf", "nan-everywhere"])
@pytest.mark.parametrize("faulty", [False, True], ids=["P1", "P3"])
def test_no_non_finite_value_reaches_the_solver(
    qp_spy: list[bool], poison: str, faulty: bool
) -> None:
    mission = mission_for(SCENARIO, ME)
    node = VehicleNode(mission, boot=1)
    x = mission.initial_state()
    value = {"nan": np.nan, "inf": np.inf, "-inf": -np.inf, "nan-everywhere": np.nan}[poison]
    for k in range(1, 25):
        t = k * DT
        for j in mission.neighbours:
            states = np.tile([10.0 * j, 3.0, 1.0, 0.0], (H + 1, 1))
            if poison == "nan-everywhere":
                states[:] = value
            else:
                states[k % (H + 1), k % 4] = value
            _inject(node, j, states, k - 1)
        if faulty:  # a neighbour faulty: Problem 3 with tubes and tails
            node.detector.heard(3, Channel.FAST, 1, k, t)
            node.detector.heard(3, Channel.SLOW, 1, k, t)
            node.detector.heard(2, Channel.SLOW, 1, k, t)
        out = node.control(k, t, x)
        d = out.decision
        for arr in (d.applied, d.states, d.inputs, out.plan.states, out.plan.inputs):
            assert np.all(np.isfinite(arr)), (k, d.problem, d.status)
        x = mission.model.step(x, d.applied)
    assert qp_spy, "the QP was never updated"
    assert all(qp_spy), f"{qp_spy.count(False)} QP updates saw non-finite data"
    print(f"\n[solver guard] {poison} faulty={faulty}: {len(qp_spy)} QP updates, all finite")


def test_require_finite_raises_on_every_array() -> None:
    mission = mission_for(SCENARIO, ME)
    node = VehicleNode(mission, boot=1)
    captured: list[QpData] = []
    real = qp_mod.DrhcQp.update

    def grab(self: qp_mod.DrhcQp, data: QpData) -> None:
        captured.append(data)
        real(self, data)

    mp = pytest.MonkeyPatch()
    mp.setattr(qp_mod.DrhcQp, "update", grab)
    try:
        for j in mission.neighbours:
            _inject(node, j, np.tile([10.0 * j, 3.0, 1.0, 0.0], (H + 1, 1)), 0)
        node.control(1, DT, mission.initial_state())
    finally:
        mp.undo()
    data = captured[-1]
    _require_finite(data)  # the real data passes
    for name in ("x0", "target", "u_lower", "u_upper"):
        arr = getattr(data, name).copy()
        arr.flat[0] = np.nan
        with pytest.raises(ValueError, match="non-finite"):
            _require_finite(_replace(data, **{name: arr}))
    nbs = data.neighbours
    for name in ("predicted", "offsets", "normals", "margins"):
        good = getattr(nbs, name)
        arr = good.copy()
        arr[0].flat[-1] = np.inf  # neighbour 0's last value
        setattr(nbs, name, arr)
        with pytest.raises(ValueError, match="non-finite"):
            _require_finite(data)
        setattr(nbs, name, good)
    with pytest.raises(ValueError, match="non-finite"):
        _require_finite(_replace(data, d_min=float("nan")))


def _replace(data: QpData, **changes: Any) -> QpData:
    import dataclasses

    return dataclasses.replace(data, **changes)
