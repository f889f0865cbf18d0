"""The controller's side of the agreed separating planes (an Algorithm 2 option): one step of
the protocol per neighbour and the QP's plane rows (:class:`agents.qp_data.PlaneRows`).

A plane is added only when our next QP's feasible point (the shifted previous plan) keeps its
rows, so the plane rows never make that QP infeasible; healthy neighbours' tube rows are
switched off (the planes replace them). The protocol: :mod:`agents.planes`; the argument:
``docs/certificate.md``, "Agreed separating planes (option)".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.controller_data import ControllerConfig, Situation
from agents.planes import PlaneBook, plane_rows, positions_at
from agents.qp_data import Neighbours, PlaneRows

FloatArray = npt.NDArray[np.float64]

FREE_MARGIN = -1e4  # m: the tube margin that makes a row ask nothing (a healthy neighbour's
# row when the planes replace it)


@dataclass
class PlaneTerms:
    """One controller's planes: the book, the step's protocol and the QP's rows."""

    config: ControllerConfig
    eps: float  # m added to d_min / 2 in every plane row
    book: PlaneBook = field(init=False)

    def __post_init__(self) -> None:
        assert self.config.planes is not None
        self.book = PlaneBook(self.config.planes, self.config.horizon)

    def begin_step(self, s: Situation, previous: FloatArray | None) -> None:
        """The protocol of step ``s.k`` (see :func:`step_planes`)."""
        step_planes(self.book, self.config, s, previous, self.eps)

    def rows(self, s: Situation, tube_set: frozenset[int], nbs: Neighbours) -> PlaneRows:
        """This step's plane rows; the healthy neighbours' rows in ``nbs`` are switched off."""
        free_healthy_rows(self.config, s, tube_set, nbs)
        return plane_data(self.book, self.config, s.k, self.eps)


def step_planes(
    book: PlaneBook,
    config: ControllerConfig,
    s: Situation,
    previous: FloatArray | None,
    eps: float,
) -> None:
    """Step ``s.k`` of the protocol with every neighbour: drop what its latest ack allows, add
    the plane of its plan held if ``previous`` ((H+1, 4), our next QP's feasible point; None:
    there is none, nothing is added) keeps the plane's rows with ``d_min / 2 + eps``."""
    H, k = config.horizon, s.k
    for j in config.neighbours:
        plan = s.plans.get(j)
        acked = plan.acks if plan is not None else None
        if plan is None or previous is None:
            book.update(j, acked, None, _never)
            continue
        t = plan.step

        def keeps(own: FloatArray, theirs: FloatArray, t: int = t, j: int = j) -> bool:
            assert previous is not None
            rows = plane_rows(
                positions_at(own, t, k, H), positions_at(theirs, t, k, H), config.d_min, eps
            )
            if rows is None or _repeats(book, j, k, H, rows, config.d_min, eps):
                return False
            normals, bounds = rows
            return bool((np.einsum("hk,hk->h", normals, previous[1:, :2]) >= bounds).all())

        book.update(j, acked, (t, plan.states), keeps)


def plane_data(book: PlaneBook, config: ControllerConfig, k: int, eps: float) -> PlaneRows:
    """The QP's plane rows at step ``k``: every plane held with every neighbour, hard at every
    step ``k+1..k+H`` (a slot left over is inactive)."""
    H, n, S = config.horizon, len(config.neighbours), book.slots
    normals = np.zeros((n, S, H, 2))
    bounds = np.zeros((n, S, H))
    active = np.zeros((n, S), dtype=bool)
    for i, j in enumerate(config.neighbours):
        for slot, (t, (own, theirs)) in enumerate(sorted(book.sets[j].items())):
            rows = plane_rows(
                positions_at(own, t, k, H), positions_at(theirs, t, k, H), config.d_min, eps
            )
            if rows is None:
                continue  # (never for a plane added: its two plans were apart)
            normals[i, slot], bounds[i, slot] = rows
            active[i, slot] = True
    return PlaneRows(normals, bounds, active)


def free_healthy_rows(
    config: ControllerConfig, s: Situation, tube_set: frozenset[int], nbs: Neighbours
) -> None:
    """The planes replace the rows of the healthy neighbours (outside ``tube_set``, not lost):
    their rows ask nothing (in place, ``nbs.margins``)."""
    for i, j in enumerate(config.neighbours):
        if j not in tube_set and j not in s.lost:
            nbs.margins[i] = FREE_MARGIN


def _never(own: FloatArray, theirs: FloatArray) -> bool:
    return False


REPEAT_TOL = 1e-3  # m (bounds) and unit-vector components (normals): a plane whose rows are a
# held plane's to this tolerance is not added; not adding is always allowed by the protocol


def _repeats(
    book: PlaneBook,
    j: int,
    k: int,
    H: int,
    rows: tuple[FloatArray, FloatArray],
    d_min: float,
    eps: float,
) -> bool:
    """True when the rows ``rows`` of a new plane with ``j`` are, at step ``k``, those of a
    plane already held with it: a stopped or steady pair makes the same plane every step,
    and near-identical rows only slow the solver down (its iteration limit)."""
    normals, bounds = rows
    for t, (own, theirs) in book.sets[j].items():
        held = plane_rows(positions_at(own, t, k, H), positions_at(theirs, t, k, H), d_min, eps)
        if held is None:
            continue
        if (
            np.abs(held[0] - normals).max() <= REPEAT_TOL
            and np.abs(held[1] - bounds).max() <= REPEAT_TOL
        ):
            return True
    return False
