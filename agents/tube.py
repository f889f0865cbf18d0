"""Reachable tube of a neighbour known only through a stale plan (paper Problem 2, eqs. 14-17).

:class:`Tube` gives the half-widths (m) of the 19f tube of a plan of age ``a`` over our horizon
(``h_n = sum_s |[Phi^{n-1-s} B]_pos| bound_s``, ``bound_s = min((s - m) mu, 2 u_max)``, eq. 17);
:func:`paper_half_widths` the paper's constant ``d mu``; :func:`lost_reach` the bounded box of a
lost neighbour (full range until its failsafe latch, braking after); :func:`free_reach` the box
of a plan made without 19f. Derivations, assumptions and property tests: ``docs/tube.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.dynamics import DiscreteModel, braking_input

FloatArray = npt.NDArray[np.float64]


def position_response(model: DiscreteModel, length: int) -> FloatArray:
    """``g[j, axis] = [A^j B]_{pos axis, axis}`` for ``j = 0..length-1``: the position response
    (m) at ``j+1`` steps after a unit input (m/s^2) held for one step. Shape ``(length, 2)``."""
    g = np.empty((length, 2))
    M = model.B.copy()
    for j in range(length):
        g[j, 0] = M[0, 0]
        g[j, 1] = M[1, 1]
        M = model.A @ M
    return g


def input_deviation_bounds(
    steps: int, plan_horizon: int, mu: FloatArray, full: FloatArray, lost: bool = False
) -> FloatArray:
    """Bounds (m/s^2) on ``|u_true_s - u_stale_s|`` per axis for ``s = m .. m+steps-1``,
    shape ``(steps, 2)``. ``plan_horizon`` is the stale plan's number of inputs."""
    s = np.arange(steps, dtype=np.float64)[:, None]
    bounds = np.minimum(s * mu[None, :], full[None, :])
    if lost:
        bounds[1:] = full
    bounds[plan_horizon:] = full
    return bounds


def half_widths(g: FloatArray, bounds: FloatArray) -> FloatArray:
    """Box half-widths (m) of the position deviation at ``n = m .. m+len(bounds)``, shape
    ``(len(bounds) + 1, 2)``; row 0 is zero (the plan starts at the true state)."""
    n = bounds.shape[0]
    h = np.zeros((n + 1, 2))
    ag = np.abs(g[:n])
    for axis in range(2):
        h[1:, axis] = np.convolve(ag[:, axis], bounds[:, axis])[:n]
    return h


def support(h: FloatArray, direction: FloatArray) -> FloatArray:
    """Support of boxes with half-widths ``h`` (..., 2) in unit directions (..., 2): the margin
    (m) to add to ``d_min`` so that the nearest point of the box keeps the distance."""
    return np.asarray(np.add.reduce(np.abs(direction) * h, axis=-1))


@dataclass
class Tube:
    """Tube half-widths of a neighbour over our horizon, cached per (age, lost): ``mu`` and the
    model are fixed for a vehicle, so a tube costs nothing after its first use."""

    model: DiscreteModel
    horizon: int
    mu: FloatArray  # (2,) m/s^2 per replan
    _g: FloatArray = field(init=False, repr=False)
    _cache: dict[tuple[int, bool], FloatArray] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        self._g = position_response(self.model, 4 * self.horizon + 8)

    def over_horizon(self, age: int, lost: bool = False) -> FloatArray:
        """Half-widths (m) at our steps ``k + 1 .. k + H`` for a plan of age ``age`` (steps),
        shape ``(H, 2)``."""
        key = (age, lost)
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        steps = age + self.horizon
        if steps > self._g.shape[0]:
            self._g = position_response(self.model, 2 * steps)
        full = np.full(2, 2.0 * self.model.u_max)
        bounds = input_deviation_bounds(steps, self.horizon, self.mu, full, lost)
        h = half_widths(self._g, bounds)[age + 1 : age + 1 + self.horizon]
        h.setflags(write=False)
        self._cache[key] = h
        return h


def paper_half_widths(model: DiscreteModel, age: int, horizon: int, mu: FloatArray) -> FloatArray:
    """The paper's tube (eqs. 16-17 as written): every input of a plan of age ``age`` deviates
    by at most the constant ``age * mu`` (capped at the full range) over the whole horizon.
    Half-widths (m) at our steps ``k + 1 .. k + H``, shape ``(H, 2)``. Unlike
    :meth:`Tube.over_horizon` it does not grow with the distance from the plan's stamp, so it
    holds the true positions only while the neighbour's replans stay within ``age * mu`` of
    the stale plan at every step (the paper's reading of the chain of 19f)."""
    steps = age + horizon
    g = position_response(model, steps)
    full = 2.0 * model.u_max
    bounds = np.full((steps, 2), min(age * mu[0], full))
    bounds[:, 1] = min(age * mu[1], full)
    return half_widths(g, bounds)[age + 1 : age + 1 + horizon]


# ---- lost neighbours: full range until the failsafe latch, the braking envelope after --------


def latch_offset(lost_after: float, dt: float, extra_delay: float = 0.0) -> int:
    """Steps after the stamp ``m`` of the last plan we hold from a lost neighbour by which that
    neighbour has latched the failsafe: its input at absolute step ``m + latch_offset(...)`` and
    every later one is a braking input (:func:`agents.dynamics.braking_input`). ``lost_after``,
    ``dt`` and ``extra_delay`` (a delayed channel's, unused by the controller) in s. Derivation
    and assumptions: ``docs/tube.md``, "When it has latched".
    """
    if dt <= 0 or lost_after < 0 or extra_delay < 0:
        raise ValueError("latch_offset needs dt > 0, lost_after >= 0, extra_delay >= 0")
    return 2 + math.floor((lost_after + extra_delay) / dt + 1e-9)


def lost_reach(
    model: DiscreteModel, x_m: FloatArray, latch: int, steps: int
) -> tuple[FloatArray, FloatArray]:
    """Per-axis bounds ``(lo, hi)`` (m), each ``(steps + 1, 2)``, on the position of a neighbour
    at absolute steps ``m .. m + steps``, given its state ``x_m`` (4,) at ``m`` (the measured
    state its last plan starts from), when it may apply any input in its box ``|u| <= u_max``
    (keeping ``|v| <= max(v_max, |v_m|)`` per axis) up to step ``m + latch - 1`` and brakes with
    :func:`agents.dynamics.braking_input` from step ``m + latch`` on (or from any earlier step:
    an earlier latch stays inside). Tight; constant once braking has come to rest. Derivation:
    ``docs/tube.md``, "Where it can be".
    """
    if latch < 0 or steps < 0:
        raise ValueError("latch and steps must be >= 0")
    a_pv, a_vv = float(model.A[0, 2]), float(model.A[2, 2])
    b_p, b_v = float(model.B[0, 0]), float(model.B[2, 0])
    u_max = model.u_max
    # rows: (upper x, upper y, -lower x, -lower y); the lower bound is the upper bound of -x
    p = np.array([x_m[0], x_m[1], -x_m[0], -x_m[1]], dtype=np.float64)
    v = np.array([x_m[2], x_m[3], -x_m[2], -x_m[3]], dtype=np.float64)
    v_cap = np.maximum(model.v_max, np.abs(v))
    out = np.empty((steps + 1, 4))
    out[0] = p
    for n in range(steps):
        if n < latch:
            u = np.clip((v_cap - a_vv * v) / b_v, -u_max, u_max)
        else:
            u = braking_input(model, v)  # elementwise: the same input per axis
        p = p + a_pv * v + b_p * u
        v = a_vv * v + b_v * u
        out[n + 1] = p
    hi = out[:, :2].copy()
    lo = -out[:, 2:]
    return lo, hi


def free_reach(model: DiscreteModel, x_m: FloatArray, steps: int) -> tuple[FloatArray, FloatArray]:
    """Per-axis bounds ``(lo, hi)`` (m), each ``(steps + 1, 2)``, on the position of a
    neighbour at absolute steps ``m .. m + steps`` from its measured state ``x_m`` (4,) at
    ``m`` when nothing is known of its inputs but its box (``|u| <= u_max``, ``|v| <= v_max``):
    :func:`lost_reach` with a latch that never comes. The box of a plan made without the rate
    limit (19f); see ``docs/tube.md``, "A plan made without 19f"."""
    return lost_reach(model, x_m, steps, steps)
