"""Tests for the graphs and shapes of the scenario families (orchestrator/family_geometry.py)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchestrator.family_geometry import (
    closest_linked,
    complete_edges,
    grid_edges,
    grid_slots,
    keep_margin,
    min_degree,
    polygon_slots,
    ring_chord_candidates,
    ring_edges,
    transform,
)


@pytest.mark.parametrize("n", range(3, 13))
def test_rings_and_complete_graphs_have_degree_two_or_more(n: int) -> None:
    assert min_degree(n, ring_edges(n)) == 2
    assert min_degree(n, complete_edges(n)) == n - 1
    assert len(ring_edges(n)) == n
    assert len(ring_chord_candidates(n)) == n * (n - 1) // 2 - n
    assert not set(ring_chord_candidates(n)) & set(ring_edges(n))


@pytest.mark.parametrize("cols", range(2, 7))
def test_grids_have_corners_of_degree_two(cols: int) -> None:
    edges = grid_edges(cols)
    assert min_degree(2 * cols, edges) == 2
    assert len(edges) == 3 * cols - 2
    slots = grid_slots(cols, 7.0)
    assert all(math.isclose(math.dist(slots[i], slots[j]), 7.0) for i, j in edges)


@pytest.mark.parametrize("n", range(3, 9))
def test_polygon_sides_are_the_spacing(n: int) -> None:
    slots = polygon_slots(n, 6.5)
    assert all(math.isclose(math.dist(slots[i], slots[j]), 6.5) for i, j in ring_edges(n))
    assert math.isclose(closest_linked(slots, complete_edges(n)), 6.5)


def test_transform_swaps_then_scales_and_rotates_about_the_centroid() -> None:
    slots = {1: (0.0, 0.0), 2: (2.0, 0.0), 3: (1.0, 3.0)}
    turned = transform(slots, scale=2.0, rotation_deg=90.0, swap=(1, 2))
    # vehicle 1 takes vehicle 2's slot (1, -1 from the centroid (1, 1)), x2, a quarter turn
    assert turned[1] == pytest.approx((1.0 + 2.0, 1.0 + 2.0))
    assert turned[2] == pytest.approx((1.0 + 2.0, 1.0 - 2.0))
    assert turned[3] == pytest.approx((1.0 - 4.0, 1.0 + 0.0))


@settings(max_examples=100, deadline=None)
@given(
    scale=st.floats(0.05, 3.0),
    rotation=st.floats(-180.0, 180.0),
    floor=st.floats(1.0, 20.0),
    n=st.integers(3, 8),
)
def test_keep_margin_lifts_the_closest_linked_pair_to_the_floor(
    scale: float, rotation: float, floor: float, n: int
) -> None:
    edges = ring_edges(n)
    slots = transform(polygon_slots(n, 6.0), scale, rotation)
    kept, stretch = keep_margin(slots, edges, floor)
    assert closest_linked(kept, edges) >= floor
    if closest_linked(slots, edges) >= floor:
        assert stretch == 1.0 and kept == slots
    else:
        assert closest_linked(kept, edges) == pytest.approx(floor, rel=1e-9)
