"""Graphs and formation shapes of the scenario families: pure geometry, no randomness.

Vehicle ids are ``1..n``. Slots are ``{id: (x, y)}`` offsets (m) from the fleet reference point.
Every graph here gives each vehicle at least two neighbours: a ring (plus chords), the complete
graph, or a ``2 x (n / 2)`` grid (its corners have exactly two).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

__all__ = [
    "Edge",
    "Slots",
    "closest_linked",
    "complete_edges",
    "grid_edges",
    "grid_slots",
    "keep_margin",
    "min_degree",
    "polygon_slots",
    "ring_chord_candidates",
    "ring_edges",
    "transform",
]

Edge = tuple[int, int]  # (i, j) with i < j
Slots = dict[int, tuple[float, float]]

STRETCH_GUARD = 1e-12
"""Relative excess of a margin stretch, so that rounding never leaves a pair below the margin."""


def ring_edges(n: int) -> list[Edge]:
    """The ring ``1-2-...-n-1`` (``n >= 3``)."""
    return sorted((min(k, k % n + 1), max(k, k % n + 1)) for k in range(1, n + 1))


def ring_chord_candidates(n: int) -> list[Edge]:
    """Pairs that are not ring neighbours, sorted (chords a ring may get)."""
    ring = set(ring_edges(n))
    return [(i, j) for i in range(1, n + 1) for j in range(i + 1, n + 1) if (i, j) not in ring]


def complete_edges(n: int) -> list[Edge]:
    return [(i, j) for i in range(1, n + 1) for j in range(i + 1, n + 1)]


def grid_edges(cols: int) -> list[Edge]:
    """Edges of a 2 x ``cols`` grid, ids row by row (row 0: ``1..cols``)."""
    edges = [(c + 1, c + 2) for c in range(cols - 1)]
    edges += [(cols + c + 1, cols + c + 2) for c in range(cols - 1)]
    edges += [(c + 1, cols + c + 1) for c in range(cols)]
    return sorted(edges)


def min_degree(n: int, edges: Iterable[Edge]) -> int:
    degree = dict.fromkeys(range(1, n + 1), 0)
    for i, j in edges:
        degree[i] += 1
        degree[j] += 1
    return min(degree.values())


def polygon_slots(n: int, side: float) -> Slots:
    """A regular ``n``-gon with sides ``side`` (m), centred on 0, ids counter-clockwise."""
    radius = side / (2.0 * math.sin(math.pi / n))
    return {
        k + 1: (radius * math.cos(2.0 * math.pi * k / n), radius * math.sin(2.0 * math.pi * k / n))
        for k in range(n)
    }


def grid_slots(cols: int, spacing: float) -> Slots:
    """A 2 x ``cols`` grid with ``spacing`` (m) between neighbours, centred on 0."""
    x0, y0 = (cols - 1) * spacing / 2.0, spacing / 2.0
    return {
        r * cols + c + 1: (c * spacing - x0, r * spacing - y0)
        for r in range(2)
        for c in range(cols)
    }


def _centroid(slots: Mapping[int, tuple[float, float]]) -> tuple[float, float]:
    return (
        sum(p[0] for p in slots.values()) / len(slots),
        sum(p[1] for p in slots.values()) / len(slots),
    )


def transform(
    slots: Mapping[int, tuple[float, float]],
    scale: float = 1.0,
    rotation_deg: float = 0.0,
    swap: Edge | None = None,
) -> Slots:
    """``slots`` with the slots of ``swap``'s two vehicles exchanged, then scaled by ``scale``
    and rotated by ``rotation_deg`` (counter-clockwise) about their centroid."""
    moved = dict(slots)
    if swap is not None:
        a, b = swap
        moved[a], moved[b] = slots[b], slots[a]
    cx, cy = _centroid(moved)
    angle = math.radians(rotation_deg)
    cos, sin = math.cos(angle), math.sin(angle)
    out: Slots = {}
    for vid, (x, y) in sorted(moved.items()):
        dx, dy = (x - cx) * scale, (y - cy) * scale
        out[vid] = (cx + cos * dx - sin * dy, cy + sin * dx + cos * dy)
    return out


def closest_linked(slots: Mapping[int, tuple[float, float]], edges: Iterable[Edge]) -> float:
    """The smallest distance (m) between the slots of a linked pair."""
    return min(math.dist(slots[i], slots[j]) for i, j in edges)


def keep_margin(
    slots: Mapping[int, tuple[float, float]], edges: list[Edge], floor: float
) -> tuple[Slots, float]:
    """``slots`` stretched about their centroid so that the closest linked pair is ``floor`` (m)
    apart when it was closer (a hair more, :data:`STRETCH_GUARD`), and the stretch factor
    (1.0: unchanged)."""
    closest = closest_linked(slots, edges)
    if closest >= floor:
        return dict(slots), 1.0
    factor = floor / closest * (1.0 + STRETCH_GUARD)
    return transform(slots, scale=factor), factor
