"""Plans in time: aligning a neighbour's plan to our step by its stamp, and shifting our own.

A plan made at step ``m`` holds states at absolute steps ``m..m+H``. At our step ``k`` its
information age is ``a = k - m`` (measured from the stamps, never assumed), and its prediction
for our step ``k + tau`` is its state ``a + tau``; past its end the neighbour's own model carries
the last state forward with zero input (the neighbour's dynamics are known, paper section II).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agents.dynamics import NX, DiscreteModel, Prediction, braking_input

FloatArray = npt.NDArray[np.float64]


def align(
    model: DiscreteModel,
    states: FloatArray,
    age: int,
    horizon: int,
    out: FloatArray | None = None,
    prediction: Prediction | None = None,
) -> FloatArray:
    """Predicted states at our steps ``k+1..k+horizon`` from a plan of age ``age`` (steps)
    with states ``(Hp+1, 4)``. Shape ``(horizon, 4)``, written into ``out`` when given.
    ``prediction`` (of the model) extrapolates in one product when it reaches far enough."""
    hp = states.shape[0] - 1
    first = age + 1
    if out is None:
        out = np.empty((horizon, NX))
    covered = max(0, min(horizon, hp - first + 1))
    if covered:
        out[:covered] = states[first : first + covered]
    if covered < horizon:
        # zero-input extrapolation from the plan's end: A^(skip+1) .. A^(skip+m) x_end
        skip, m = max(0, first + covered - hp - 1), horizon - covered
        x = states[hp]
        if prediction is not None and prediction.phi.shape[0] >= NX * (skip + m):
            powers = prediction.phi[NX * skip : NX * (skip + m)]
            out[covered:] = (powers @ x).reshape(m, NX)
            return out
        A = model.A
        for _ in range(skip):
            x = A @ x
        for i in range(covered, horizon):
            x = np.matmul(A, x, out=out[i])
    return out


def braking_rollout(
    model: DiscreteModel, x0: FloatArray, steps: int
) -> tuple[FloatArray, FloatArray]:
    """States ``(steps+1, 4)`` and inputs ``(steps, 2)`` of braking to rest from ``x0``."""
    states = np.empty((steps + 1, NX))
    inputs = np.empty((steps, 2))
    states[0] = x0
    for t in range(steps):
        inputs[t] = braking_input(model, states[t][2:])
        states[t + 1] = model.step(states[t], inputs[t])
    return states, inputs


def shifted(
    model: DiscreteModel,
    x0: FloatArray,
    inputs: FloatArray,
    shift: int,
    horizon: int,
    prediction: Prediction | None = None,
) -> tuple[FloatArray, FloatArray, int]:
    """The previous plan's inputs shifted by ``shift`` steps, extended by braking, rolled out
    from ``x0``: ``(states (H+1,4), inputs (H,2), n_kept)`` where ``n_kept`` counts the inputs
    that came from the previous plan (0 = it ran out, pure braking). ``prediction`` (of the
    model, over at least ``horizon`` steps) rolls the kept inputs out in one product."""
    kept = inputs[shift:horizon] if shift < inputs.shape[0] else np.zeros((0, 2))
    n = kept.shape[0]
    states = np.empty((horizon + 1, NX))
    out = np.empty((horizon, 2))
    states[0] = x0
    first = 0  # the first step still to roll out one by one
    if prediction is not None and n:
        out[:n] = kept
        states[1 : n + 1] = prediction.states(x0, kept)
        first = n
    for t in range(first, horizon):
        out[t] = kept[t] if t < n else braking_input(model, states[t][2:])
        states[t + 1] = model.step(states[t], out[t])
    return states, out, n
