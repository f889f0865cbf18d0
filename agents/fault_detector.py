"""Fault detection and isolation of the fast channel (paper section III.A).

A pure state machine: time (s, on the fleet's shared time axis) is injected by the caller;
nothing here reads a clock, sleeps, threads or does I/O. Per neighbour a fast timer ``t_c``
(``V_F``), a both-channel timer ``lost_after`` (lost), a recovery hysteresis ``recovery_hold``
and a window of seqs (duplicates, late, lost packets). The rules, events and limits:
``docs/detector.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

from bus.messages import Channel, VehicleMode

__all__ = [
    "SEQ_WINDOW",
    "DetectorEvent",
    "DetectorParams",
    "DetectorState",
    "EventKind",
    "FaultDetector",
    "HeardResult",
]

_EPS = 1e-9  # s, tolerance of time comparisons against float rounding

SEQ_WINDOW = 64
"""Seqs remembered per (neighbour, channel) below the newest, to tell duplicates from late ones."""
_WINDOW_MASK = (1 << SEQ_WINDOW) - 1

EventKind = Literal[
    "own_fault", "own_recovered", "neighbour_fault", "neighbour_recovered", "lost", "found"
]


@dataclass(frozen=True, slots=True)
class DetectorParams:
    """Timeouts of the detector, all in seconds."""

    t_c: float  # fast-channel silence that means "that link failed"
    recovery_hold: float  # fast messages heard without a gap > t_c this long -> recovered
    lost_after: float  # silent on BOTH channels this long -> neighbour lost (> t_c)

    def __post_init__(self) -> None:
        if not self.t_c > 0.0:
            raise ValueError(f"t_c must be > 0, got {self.t_c}")
        if not self.recovery_hold >= 0.0:
            raise ValueError(f"recovery_hold must be >= 0, got {self.recovery_hold}")
        if not self.lost_after > self.t_c:
            raise ValueError(f"lost_after ({self.lost_after}) must be > t_c ({self.t_c})")


@dataclass(frozen=True, slots=True)
class HeardResult:
    """What :meth:`FaultDetector.heard` made of one message."""

    accepted: bool  # new sample (seq > newest): the timer was refreshed
    duplicate: bool  # this (boot, seq) was already seen on this channel: counted, not accepted
    gap: int  # packets missed just before this one (seq - newest - 1), 0 if none
    new_boot: bool = False  # the sender restarted (boot differs from the last one seen)
    late: bool = False  # seq never seen but older than the newest (reordered): not accepted


@dataclass(frozen=True, slots=True)
class DetectorEvent:
    """One transition noticed by :meth:`FaultDetector.update`."""

    kind: EventKind
    neighbour: int | None  # None for own_fault / own_recovered
    at: float  # s, the ``now`` of the update that noticed it
    silent_since: float | None  # s, last-heard time that made it silent; None for recoveries


_EMPTY: frozenset[int] = frozenset()


@dataclass(frozen=True, slots=True)
class DetectorState:
    """The detector's view after one update. Immutable: safe to hand to telemetry."""

    at: float  # s, the ``now`` of the update (``start`` before the first)
    own_fast_failed: bool
    faulty: frozenset[int]  # V_F
    lost: frozenset[int]
    mode: VehicleMode
    link_channel: Mapping[int, Channel]  # neighbour -> channel its plans are taken from
    # cumulative, per (neighbour, channel): seqs skipped by a gap that did not arrive late since
    lost_packets: Mapping[tuple[int, Channel], int]
    duplicates: int  # cumulative
    late: int = 0  # cumulative: late (reordered) messages, never accepted
    events: tuple[DetectorEvent, ...] = field(default=())

    def channel_for(self, neighbour: int) -> Channel:
        return self.link_channel[neighbour]


@dataclass(slots=True)
class _Link:
    """Mutable per-neighbour bookkeeping."""

    last_fast: float
    last_slow: float
    run_start: float  # first fast message of the current unbroken fast run
    in_vf: bool = False
    lost: bool = False
    departed_at: float | None = None  # s, when its process was reported gone (None: present)
    distrusted: bool = False  # caught equivocating since the last update: in V_F at the next


@dataclass(slots=True)
class _SeqTrack:
    boot: int | None = None
    seq: int = 0  # newest seq seen of this boot
    first: int = 0  # first seq seen of this boot (older ones were never counted as lost)
    seen: int = 0  # bit i set: seq - i was seen (i < SEQ_WINDOW)


def _mode(own: bool, faulty: frozenset[int], lost: frozenset[int]) -> VehicleMode:
    if own:
        return VehicleMode.FAULTY
    if lost:
        return VehicleMode.LOST_NEIGHBOUR
    if faulty:
        return VehicleMode.NEIGHBOUR_FAULTY
    return VehicleMode.NORMAL


class FaultDetector:
    """Fast-channel fault detection and isolation for vehicle ``me``.

    Call :meth:`heard` on every received plan message and :meth:`update` once per control step.
    """

    __slots__ = (
        "_duplicates",
        "_faulty",
        "_late",
        "_link_channel",
        "_links",
        "_lost",
        "_lost_packets",
        "_lost_packets_view",
        "_me",
        "_order",
        "_own",
        "_params",
        "_seq",
        "_state",
    )

    def __init__(
        self, me: int, neighbours: Sequence[int], params: DetectorParams, start: float
    ) -> None:
        order = tuple(sorted(neighbours))
        if len(set(order)) != len(order):
            raise ValueError(f"vehicle {me}: duplicate neighbours in {list(neighbours)}")
        if me in order:
            raise ValueError(f"vehicle {me} cannot be its own neighbour")
        self._me = me
        self._params = params
        self._order = order
        self._links = {n: _Link(last_fast=start, last_slow=start, run_start=start) for n in order}
        self._seq = {(n, ch): _SeqTrack() for n in order for ch in Channel}
        self._lost_packets = {(n, ch): 0 for n in order for ch in Channel}
        self._lost_packets_view: Mapping[tuple[int, Channel], int] | None = None
        self._duplicates = 0
        self._late = 0
        self._own = False
        self._faulty = _EMPTY
        self._lost = _EMPTY
        self._link_channel = self._channels()
        self._state = DetectorState(
            at=start,
            own_fast_failed=False,
            faulty=_EMPTY,
            lost=_EMPTY,
            mode=VehicleMode.NORMAL,
            link_channel=self._link_channel,
            lost_packets=self._packets_view(),
            duplicates=0,
            late=0,
        )

    # -- queries ---------------------------------------------------------------------------

    @property
    def me(self) -> int:
        return self._me

    @property
    def neighbours(self) -> tuple[int, ...]:
        return self._order

    @property
    def params(self) -> DetectorParams:
        return self._params

    @property
    def state(self) -> DetectorState:
        """The state computed by the last :meth:`update` (the initial state before any)."""
        return self._state

    def last_heard(self, neighbour: int, channel: Channel) -> float:
        """Time of the last accepted message from ``neighbour`` on ``channel``."""
        link = self._link(neighbour)
        return link.last_fast if channel is Channel.FAST else link.last_slow

    # -- inputs ----------------------------------------------------------------------------

    def departed(self, neighbour: int, now: float) -> None:
        """``neighbour``'s process was reported gone at ``now`` (s): lost at the next update."""
        link = self._link(neighbour)
        if link.departed_at is None:
            link.departed_at = now

    def arrived(self, neighbour: int, now: float) -> None:
        """``neighbour``'s process is reported present (again) at ``now`` (s). Its timers
        restart at ``now`` (a grace period, as at construction), so it is found at the next
        update and recovers from ``V_F`` only by the hysteresis."""
        link = self._link(neighbour)
        if link.departed_at is not None:
            link.departed_at = None
            link.last_slow = max(link.last_slow, now)

    def distrust(self, neighbour: int, now: float) -> None:
        """``neighbour`` was caught equivocating at ``now`` (s): in ``V_F`` at the next update,
        out of it only once fast messages have spanned ``recovery_hold`` from ``now``."""
        link = self._link(neighbour)
        link.distrusted = True
        link.run_start = max(link.run_start, now)

    def heard(
        self,
        neighbour: int,
        channel: Channel,
        boot: int,
        seq: int,
        now: float,
        *,
        fresh: bool = True,
    ) -> HeardResult:
        """Record a message from ``neighbour`` on ``channel`` received at ``now``.

        ``fresh=False`` for a fast message whose content is older than ``t_c`` (the caller
        judges that from its step stamp): its seq is tracked (duplicates, gaps) but it is no
        evidence that the fast link works, so the fast timer is not refreshed. Old plans
        replayed onto a failed fast key, or a fast link slower than ``t_c``, then cannot hide
        the failure."""
        link = self._link(neighbour)
        key = (neighbour, channel)
        track = self._seq[key]
        gap = 0
        new_boot = False
        if track.boot != boot:
            new_boot = track.boot is not None
            track.boot = boot
            track.seq = track.first = seq
            track.seen = 1
            if new_boot:
                link.departed_at = None  # it restarted: present again
        elif seq <= track.seq:
            offset = track.seq - seq
            bit = 1 << offset if offset < SEQ_WINDOW else 0
            if track.seen & bit:
                self._duplicates += 1
                return HeardResult(accepted=False, duplicate=True, gap=0)
            self._late += 1
            if bit:
                track.seen |= bit
                if seq > track.first:  # its gap counted it as lost: it was only late
                    self._lost_packets[key] -= 1
                    self._lost_packets_view = None
            return HeardResult(accepted=False, duplicate=False, gap=0, late=True)
        else:
            shift = seq - track.seq
            gap = shift - 1
            track.seq = seq
            track.seen = ((track.seen << shift) | 1) & _WINDOW_MASK if shift < SEQ_WINDOW else 1
            if gap:
                self._lost_packets[key] += gap
                self._lost_packets_view = None
        if channel is Channel.FAST:
            if fresh:
                if now - link.last_fast > self._params.t_c + _EPS:
                    link.run_start = now  # the previous run broke: a new one starts here
                if now > link.last_fast:
                    link.last_fast = now
        elif now > link.last_slow:
            link.last_slow = now
        return HeardResult(accepted=True, duplicate=False, gap=gap, new_boot=new_boot)

    def update(self, now: float) -> DetectorState:
        """Apply the rules at time ``now`` and return the new state with its transitions."""
        p = self._params
        silent_after = p.t_c + _EPS
        hold = p.recovery_hold - _EPS
        lost_after = p.lost_after + _EPS
        links = self._links

        # Pass 1: raw silence and qualifying runs.
        all_silent = bool(links)
        any_qualifying = False
        latest_fast = float("-inf")
        silent: dict[int, bool] = {}
        qualifying: dict[int, bool] = {}
        for n, link in links.items():
            s = now - link.last_fast > silent_after
            q = not s and link.last_fast - link.run_start >= hold
            silent[n] = s
            qualifying[n] = q
            if not s:
                all_silent = False
            if q:
                any_qualifying = True
            if link.last_fast > latest_fast:
                latest_fast = link.last_fast

        events: list[DetectorEvent] = []
        own = self._own
        if not own and all_silent:
            own = True
            events.append(DetectorEvent("own_fault", None, now, latest_fast))
        elif own and any_qualifying:
            own = False
            events.append(DetectorEvent("own_recovered", None, now, None))

        # Pass 2: per-neighbour membership of V_F and of the lost set.
        changed = own != self._own
        for n in self._order:
            link = links[n]
            if own or link.departed_at is not None or link.distrusted:
                in_vf = True
                link.distrusted = False
            elif link.in_vf:
                in_vf = not qualifying[n]
            else:
                in_vf = silent[n]
            if in_vf != link.in_vf:
                link.in_vf = in_vf
                changed = True
                if in_vf:
                    events.append(DetectorEvent("neighbour_fault", n, now, link.last_fast))
                else:
                    events.append(DetectorEvent("neighbour_recovered", n, now, None))
            last_any = link.last_fast if link.last_fast > link.last_slow else link.last_slow
            is_lost = now - last_any > lost_after or link.departed_at is not None
            if link.departed_at is not None:
                last_any = min(last_any, link.departed_at)
            if is_lost != link.lost:
                link.lost = is_lost
                changed = True
                if is_lost:
                    events.append(DetectorEvent("lost", n, now, last_any))
                else:
                    events.append(DetectorEvent("found", n, now, None))

        if changed:
            self._own = own
            self._faulty = frozenset(n for n, lk in links.items() if lk.in_vf)
            self._lost = frozenset(n for n, lk in links.items() if lk.lost)
            self._link_channel = self._channels()
        self._state = DetectorState(
            at=now,
            own_fast_failed=self._own,
            faulty=self._faulty,
            lost=self._lost,
            mode=_mode(self._own, self._faulty, self._lost),
            link_channel=self._link_channel,
            lost_packets=self._packets_view(),
            duplicates=self._duplicates,
            late=self._late,
            events=tuple(events),
        )
        return self._state

    # -- helpers ---------------------------------------------------------------------------

    def _link(self, neighbour: int) -> _Link:
        try:
            return self._links[neighbour]
        except KeyError:
            raise ValueError(f"vehicle {self._me}: {neighbour} is not a neighbour") from None

    def _channels(self) -> Mapping[int, Channel]:
        return MappingProxyType(
            {
                n: Channel.SLOW if (self._own or lk.in_vf) else Channel.FAST
                for n, lk in self._links.items()
            }
        )

    def _packets_view(self) -> Mapping[tuple[int, Channel], int]:
        if self._lost_packets_view is None:
            self._lost_packets_view = MappingProxyType(dict(self._lost_packets))
        return self._lost_packets_view
