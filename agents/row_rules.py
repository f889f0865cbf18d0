"""Algorithm 2's rules for the collision rows: which are hard, capped or relaxed.

Which neighbours get the 19f tube (:func:`rated_neighbours`), the tube margin a row the
previous plan does not keep may ask (:func:`row_caps`), the hardened rows that make the shifted
previous plan a feasible point (:func:`harden_rows`), the terminal rest rows
(:func:`can_end_at_rest`) and the retreat from an unreachable executed row
(:func:`relax_unreachable_rows`). Margins in m. The argument and its measurements:
``docs/certificate.md``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agents.algorithm import Algorithm
from agents.controller_data import ControllerConfig, Situation
from agents.dynamics import DiscreteModel
from agents.plans import braking_rollout
from agents.qp_data import Neighbours

FloatArray = npt.NDArray[np.float64]

_RETREAT_EPS = 1e-3  # m: how far inside the best reachable value a relaxed row is put
HEALTHY_ROW_CAP = 0.1  # m: the most tube margin a healthy neighbour's row asks while our
# previous plan does not keep it; see harden_rows
SILENT_ROW_CAP = 1.0  # m: the same for a faulty neighbour silent for longer than max_age
REST_TOL = 1e-6  # m/s: a plan whose last velocity is this small ends at rest
ROW_EPS = 1e-6  # m added to d_min in every collision row: a row kept to the solver's accuracy
# (about 1e-8 m here) then keeps d_min itself, not d_min minus a rounding error


def rated_neighbours(
    config: ControllerConfig, s: Situation, tube_set: frozenset[int], rate_limited: bool
) -> frozenset[int]:
    """The healthy neighbours that get the 19f tube of their plan's age: while we are
    rate-limited, every neighbour outside ``tube_set`` whose plan says it obeyed (19f) (or does
    not say: then it is assumed, the conservative choice of the two). Why a fresh plan needs a
    tube too: ``docs/certificate.md``, "Tubes for healthy neighbours"."""
    if not rate_limited or not config.use_tube:
        return frozenset()
    return frozenset(
        j
        for j, plan in s.plans.items()
        if j not in tube_set and plan is not None and plan.rate_limited is not False
    )


def rated_mask(config: ControllerConfig, s: Situation) -> npt.NDArray[np.bool_]:
    """(N,) True for the neighbours bounded by the 19f tube of their plan's age: not lost,
    with a plan that obeyed (19f) (or does not say)."""
    out = np.zeros(len(config.neighbours), dtype=bool)
    for i, j in enumerate(config.neighbours):
        plan = s.plans.get(j)
        out[i] = j not in s.lost and plan is not None and plan.rate_limited is not False
    return out


def row_caps(config: ControllerConfig, s: Situation, tube_set: frozenset[int]) -> FloatArray:
    """(N,) m: per neighbour, the most tube margin a row our previous plan does not keep asks
    (see :func:`harden_rows`). A healthy neighbour's: ``HEALTHY_ROW_CAP``. A faulty neighbour
    whose plans still arrive (age at most ``max_age``, what a working channel delivers): its
    whole 19f tube (infinite). One silent for longer: ``SILENT_ROW_CAP``, so its tube, which
    gets wider at every new step, does not drive us away before the detector declares it lost
    and its bounded box takes over."""
    c = config
    stream_age = c.max_age if c.max_age is not None else c.tail_length
    out = np.full(len(c.neighbours), HEALTHY_ROW_CAP)
    for i, j in enumerate(c.neighbours):
        if j in tube_set:
            plan = s.plans.get(j)
            streaming = plan is not None and s.k - plan.step <= stream_age
            out[i] = np.inf if streaming else SILENT_ROW_CAP
    return out


def harden_rows(
    config: ControllerConfig,
    previous: FloatArray,
    nbs: Neighbours,
    d_min: float,
    relaxable: npt.NDArray[np.bool_],
    caps: FloatArray,
) -> bool:
    """Make hard every collision row the shifted previous plan ``previous`` ((H+1, 4), the
    centre of the rate box) already satisfies, if it satisfies every executed-step row (else
    nothing changes): that plan is then a feasible point of the QP. Rows against a faulty
    neighbour's predicted tail stay soft (they depend on the tail's decision variables). Rows
    the previous plan does not keep ask at most ``caps`` (m, per neighbour) of tube margin
    (``relaxable`` neighbours only). Writes ``nbs.hard`` and ``nbs.margins``; True when the
    certificate holds. The induction: ``docs/certificate.md``, "Hardened rows"."""
    c = config
    H = c.horizon
    rows = np.einsum("nhk,nhk->nh", nbs.normals, previous[None, 1:, :2] - nbs.predicted[:, :, :2])
    rows -= nbs.margins
    rows -= d_min
    if relaxable.any():
        # a row the previous plan does not keep asks at most its cap (never less than the
        # executed step's margin): no push away from a formation the tube will admit once
        # the row comes closer, and no jump when it does (the requirement only shrinks)
        cap = np.maximum(caps[:, None], nbs.margins[:, :1])
        loose = (rows < 0.0) & relaxable[:, None]
        loose[:, 0] = False
        capped = np.minimum(nbs.margins, cap)
        rows[loose] += nbs.margins[loose] - capped[loose]
        nbs.margins[loose] = capped[loose]
    if (rows[nbs.active, 0] < 0.0).any():
        return False  # the previous plan breaks an executed row: no certificate this step
    hard = np.greater_equal(rows, 0.0, out=nbs.hard)
    hard[:, 0] = True
    for i, tail in nbs.tails.items():
        if 1 <= tail.age <= c.tail_length:
            hard[i, H - tail.age :] = False  # on the tail
    return True


def can_end_at_rest(config: ControllerConfig, x: FloatArray, previous: FloatArray | None) -> bool:
    """Whether this step's plan can be asked to end at rest (Algorithm 2's Problems 1 and 3):
    under the rate box (``previous``: the shifted previous plan, (H+1, 4)), when that plan's
    last input, which the box leaves free, can stop it (then that plan, so ended, is a feasible
    point); without the box (``previous`` None), when braking from ``x`` comes to rest within
    the horizon. See ``docs/certificate.md``, "Plans that end at rest"."""
    c = config
    if c.algorithm != Algorithm.RECONFIGURABLE:
        return False
    m = c.model
    if previous is None:
        states, _ = braking_rollout(m, x, c.horizon)
        return bool(np.abs(states[-1, 2:]).max() <= REST_TOL)
    a_vv, b_v = float(m.A[2, 2]), float(m.B[2, 0])
    return bool(np.abs(a_vv * previous[-2, 2:]).max() <= b_v * m.u_max)


def relax_unreachable_rows(
    model: DiscreteModel,
    x: FloatArray,
    u_lo: FloatArray,
    u_hi: FloatArray,
    nbs: Neighbours,
    which: list[int],
    d_min: float,
) -> bool:
    """The retreat: an executed-step collision row that no admissible input can satisfy
    (we are already inside a neighbour's tube grown by d_min, e.g. a lost neighbour's worst-case
    box) is relaxed to the best any input can do: the QP then retreats from the tube at full
    authority instead of failing and braking blindly. ``u_lo``/``u_hi`` (2,) bound the executed
    input; the velocity box narrows them further. Looks at the neighbours ``which`` (indices
    into ``nbs``) and changes their margins in place; True when a row was relaxed."""
    # per axis, in plain floats (the executed input's box is two intervals)
    a_vv, b_v, b_p = float(model.A[2, 2]), float(model.B[2, 0]), float(model.B[0, 0])
    v_max = model.v_max
    lo0 = max(float(u_lo[0]), (-v_max - a_vv * float(x[2])) / b_v)
    lo1 = max(float(u_lo[1]), (-v_max - a_vv * float(x[3])) / b_v)
    hi0 = min(float(u_hi[0]), (v_max - a_vv * float(x[2])) / b_v)
    hi1 = min(float(u_hi[1]), (v_max - a_vv * float(x[3])) / b_v)
    if lo0 > hi0 or lo1 > hi1:
        return False  # nothing admissible: the QP fails and the vehicle brakes
    free = (model.A @ x)[:2]  # position at k+1 with zero input
    relaxed = False
    H = nbs.margins.shape[1]
    for i in which:
        tail = nbs.tails.get(i)
        if not nbs.active[i] or (tail is not None and tail.age >= H):
            continue  # (a tail that starts at the executed step has its own row there)
        n = nbs.normals[i, 0]
        n0, n1 = float(n[0]), float(n[1])
        n_free = float(n @ free)
        best = n_free + b_p * (
            (n0 * hi0 if n0 > 0 else n0 * lo0) + (n1 * hi1 if n1 > 0 else n1 * lo1)
        )
        worst = n_free + b_p * (
            (n0 * lo0 if n0 > 0 else n0 * hi0) + (n1 * lo1 if n1 > 0 else n1 * hi1)
        )
        n_pred = float(n @ nbs.predicted[i, 0, :2])
        rhs = d_min + float(nbs.margins[i, 0]) + n_pred
        if rhs > best - _RETREAT_EPS:
            nbs.margins[i, 0] = worst - _RETREAT_EPS - d_min - n_pred
            relaxed = True
    return relaxed
