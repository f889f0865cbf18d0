"""Agreed separating planes (an Algorithm 2 option): per neighbour, the planes both may hold.

A plane ``t`` of a pair is the pair's two plans made at step ``t`` (positions at steps
``t+1..t+H``, held at their last position beyond); at step ``tau`` it bisects the two planned
positions, and each vehicle keeps ``d_min / 2`` on its side (the rows of
:func:`plane_rows`). Plane ``BOOTSTRAP`` is the pair's two initial positions, held by both
from the start. The protocol (acks, the confirmed plane, the drop and add rules) is the pure
functions here; :class:`PlaneBook` keeps one vehicle's sets. The argument:
``docs/certificate.md``, "Agreed separating planes (option)".
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

BOOTSTRAP = -1  # the plane of the two initial positions, held by both from the start
PLANE_SLOTS = 4  # the most planes held per neighbour (a full set refuses new planes)


@dataclass(frozen=True, slots=True)
class PlaneStart:
    """What both sides of every pair know before any plan: the initial positions (m)."""

    own: tuple[float, float]
    neighbours: Mapping[int, tuple[float, float]]


def confirmed(held: Iterable[int], acked: Iterable[int] | None) -> int | None:
    """The confirmed plane: the newest held plane the neighbour's latest ack says it holds
    (None: no ack yet, nothing is confirmed but the start, which is never dropped)."""
    if acked is None:
        return None
    common = set(held) & set(acked)
    return max(common) if common else None


def kept_after_drop(held: Iterable[int], confirmed_step: int | None) -> list[int]:
    """The drop rule: only planes older than the confirmed one may go (all of them do)."""
    steps = sorted(held)
    if confirmed_step is None:
        return steps
    return [t for t in steps if t >= confirmed_step]


def may_add(held: Iterable[int], t: int, slots: int = PLANE_SLOTS) -> bool:
    """The cap: a plane is added only to a set with room (never by dropping another)."""
    steps = set(held)
    return t not in steps and len(steps) < slots and (not steps or t > max(steps))


def positions_at(states: FloatArray, t: int, k: int, horizon: int) -> FloatArray:
    """(H, 2) m: the positions of a plan made at step ``t`` (``states`` (H+1, 4), its row
    ``i`` at step ``t + i``) at steps ``k+1..k+H``, held at its last position beyond its end."""
    idx = np.minimum(np.arange(k + 1 - t, k + 1 - t + horizon), states.shape[0] - 1)
    return np.asarray(states[idx, :2])


def plane_rows(
    own: FloatArray, theirs: FloatArray, d_min: float, eps: float
) -> tuple[FloatArray, FloatArray] | None:
    """The rows ``n . p_tau >= h_tau`` of one plane at our steps (``own``, ``theirs``: (H, 2)
    the two planned positions, m): ``n`` from theirs to ours, ``h`` the midpoint's value plus
    ``d_min / 2 + eps``. The neighbour's rows are the mirror (exactly ``-n``, the same
    midpoint), so both kept give ``d_min``. None where the two positions coincide."""
    diff = own - theirs
    dist = np.sqrt(np.add.reduce(diff * diff, axis=-1))
    if not dist.min() > 1e-9:
        return None
    normals = diff / dist[:, None]
    mid = (own + theirs) / 2.0
    bounds = np.einsum("hk,hk->h", normals, mid) + (d_min / 2.0 + eps)
    return normals, bounds


@dataclass
class PlaneBook:
    """One vehicle's plane sets, one per neighbour, and its own recent plans (the other half
    of every plane it adds). Planes are keyed by step; each holds both plans' states."""

    start: PlaneStart
    horizon: int  # H, steps
    slots: int = PLANE_SLOTS
    sets: dict[int, dict[int, tuple[FloatArray, FloatArray]]] = field(
        default_factory=dict, init=False
    )  # neighbour -> step -> (own states, neighbour states), (H+1, 4) each
    _own: dict[int, FloatArray] = field(default_factory=dict, init=False)  # step -> states
    _tried: dict[int, int] = field(default_factory=dict, init=False)  # neighbour -> last step

    def __post_init__(self) -> None:
        own = _held(self.start.own, self.horizon)
        for j, pos in self.start.neighbours.items():
            self.sets[j] = {BOOTSTRAP: (own, _held(pos, self.horizon))}

    def remember_own(self, k: int, states: FloatArray) -> None:
        """Our plan of step ``k`` (what the neighbours receive: the codec carries float64
        bit-exactly); plans older than the oldest any set could still add are forgotten."""
        self._own[k] = states
        for old in [t for t in self._own if t < k - 4 * self.horizon]:
            del self._own[old]

    def update(
        self,
        j: int,
        acked: Iterable[int] | None,
        plan: tuple[int, FloatArray] | None,
        keeps: Callable[[FloatArray, FloatArray], bool],
    ) -> None:
        """One step's protocol for neighbour ``j``: drop what its ack allows, then add the
        plane of its plan ``plan`` (step, states) when ``keeps(own, theirs)`` (the plane's two
        plans' states) says our next QP's feasible point keeps the plane's rows."""
        held = self.sets[j]
        kept = set(kept_after_drop(held, confirmed(held, acked)))
        for t in [t for t in held if t not in kept]:
            del held[t]
        if plan is None:
            return
        t, states = plan
        if self._tried.get(j) == t:
            return  # each neighbour plan is judged once (a plane not added is never acked)
        self._tried[j] = t
        own = self._own.get(t)
        if own is None or not may_add(held, t, self.slots):
            return
        if keeps(own, states):
            held[t] = (own, states)

    def acks(self) -> dict[int, tuple[int, ...]]:
        """Per neighbour, the steps of the planes held (what our plan message carries)."""
        return {j: tuple(sorted(held)) for j, held in self.sets.items()}


def _held(pos: tuple[float, float], horizon: int) -> FloatArray:
    """(H+1, 4) a plan at rest at ``pos`` (m): the start plane's half."""
    out = np.zeros((horizon + 1, 4))
    out[:, :2] = pos
    return out
