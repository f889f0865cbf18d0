"""The QP's per-neighbour terms: each neighbour's prediction, its box and the collision rows.

A neighbour's plan is aligned to our steps (m, m/s); its box is its 19f tube (``agents.tube``,
eq. 17), the paper's constant ``d mu`` tube, a lost neighbour's bounded box or the reach box of
a plan made without 19f; each row's normal points from the box's nearest point to our previous
plan, and its margin (m) is the box's support. Why nearest points: ``docs/certificate.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.controller_data import ControllerConfig, HeldPlan, Situation
from agents.dynamics import NX, Prediction
from agents.plans import align
from agents.qp import all_finite
from agents.qp_data import Neighbours, Tail
from agents.tube import Tube, free_reach, latch_offset, lost_reach, paper_half_widths, support

FloatArray = npt.NDArray[np.float64]


@dataclass
class NeighbourTerms:
    """Builds the :class:`agents.qp_data.Neighbours` of each step for one controller, with the
    boxes it has computed cached per neighbour plan (reach boxes), age (paper tubes) and
    formation (offsets)."""

    config: ControllerConfig
    tube: Tube  # the 19f tube of this vehicle's mu and model
    prediction: Prediction  # the model over 2H steps (alignment of stale plans)
    _lost_cache: dict[int, tuple[int, int | None, FloatArray, FloatArray]] = field(
        default_factory=dict, init=False
    )  # neighbour -> (plan step, latch, lo, hi) of its reachable box (lost_reach / free_reach)
    _offsets_of: Mapping[int, FloatArray] | None = field(default=None, init=False)
    _offsets_stacked: FloatArray = field(init=False)  # (N, 4) of ``_offsets_of``
    _paper_tubes: dict[int, FloatArray] = field(default_factory=dict, init=False)

    def build(
        self,
        x: FloatArray,
        s: Situation,
        own_previous: FloatArray,
        tube_set: frozenset[int],
        tails: tuple[int, ...],
        rated: frozenset[int] = frozenset(),
        paper: bool = False,
    ) -> Neighbours:
        """The QP's per-neighbour data at step ``s.k``, stacked: predictions aligned to our
        steps ``k+1..k+H`` (m, m/s), collision normals from the nearest point of each box to
        ``own_previous`` ((H, 4), our previous plan at those steps), tube margins (m) and, for
        the tail neighbours, the tail's start and targets. ``tube_set`` are the neighbours with
        a tube (faulty or lost), ``rated`` the healthy ones whose plans obey (19f): they get the
        same 19f tube of their plan's age (no tail). ``paper``: the paper's constant tube."""
        c = self.config
        H, model = c.horizon, c.model
        if not c.neighbours:
            return Neighbours.of([], H)
        own_pos = own_previous[:, :2]
        n = len(c.neighbours)
        preds = np.zeros((n, H, NX))  # m, m/s: the predictions (zero for a missing plan)
        halves = np.zeros((n, H, 2))  # m, half-widths of each box (zero: no tube, the point)
        # per neighbour: plan, age and the box centre's offset from the prediction (None:
        # centred on it)
        held: list[tuple[HeldPlan, int, FloatArray | None] | None] = []
        for i, j in enumerate(c.neighbours):
            plan = s.plans.get(j)
            if plan is None or not all_finite(plan.states):
                # the codec rejects non-finite payloads; this guards the solver regardless
                held.append(None)
                continue
            age = s.k - plan.step
            align(model, plan.states, age, H, preds[i], self.prediction)
            shift: FloatArray | None = None
            if paper:
                if c.use_tube and j in tube_set:
                    halves[i] = self._paper_tube(age)
            elif c.use_tube and j in tube_set and j in s.lost and c.lost_after is not None:
                centre, halves[i] = self._lost_box(j, plan, s.k)
                preds[i, :, :2] = centre
            elif c.use_tube and j in tube_set and plan.rate_limited is False:
                # a faulty neighbour's plan made before its own detection: its replans since
                # need not obey 19f (the detection window), only its input box bounds it
                centre, halves[i] = self._reach_box(j, plan, s.k, None)
                shift = centre - preds[i, :, :2]
            elif c.use_tube and (j in tube_set or j in rated):
                halves[i] = self.tube.over_horizon(age, lost=j in s.lost)
            held.append((plan, age, shift))
        diffs = own_pos - preds[:, :, :2]  # own position minus the box's nearest point (below)
        for i, h in enumerate(held):
            if h is not None and h[2] is not None:
                diffs[i] -= h[2]
        if tube_set or rated:
            _from_box(diffs, halves)  # (a zero half-width leaves a row as it is)
        if all(h is not None for h in held):
            normals = _normals(diffs, x, preds)
        else:  # some neighbour without a usable plan: only the others' normals
            normals = np.zeros((n, H, 2))
            for i, h in enumerate(held):
                if h is not None:
                    normals[i] = _normals(diffs[i], x, preds[i])
        # m added to d_min: the boxes' support (zero without a tube)
        margins = support(halves, normals) if tube_set or rated else np.zeros((n, H))
        active = np.array([h is not None for h in held], dtype=bool)
        tail_of: dict[int, Tail] = {}
        for i, h in enumerate(held):
            if h is None:
                continue
            plan, age, shift = h
            if shift is not None:  # the box is centred off the prediction: shift the row
                margins[i] += np.einsum("ij,ij->i", normals[i], shift)
            elif i in tails:  # (no optimistic tail for a plan without 19f)
                nt = s.neighbour_targets[c.neighbours[i]]
                first = H - age  # our step index (0-based from k+1) where the tail begins, minus 1
                start = max(0, first)
                tt = nt[start : start + c.tail_length]
                if tt.shape[0] < c.tail_length:
                    tt = np.vstack([tt, np.repeat(nt[-1:], c.tail_length - tt.shape[0], axis=0)])
                a = age if 1 <= age <= c.tail_length else 0
                tail_of[i] = Tail(a, plan.states[-1], tt)
        hard = np.zeros((n, H), dtype=bool)
        return Neighbours(preds, self._offsets(s), normals, margins, active, hard, tail_of)

    def _paper_tube(self, age: int) -> FloatArray:
        """The paper's constant ``d mu`` tube of a plan of age ``age`` (cached per age)."""
        h = self._paper_tubes.get(age)
        if h is None:
            c = self.config
            h = self._paper_tubes[age] = paper_half_widths(
                c.model, age, c.horizon, np.full(2, c.mu)
            )
        return h

    def _offsets(self, s: Situation) -> FloatArray:
        """The formation offsets of the neighbours, stacked (N, 4), read-only: rebuilt only
        when the situation brings another offsets mapping (the mission shares one per
        formation, read-only, so the same mapping means the same offsets)."""
        if s.offsets is not self._offsets_of:
            stacked = np.array([s.offsets[j] for j in self.config.neighbours])
            stacked.setflags(write=False)
            self._offsets_of, self._offsets_stacked = s.offsets, stacked
        return self._offsets_stacked

    def _lost_box(self, j: int, plan: HeldPlan, k: int) -> tuple[FloatArray, FloatArray]:
        """Centre and half-widths (H, 2) of a lost neighbour's reachable box at our steps
        ``k+1..k+H`` (:func:`agents.tube.lost_reach` from its plan's measured state)."""
        c = self.config
        assert c.lost_after is not None
        return self._reach_box(j, plan, k, latch_offset(c.lost_after, c.model.dt))

    def _reach_box(
        self, j: int, plan: HeldPlan, k: int, latch: int | None
    ) -> tuple[FloatArray, FloatArray]:
        """Centre and half-widths (H, 2) of the box of every position neighbour ``j`` can
        reach at our steps ``k+1..k+H`` from its plan's measured state, with any input until
        ``latch`` steps after the plan and braking after (``None``: any input throughout, the
        box of a plan whose sender did not obey 19f, see :func:`agents.tube.free_reach`)."""
        c = self.config
        H, age = c.horizon, k - plan.step
        cached = self._lost_cache.get(j)
        if (
            cached is None
            or cached[0] != plan.step
            or cached[1] != latch
            or cached[2].shape[0] < age + H + 1
        ):
            if latch is None:
                lo, hi = free_reach(c.model, plan.states[0], 2 * (age + H))
            else:
                lo, hi = lost_reach(
                    c.model, plan.states[0], latch, max(2 * (age + H), latch + 4 * H)
                )
            cached = self._lost_cache[j] = (plan.step, latch, lo, hi)
        lo, hi = cached[2][age + 1 : age + 1 + H], cached[3][age + 1 : age + 1 + H]
        return (lo + hi) / 2.0, (hi - lo) / 2.0


def _from_box(diff: FloatArray, half: FloatArray) -> None:
    """Turn ``diff`` (..., H, 2), our position minus a box centre, into our position minus the
    box's nearest point (half-widths ``half``, same shape), in place; rows where we are inside
    the box (no nearest-point direction) keep the direction from the centre."""
    outside = diff - np.minimum(np.maximum(diff, -half), half)
    o0, o1 = outside[..., 0], outside[..., 1]
    ok = o0 * o0 + o1 * o1 > 1e-12
    diff[ok] = outside[ok]


def _normals(diff: FloatArray, x: FloatArray, pred: FloatArray) -> FloatArray:
    """Unit vectors (..., H, 2) from neighbours' predicted positions to ours, ``diff`` being
    ours minus theirs (m, (..., H, 2), one neighbour or several stacked, ``pred`` their
    predictions (..., H, 4)); where the two (nearly) coincide, the direction from the
    neighbour's first predicted position to our measured one ``x[:2]``."""
    dist = np.sqrt(np.add.reduce(diff * diff, axis=-1))[..., None]  # m, as np.linalg.norm
    if dist.min() > 1e-6:
        return np.asarray(diff / dist)  # the usual case: every row has its own direction
    if diff.ndim == 3:
        return np.stack([_normals(diff[i], x, pred[i]) for i in range(diff.shape[0])])
    fallback_dir = x[:2] - pred[0, :2]
    fb = fallback_dir / max(float(np.linalg.norm(fallback_dir)), 1e-9)
    return np.where(dist > 1e-6, diff / np.maximum(dist, 1e-9), fb)
