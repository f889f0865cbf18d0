"""One vehicle's logic, independent of transport and clock.

The runtime (the simulated runner or the live process) feeds it received payloads and calls
:meth:`VehicleNode.control` once per step with the measured state and the time; the node answers
with the plan to publish and the telemetry to report. Every payload is untrusted: a message that
fails decoding or the receiver's own checks is counted by reason and dropped.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.boots import boot_conflict
from agents.controller import Controller, Decision, HeldPlan, Problem, Situation
from agents.equivocation import EquivocationLog
from agents.fault_detector import DetectorState, FaultDetector
from agents.mission import Mission
from bus.codec import DecodeError, RejectReason, decode
from bus.messages import Channel, PlanMsg, TelemetryMsg, VehicleMode

FloatArray = npt.NDArray[np.float64]

_CHANNELS = tuple(Channel)  # in definition order: fast, slow
_DECODED_MAX = 64
"""Decoded plans kept for their second copy (see :meth:`VehicleNode.on_payload`): more than
the plans of every neighbour in flight on the slow channel (its latency over ``dt``)."""


@dataclass(frozen=True, slots=True)
class StepOutput:
    plan: PlanMsg
    telemetry: TelemetryMsg
    decision: Decision
    detector: DetectorState


@dataclass
class VehicleNode:
    mission: Mission
    boot: int
    start: float = 0.0  # s, shared time axis: when the detector's grace period begins
    controller: Controller = field(init=False)
    detector: FaultDetector = field(init=False)
    rejected: Counter[str] = field(default_factory=Counter, init=False)
    received: int = field(default=0, init=False)
    sent: int = field(default=0, init=False)
    deadline_misses: int = field(default=0, init=False)
    equivocation: EquivocationLog = field(default_factory=EquivocationLog, init=False)
    _plans: dict[tuple[int, Channel], PlanMsg] = field(default_factory=dict, init=False)
    # the plan _plans held before its newest: a neighbour running ahead of this node's step
    # (live, processes are not in lockstep) may already have sent its plan of the step this
    # node is about to run, which is not used yet (see _freshest); its previous one is
    _previous: dict[tuple[int, Channel], PlanMsg] = field(default_factory=dict, init=False)
    _boots: dict[int, int] = field(default_factory=dict, init=False)
    _retired: dict[int, set[int]] = field(default_factory=dict, init=False)
    _boot_heard: dict[int, float] = field(default_factory=dict, init=False)  # adopted boot
    _seq: int = field(default=0, init=False)
    _k: int = field(default=0, init=False)
    _fast_latency_ms: list[float] = field(default_factory=list, init=False)
    # payload -> its decoded plan, until the other channel's copy of it arrives
    _decoded: dict[bytes, PlanMsg] = field(default_factory=dict, init=False)
    # stall of the host (process faults): see begin_step
    stalls: int = field(default=0, init=False)
    _begun: int | None = field(default=None, init=False)  # k of the last begin_step
    _last_now: float | None = field(default=None, init=False)
    _resumed_at: float | None = field(default=None, init=False)
    _stall_latched: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.controller = Controller(self.mission.controller)
        self.detector = FaultDetector(
            self.mission.vid, self.mission.neighbours, self.mission.detector, self.start
        )

    @property
    def vid(self) -> int:
        return self.mission.vid

    def reject(self, reason: RejectReason) -> None:
        self.rejected[reason.value] += 1

    def on_presence(self, neighbour: int, present: bool, now: float) -> None:
        """The transport reports at ``now`` (s) that ``neighbour``'s process is present or gone
        (live: its liveliness token appeared or was withdrawn; the router withdraws it at once
        when the OS closes the socket of a killed process, with no lease to wait for). A gone
        neighbour is lost at the next step (see :meth:`FaultDetector.departed`). Reports about
        vehicles that are not neighbours are ignored."""
        if neighbour not in self.mission.neighbours:
            return
        if present:
            self.detector.arrived(neighbour, now)
        else:
            self.detector.departed(neighbour, now)

    def on_payload(self, channel: Channel, sender: int, payload: bytes, now: float) -> bool:
        """Take one received payload from ``sender``'s ``channel`` key. True when accepted.

        A sender publishes each plan on both channels, so most plans arrive twice as the same
        bytes: the first copy's decoded plan (immutable, its arrays read-only) is kept until
        the second arrives and taken for it, as decoding it again would give (``decode`` is a
        function of the bytes alone); at most :data:`_DECODED_MAX`, the oldest dropped first."""
        decoded = self._decoded
        msg = decoded.pop(payload, None) if type(payload) is bytes else None
        if msg is None:
            try:
                fresh = decode(payload)
            except DecodeError as err:
                self.reject(err.reason)
                return False
            if not isinstance(fresh, PlanMsg):
                self.reject(RejectReason.SCHEMA)
                return False
            msg = fresh
            if type(payload) is bytes:
                if len(decoded) >= _DECODED_MAX:
                    del decoded[next(iter(decoded))]
                decoded[payload] = msg
        return self.on_plan(channel, sender, msg, now)

    def on_plan(self, channel: Channel, sender: int, msg: PlanMsg, now: float) -> bool:
        """Take one decoded plan from ``sender``'s ``channel`` received at ``now`` (s). True when
        accepted. A repeat of a ``(boot, seq)`` already seen on that channel is rejected as
        DUPLICATE, a never-seen seq older than the newest (reordered, late) as STALE: neither
        is applied, so the plans held per (sender, channel), and the freshest of them the
        controller uses, only ever move to strictly larger step and seq. A plan that differs
        from another heard under the same ``(boot, seq)`` or ``(boot, step)`` is rejected as
        EQUIVOCATION (see :mod:`agents.equivocation`): the held plans of those names are
        dropped and the sender is faulty (in ``V_F``) until a recovery hold has passed."""
        if msg.sender != sender or sender not in self.mission.neighbours:
            self.reject(RejectReason.SENDER_MISMATCH)
            return False
        if msg.horizon != self.mission.controller.horizon:
            self.reject(RejectReason.SHAPE)
            return False
        if msg.boot in self._retired.get(sender, ()):
            self.reject(RejectReason.OLD_BOOT)
            return False
        # boot rule (agents/boots.py): another boot never displaces one that still talks
        if boot_conflict(
            self._boots.get(sender),
            self._boot_heard.get(sender),
            msg.boot,
            now,
            self.mission.detector.lost_after,
        ):
            self.reject(RejectReason.BOOT_CONFLICT)
            return False
        if self._resumed_at is not None and msg.sent_at < self._resumed_at:
            self.reject(RejectReason.STALE)  # sent before our last stall ended: queued, old
            return False
        if msg.step > self._clock_step(now) + 1:
            self.reject(RejectReason.FUTURE)
            return False
        if self._k - msg.step > self.mission.scenario.reconfiguration.max_age:
            self.reject(RejectReason.STALE)
            return False
        if self._seq_jumps_ahead(sender, msg):
            self.reject(RejectReason.FUTURE)  # a seq too far ahead of its step: forged
            return False
        if self.equivocation.check(sender, msg):
            self._distrust(sender, msg, now)
            return False
        # a fast plan whose step lies more than t_c back is no evidence of a working fast link
        fresh = channel is Channel.SLOW or (
            now - msg.step * self.mission.dt <= self.mission.detector.t_c + 1e-9
        )
        heard = self.detector.heard(sender, channel, msg.boot, msg.seq, now, fresh=fresh)
        if heard.duplicate:
            self.reject(RejectReason.DUPLICATE)
            return False
        if heard.late:
            self.reject(RejectReason.STALE)
            return False
        known = self._boots.get(sender)
        if known is not None and known != msg.boot:
            self._retired.setdefault(sender, set()).add(known)
            for ch in Channel:
                self._plans.pop((sender, ch), None)
                self._previous.pop((sender, ch), None)
        self._boots[sender] = msg.boot
        last = self._boot_heard.get(sender)
        self._boot_heard[sender] = now if known != msg.boot or last is None else max(last, now)
        self.received += 1
        if channel == Channel.FAST:
            self._fast_latency_ms.append((now - msg.sent_at) * 1e3)
        held = self._plans.get((sender, channel))
        if held is None or (msg.step > held.step and msg.seq > held.seq):
            self._plans[(sender, channel)] = msg
            if held is not None:
                self._previous[(sender, channel)] = held
        return True

    def _distrust(self, sender: int, msg: PlanMsg, now: float) -> None:
        """``msg`` equivocates: reject it, drop the held plans it conflicts with (same boot and
        seq or step: which of the two is real cannot be told) and mark ``sender`` faulty."""
        self.reject(RejectReason.EQUIVOCATION)
        for store in (self._plans, self._previous):
            for ch in _CHANNELS:
                held = store.get((sender, ch))
                if (
                    held is not None
                    and held.boot == msg.boot
                    and (held.seq == msg.seq or held.step == msg.step)
                ):
                    del store[(sender, ch)]
        self.detector.distrust(sender, now)

    def _clock_step(self, now: float) -> int:
        """The step the receive time ``now`` (s) falls in, or the last step this node ran if
        that is later. A plan of a later step than this one plus one (the clock skew allowed
        between machines) cannot have been sent yet. Judged by the clock, not only by the last
        step run, so that a receiver whose control loop runs a step late (a scheduling hiccup)
        does not reject its neighbours' on-time plans."""
        return max(self._k, math.floor(now / self.mission.dt + 1e-6))

    def _seq_jumps_ahead(self, sender: int, msg: PlanMsg) -> bool:
        """A sender publishes at most one plan per step it runs, so within a boot ``seq`` and
        ``step`` both grow, and ``seq - step`` never increases (a late or stalled step skips a
        step, not a seq). Against a held plan of the same boot, a plan of a later (or the same)
        step must not have a larger ``seq - step``; a plan of an earlier step (an older plan
        arriving late, e.g. on the slow channel) must have a smaller ``seq``. A plan breaking
        that carries a seq no real plan of this boot has: accepting it would make every later
        real plan look old."""
        for ch in _CHANNELS:
            held = self._plans.get((sender, ch))
            if held is None or held.boot != msg.boot:
                continue
            if msg.step >= held.step:
                if msg.seq - msg.step > held.seq - held.step:
                    return True
            elif msg.seq >= held.seq:
                return True
        return False

    def _freshest(self, j: int, k: int) -> HeldPlan | None:
        """The newest plan of ``j`` of a step before ``k`` on either channel: the one the
        synchronous algorithm uses at step ``k`` (a plan of step ``k`` itself, from a neighbour
        running ahead, waits for step ``k + 1``, as in the lockstep runner)."""
        best: PlanMsg | None = None
        plans, previous = self._plans, self._previous
        for ch in _CHANNELS:  # fast first; on a tie the first found wins
            key = (j, ch)
            for p in (plans.get(key), previous.get(key)):
                if p is not None and p.step < k and (best is None or p.step > best.step):
                    best = p
        if best is None:
            return None
        # the plan's r flag goes with it: a plan its sender made without (19f) bounds nothing
        # of its replans since, and the controller bounds it by its reachable box instead
        acks = best.acks.get(self.mission.vid) if best.acks is not None else None
        return HeldPlan(best.step, best.states, best.rate_limited, acks)

    def begin_step(self, k: int, now: float) -> bool:
        """Start step ``k`` at ``now`` (s); call it before feeding the step's payloads (else
        :meth:`control` calls it). True when the host stalled: more than ``t_c`` (and more than
        one step) since the previous step (SIGSTOP, a frozen machine). Then the vehicle latches
        the failsafe, drops the plans it held and rejects (STALE) every plan sent before
        ``now``: what queued up during the stall is old, and hearing it now must not refresh the
        detector's timers. The detector is updated at ``now`` before anything new is heard, so
        it sees the silence: own fast channel failed (and the neighbours lost after a stall
        longer than ``lost_after``); it recovers only with its hysteresis once fresh fast
        messages flow. The failsafe is released when the own fault has cleared and no neighbour
        is lost."""
        if self._begun == k:
            return False
        if self._begun is None:
            self._k = k - 1  # the first step (k > 0 for a restarted vehicle): no FUTURE rejects
        self._begun = k
        last, self._last_now = self._last_now, now
        if last is None or now - last <= max(self.mission.detector.t_c, self.mission.dt) + 1e-9:
            return False
        self.stalls += 1
        self._resumed_at = now
        # the detector sees the stall's silence before anything new is heard (a fresh plan
        # arriving before this step's update would otherwise hide it)
        self.detector.update(now)
        self._k = k - 1  # the receive checks compare against the step before this one
        self._plans.clear()
        self._previous.clear()
        self._stall_latched = True
        self.controller.latch_failsafe()
        return True

    def control(self, k: int, now: float, x: FloatArray, step_late_ms: float = 0.0) -> StepOutput:
        """Run step ``k`` at time ``now`` (s) from the measured state ``x`` (4,)."""
        if not np.isfinite(x).all():
            raise ValueError(f"vehicle {self.vid}: non-finite state {x}")
        self.begin_step(k, now)
        self._k = k
        m = self.mission
        det = self.detector.update(now)
        H, L = m.controller.horizon, m.controller.tail_length
        # targets and offsets: read-only views into the mission's per-formation caches; the
        # neighbours' targets are looked up lazily (the controller reads them only for the
        # neighbours it predicts a tail for, in Problem 3)
        situation = Situation(
            k=k,
            plans={j: self._freshest(j, k) for j in m.neighbours},
            faulty=det.faulty,
            lost=det.lost,
            own_fault=det.own_fast_failed,
            target=m.target_view(m.vid, k, H),
            offsets=m.offsets_view(k),
            neighbour_targets=m.neighbour_targets(k, H + L),
        )
        decision = self.controller.step(x, situation)
        if self.controller.failsafe_latched and det.mode == VehicleMode.NORMAL:
            self.controller.release_failsafe()
        if self._stall_latched and not det.own_fast_failed and not det.lost:
            self._stall_latched = False
            self.controller.release_failsafe()
        mode = VehicleMode.FAILSAFE if decision.problem == Problem.FAILSAFE else det.mode
        self._seq += 1
        plan = PlanMsg(
            sender=m.vid,
            boot=self.boot,
            seq=self._seq,
            step=k,
            sent_at=now,
            states=decision.states,
            inputs=decision.inputs,
            mode=mode,
            rate_limited=decision.rate_limited,
            degraded=decision.degraded,
            acks=decision.planes,
        )
        self.sent += 1
        rejected = self.rejected
        counters = {
            "sent": self.sent,
            "received": self.received,
            "rejected": rejected.total(),
            "lost_packets": sum(det.lost_packets.values()),
        }
        if self.stalls:
            counters["stalls"] = self.stalls
        if self.equivocation.events:
            counters["equivocations"] = self.equivocation.events
        for reason in sorted(rejected):
            counters[f"rejected_{reason}"] = rejected[reason]
        telemetry = TelemetryMsg(
            sender=m.vid,
            boot=self.boot,
            step=k,
            t=now,
            state=np.array(x, dtype=np.float64),  # a copy
            applied=decision.applied,
            mode=mode,
            faulty_neighbours=tuple(sorted(det.faulty)) if det.faulty else (),
            lost_neighbours=tuple(sorted(det.lost)) if det.lost else (),
            info_age=dict(decision.ages),
            solve_ms=decision.solve_ms,
            qp_status=decision.status
            if decision.problem != Problem.FALLBACK
            else f"fallback:{decision.status}",
            fast_ok=not det.own_fast_failed,
            slow_ok=True,
            deadline_misses=self.deadline_misses,
            qp_failures=self.controller.qp_failures,
            step_late_ms=step_late_ms,
            problem=decision.problem.value,
            fast_latency_ms=tuple(self._fast_latency_ms),
            counters=counters,
        )
        self._fast_latency_ms.clear()
        return StepOutput(plan, telemetry, decision, det)
