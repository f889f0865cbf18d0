"""The controller's memory of its own plans: the last one published and the last one solved.

The published plan is the centre of the rate box (19f: each input within ``mu`` m/s^2 per axis
of the previous plan's input for the same step) and gives the linearization points; the solved
plan is what a fallback shifts. States (H+1, 4) in m, m/s; inputs (H, 2) in m/s^2. See
``docs/controller.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.dynamics import DiscreteModel, Prediction
from agents.plans import align, shifted

FloatArray = npt.NDArray[np.float64]


@dataclass
class PlanMemory:
    """The previous plans of one controller, and the boxes and rollouts made from them."""

    model: DiscreteModel
    horizon: int  # H, steps
    mu: float  # m/s^2 per replan per axis (19f)
    step: int | None = field(default=None, init=False)  # step of the plan published last
    states: FloatArray | None = field(default=None, init=False)  # (H+1, 4) of that plan
    inputs: FloatArray | None = field(default=None, init=False)  # (H, 2) of that plan
    solved_step: int | None = field(default=None, init=False)  # step of the plan solved last
    solved_inputs: FloatArray | None = field(default=None, init=False)  # (H, 2) of that plan
    full_box: tuple[FloatArray, FloatArray] = field(init=False)  # (H, 2) each, read-only
    prediction: Prediction = field(init=False)  # the model over 2H steps (rollouts)
    _shifted_cache: tuple[int, FloatArray, FloatArray] | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        lo = np.full((self.horizon, 2), -self.model.u_max)
        hi = np.full((self.horizon, 2), self.model.u_max)
        lo.setflags(write=False)
        hi.setflags(write=False)
        self.full_box = (lo, hi)
        # over 2H steps: a stale plan's extrapolation reaches up to H + its age past its end
        self.prediction = Prediction.of(self.model, 2 * self.horizon)

    def remember(self, k: int, states: FloatArray, inputs: FloatArray, solved: bool) -> None:
        """The plan of step ``k`` is the one published; ``solved``: a fallback may shift it."""
        self.step, self.states, self.inputs = k, states, inputs
        self._shifted_cache = None
        if solved:
            self.solved_step, self.solved_inputs = k, inputs

    def rate_box(self, k: int, rate_limited: bool) -> tuple[FloatArray, FloatArray]:
        """Input box (m/s^2, (H, 2) each): the full range, or tightened to the previous plan's
        inputs +- mu (19f). The full box is one shared read-only pair."""
        if not rate_limited:
            return self.full_box
        assert self.inputs is not None and self.step is not None
        u_lo, u_hi = self.full_box[0].copy(), self.full_box[1].copy()
        shift = k - self.step
        prev = self.inputs[shift:]
        n = min(prev.shape[0], self.horizon)
        u_lo[:n] = np.maximum(u_lo[:n], prev[:n] - self.mu)
        u_hi[:n] = np.minimum(u_hi[:n], prev[:n] + self.mu)
        return u_lo, u_hi

    def shifted_previous(self, x: FloatArray, k: int) -> FloatArray:
        """(H+1, 4) the previous plan's inputs shifted to step ``k``, extended by braking and
        rolled out from ``x`` (the centre of the rate box); computed once per step."""
        cached = self._shifted_cache
        if cached is not None and cached[0] == k and cached[1] is x:
            return cached[2]
        assert self.inputs is not None and self.step is not None
        states, _, _ = shifted(
            self.model, x, self.inputs, k - self.step, self.horizon, self.prediction
        )
        self._shifted_cache = (k, x, states)
        return states

    def own_previous(self, k: int, x: FloatArray) -> FloatArray:
        """Our previous plan aligned to steps k+1..k+H (linearization points), or a constant-
        velocity guess at the start."""
        if self.states is not None and self.step is not None:
            shift = k - self.step
            return align(self.model, self.states, shift, self.horizon, None, self.prediction)
        taus = np.arange(1, self.horizon + 1)[:, None] * self.model.dt
        guess = np.tile(x, (self.horizon, 1))
        guess[:, :2] += taus * x[2:]
        return guess

    def fallback(self, x: FloatArray, k: int) -> tuple[FloatArray, FloatArray, int] | None:
        """The last solved plan shifted to step ``k``, extended by braking, rolled out from
        ``x``: ``(states, inputs, n_kept)``; None when nothing was solved yet."""
        if self.solved_inputs is None or self.solved_step is None:
            return None
        return shifted(self.model, x, self.solved_inputs, k - self.solved_step, self.horizon)
