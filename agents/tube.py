"""Reachable tube of a neighbour known only through a stale plan (paper Problem 2, eqs. 14-17).

A neighbour's plan made at step ``m`` is what we hold at our step ``k = m + a`` (``a`` the
information age in steps). Every later plan of that neighbour changes its input at a given
absolute step by at most ``mu`` per replan (the input-rate bound 19f), so at absolute step ``s``
its applied input differs from the stale plan's by at most

    bound_s = min((s - m) * mu, full)                      (the chain of 19f, eq. 17)

and by ``full`` (the whole input range, ``2 u_max``) where the stale plan has no input, or for a
lost neighbour whose rate limit cannot be assumed. By (15)-(16) the position deviation at step
``n`` lies in the zonotope ``sum_{s=m}^{n-1} Phi^{n-1-s} B box(bound_s)``; this module returns the
half-widths of its bounding box per axis, ``h_n = sum_s |[Phi^{n-1-s} B]_pos| bound_s``.
The paper's constant ``d mu`` is this bound at the executed step. Collision avoidance keeps
``d_min`` from the nearest point of the box: the support ``|n_x| h_x + |n_y| h_y``.

The tube is claimed for the neighbour's *true* position at the absolute steps ``m..m+H`` and
beyond, provided the neighbour really obeyed (19f) on every replan after ``m``; see
``tests/agents/test_tube.py`` for the property test of that claim.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.dynamics import DiscreteModel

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
    return np.asarray(np.abs(direction[..., 0]) * h[..., 0] + np.abs(direction[..., 1]) * h[..., 1])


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
