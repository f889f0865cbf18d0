"""Controller inputs for the tests: a step's situation and a neighbour hovering in place."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from agents.controller import HeldPlan, Situation
from agents.mission import Mission


def situation(
    m: Mission,
    k: int,
    plans: Mapping[int, HeldPlan | None],
    faulty: frozenset[int] = frozenset(),
    lost: frozenset[int] = frozenset(),
) -> Situation:
    """Vehicle ``m.vid``'s situation at step ``k``: its targets, offsets and the neighbours'
    targets from the mission, the given plans and detector sets, no own fault."""
    H, L = m.controller.horizon, m.controller.tail_length
    return Situation(
        k=k,
        plans=plans,
        faulty=faulty,
        lost=lost,
        own_fault=False,
        target=m.targets(m.vid, k, H),
        offsets=m.offsets(k),
        neighbour_targets={j: m.targets(j, k, H + L) for j in m.neighbours},
    )


def hover_plan(m: Mission, position: tuple[float, float], step: int) -> HeldPlan:
    """A plan stamped ``step`` that stays at ``position`` (m) at rest over the horizon."""
    states = np.tile([position[0], position[1], 0.0, 0.0], (m.controller.horizon + 1, 1))
    return HeldPlan(step, states)
