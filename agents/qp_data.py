"""The data the controller's QP reads and returns (:mod:`agents.qp` builds and solves it): the
cost weights, the structure that fixes its sparsity, one step's per-neighbour values, the result,
and the solver faults tests inject. Units: SI (m, m/s, m/s^2, s)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from agents.dynamics import NX

FloatArray = npt.NDArray[np.float64]


class FaultKind(StrEnum):
    """What an injected solver fault does to one solve."""

    STATUS = "status"  # PIQP solves, but the status is forced to primal infeasible
    MAX_ITER = "max_iter"  # a real PIQP run stopped by an iteration limit of 1
    NAN = "nan"  # the solution vector comes back with NaN in it
    OVERRUN = "overrun"  # the solve takes ``delay_s`` longer (an injected clock, no sleep)


@dataclass(frozen=True, slots=True)
class SolverFault:
    """An injectable solver fault: every solve at a step in ``steps`` suffers ``kind``."""

    kind: FaultKind
    steps: frozenset[int]
    delay_s: float = 0.25  # s, for OVERRUN: how much later the clock reads after the solve

    @classmethod
    def at(cls, kind: FaultKind | str, steps: Iterable[int], delay_s: float = 0.25) -> SolverFault:
        return cls(FaultKind(kind), frozenset(int(k) for k in steps), float(delay_s))

    @classmethod
    def consecutive(
        cls, kind: FaultKind | str, first: int, count: int, delay_s: float = 0.25
    ) -> SolverFault:
        """``count`` consecutive faulty steps from step ``first``."""
        return cls.at(kind, range(first, first + count), delay_s)

    def kind_at(self, k: int) -> FaultKind | None:
        return self.kind if k in self.steps else None


@dataclass(frozen=True, slots=True)
class QpWeights:
    """Cost matrices (consistent SI units: errors in m and m/s, inputs in m/s^2)."""

    Q: FloatArray  # (4,4) state tracking, diagonal
    R: FloatArray  # (2,2) input, diagonal, positive
    P: FloatArray  # (4,4) terminal, from the Riccati equation
    S: FloatArray  # (4,4) formation, diagonal
    slack_linear: float
    slack_quadratic: float


@dataclass(frozen=True, slots=True)
class QpStructure:
    """What fixes the sparsity pattern: horizon, neighbour count, which neighbours have tails."""

    horizon: int
    n_neighbours: int
    tails: tuple[int, ...] = ()  # indices into the neighbour list that have tail variables
    tail_length: int = 0  # L, steps
    terminal_rest: bool = False  # two equality rows: the plan's last velocity is zero
    plane_slots: int = 0  # hard plane rows per neighbour and step (agents.planes; 0: none)


@dataclass(slots=True)
class NeighbourTerm:
    """Per-step data of one neighbour, all over our steps ``tau = 1..H``: the record one
    neighbour is described with (:meth:`Neighbours.of` stacks them; indexing a
    :class:`Neighbours` gives one back, its arrays views of the stack)."""

    predicted: FloatArray  # (H, 4) the neighbour's states from its aligned plan (extrapolated)
    offset: FloatArray  # (4,) desired x_me - x_neighbour (position offset, zero velocity)
    normals: FloatArray  # (H, 2) unit vectors from the neighbour to us (linearization)
    margins: FloatArray  # (H,) m added to d_min (tube support); zero without a tube
    active: bool = True  # False: no plan held, the neighbour contributes nothing
    tail_age: int = 0  # for tail neighbours: plan age a; 1..L uses the tail, otherwise not
    tail_start: FloatArray | None = None  # (4,) last state of the stale plan
    tail_target: FloatArray | None = None  # (L, 4) the neighbour's target states on the tail
    hard: npt.NDArray[np.bool_] | None = None  # (H,) rows without slack (tau = 1 always is)


@dataclass(frozen=True, slots=True)
class Tail:
    """A faulty neighbour's predicted tail beyond the end of its stale plan (Problem 3)."""

    age: int  # plan age a (steps); 1..L uses the tail, otherwise it is unused
    start: FloatArray  # (4,) the stale plan's last state (m, m/s)
    target: FloatArray  # (L, 4) the neighbour's target states on the tail


@dataclass(slots=True)
class Neighbours:
    """Per-step data of all ``N`` neighbours, stacked (neighbour index first), over our steps
    ``tau = 1..H``: what one step of the QP reads, in arrays it writes with a few whole-stack
    operations (per-neighbour loops cost more than the solve at H = 20)."""

    predicted: FloatArray  # (N, H, 4) states from each aligned plan (m, m/s)
    offsets: FloatArray  # (N, 4) desired x_me - x_neighbour
    normals: FloatArray  # (N, H, 2) unit vectors from each neighbour to us
    margins: FloatArray  # (N, H) m added to d_min (tube support); zero without a tube
    active: npt.NDArray[np.bool_]  # (N,) False: no plan held, contributes nothing
    hard: npt.NDArray[np.bool_]  # (N, H) rows without slack (tau = 1 always is)
    tails: dict[int, Tail] = field(default_factory=dict)  # neighbour index -> its tail

    @classmethod
    def of(cls, terms: Sequence[NeighbourTerm], horizon: int) -> Neighbours:
        """Stack per-neighbour records (``horizon`` fixes the shapes when there are none)."""
        n, H = len(terms), horizon
        hard = np.zeros((n, H), dtype=bool)
        tails = {}
        for i, t in enumerate(terms):
            if t.hard is not None:
                hard[i] = t.hard
            if t.tail_start is not None and t.tail_target is not None:
                tails[i] = Tail(t.tail_age, t.tail_start, t.tail_target)
        return cls(
            predicted=np.array([t.predicted for t in terms]).reshape(n, H, NX),
            offsets=np.array([t.offset for t in terms]).reshape(n, NX),
            normals=np.array([t.normals for t in terms]).reshape(n, H, 2),
            margins=np.array([t.margins for t in terms]).reshape(n, H),
            active=np.array([t.active for t in terms], dtype=bool).reshape(n),
            hard=hard,
            tails=tails,
        )

    def __len__(self) -> int:
        return int(self.active.shape[0])

    def __getitem__(self, i: int) -> NeighbourTerm:
        """Neighbour ``i`` as a record; its arrays are views of the stack."""
        if not 0 <= i < len(self):
            raise IndexError(i)
        tail = self.tails.get(i)
        return NeighbourTerm(
            self.predicted[i],
            self.offsets[i],
            self.normals[i],
            self.margins[i],
            bool(self.active[i]),
            tail.age if tail is not None else 0,
            tail.start if tail is not None else None,
            tail.target if tail is not None else None,
            self.hard[i],
        )

    def __iter__(self) -> Iterator[NeighbourTerm]:
        return (self[i] for i in range(len(self)))


@dataclass(frozen=True, slots=True)
class PlaneRows:
    """The agreed separating planes' rows ``n . p_tau >= bound``, hard, per neighbour, slot and
    our step ``tau = 1..H`` (:mod:`agents.planes`); an inactive slot asks nothing."""

    normals: FloatArray  # (N, S, H, 2) unit vectors
    bounds: FloatArray  # (N, S, H) m
    active: npt.NDArray[np.bool_]  # (N, S)


@dataclass(slots=True)
class QpData:
    x0: FloatArray  # (4,) measured own state
    target: FloatArray  # (H, 4) own target states at tau = 1..H
    u_lower: FloatArray  # (H, 2)
    u_upper: FloatArray  # (H, 2)
    neighbours: Neighbours
    d_min: float
    planes: PlaneRows | None = None  # for a structure with plane slots (None: all inactive)


@dataclass(frozen=True, slots=True)
class QpResult:
    """What a solve returned; ``ok`` only when it may be applied."""

    ok: bool
    status: str
    inputs: FloatArray  # (H, 2)
    states: FloatArray  # (H+1, 4), states[0] = x0
    objective: float
    iterations: int
    solve_time: float  # s, PIQP's own solve time
    max_slack: float  # m
