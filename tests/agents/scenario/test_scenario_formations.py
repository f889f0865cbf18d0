"""Relative formations (agents/scenario/parse_formations.py): a ``[[formations]]`` entry given as
``from = k`` with ``rotate``, ``scale``, ``translate`` and ``permute`` resolves at load time to
the slots of formation k transformed about its centroid, checked like written slots, and
written back as those slots."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.scenario import ScenarioError, load_scenario, parse_scenario
from agents.scenario.limits import SPACING_TOL
from agents.scenario.parse_formations import RESOLUTION, resolve
from orchestrator.scenario_toml import write_scenario

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"
SQUARE = {"1": [0.0, 0.0], "2": [12.0, 0.0], "3": [12.0, 12.0], "4": [0.0, 12.0]}
"""The 12 m square of square_shrink_rotate.toml (links 1-2, 2-3, 3-4, 4-1, 1-3; d_min 4 m)."""


def square(*later: dict[str, Any]) -> dict[str, Any]:
    """square_shrink_rotate.toml with ``later`` after its first formation (at 1, 2, ... s)."""
    data = tomllib.loads((SCENARIOS / "square_shrink_rotate.toml").read_text(encoding="utf-8"))
    data["formations"] = [
        {"at": 0.0, "slots": SQUARE},
        *({"at": float(k + 1), **entry} for k, entry in enumerate(later)),
    ]
    return data


def slots_of(data: dict[str, Any], index: int) -> dict[int, tuple[float, float]]:
    return parse_scenario(data).formations[index].as_dict()


def errors_of(data: dict[str, Any]) -> list[tuple[str, str]]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "x.toml")
    return list(info.value.errors)


def test_scale_about_the_centroid_is_exact() -> None:
    assert slots_of(square({"from": 0, "scale": 0.375}), 1) == {
        1: (3.75, 3.75),
        2: (8.25, 3.75),
        3: (8.25, 8.25),
        4: (3.75, 8.25),
    }


def test_rotate_counter_clockwise_about_the_centroid_in_degrees() -> None:
    # (0, 0) is (-6, -6) from the centroid (6, 6): turned by 90 degrees it is (6, -6)
    assert slots_of(square({"from": 0, "rotate": 90}), 1) == {
        1: (12.0, 0.0),
        2: (12.0, 12.0),
        3: (0.0, 12.0),
        4: (0.0, 0.0),
    }
    turned = slots_of(square({"from": 0, "rotate": 45}), 1)
    half = 6.0 * math.sqrt(2.0)
    assert turned[1] == pytest.approx((6.0, 6.0 - half), abs=10**-RESOLUTION)


def test_translate_and_permute() -> None:
    out = slots_of(square({"from": 0, "translate": [1, -2], "permute": {"1": 3, "3": 1}}), 1)
    assert out == {1: (13.0, 10.0), 2: (13.0, -2.0), 3: (1.0, -2.0), 4: (1.0, 10.0)}


def test_a_relative_formation_may_start_from_another_relative_one() -> None:
    data = square({"from": 0, "scale": 0.5}, {"from": 1, "rotate": 90})
    assert slots_of(data, 2) == {1: (9.0, 3.0), 2: (9.0, 9.0), 3: (3.0, 9.0), 4: (3.0, 3.0)}


def test_the_defaults_change_nothing() -> None:
    assert slots_of(square({"from": 0}), 1) == slots_of(square(), 0)


def test_round_trips_as_resolved_slots(tmp_path: Path) -> None:
    data = square({"from": 0, "scale": 0.6, "rotate": 30, "permute": {"2": 4, "4": 2}})
    sc = parse_scenario(data)
    written = sc.to_dict()["formations"][1]
    assert set(written) == {"at", "slots"}
    assert parse_scenario(sc.to_dict()) == sc
    assert load_scenario(write_scenario(sc, tmp_path / "s.toml")) == sc


def test_the_spacing_check_applies_to_the_resolved_slots() -> None:
    assert errors_of(square({"from": 0, "scale": 0.25})) == [
        (
            "formations[1]",
            "vehicles 1 and 2 are linked but their slots (from formations[0]) are 3.00 m apart,"
            " below safety.d_min = 4.00 m",
        )
    ]


@pytest.mark.parametrize(
    ("entry", "path", "reason"),
    [
        ({"from": 1}, "formations[1].from", "must be the index of an earlier formation, 0 to 0"),
        ({"from": -1}, "formations[1].from", "must be >= 0 (got -1)"),
        ({"from": 0.0}, "formations[1].from", "must be an integer (got float 0.0)"),
        ({"from": 0, "scale": 0}, "formations[1].scale", "must be in (0, 1000] (got 0)"),
        ({"from": 0, "rotate": "90"}, "formations[1].rotate", "must be a number"),
        ({"from": 0, "translate": [1]}, "formations[1].translate", "must be a pair of numbers"),
        ({"from": 0, "permute": {"1": 2}}, "formations[1].permute", "not a permutation"),
        ({"from": 0, "permute": {"1": 9, "9": 1}}, "formations[1].permute.1", "vehicle 9 is"),
        ({"from": 0, "permute": {"x": 1}}, "formations[1].permute.x", "slot keys must be"),
        ({"from": 0, "permute": [1, 2]}, "formations[1].permute", "must be a table"),
        ({"rotate": 90}, "formations[1].rotate", "only allowed with from"),
        ({"slots": SQUARE, "from": 0}, "formations[1]", "give slots or from, not both"),
        ({}, "formations[1].slots", "missing required key (or from)"),
        ({"from": 0, "scaal": 2}, "formations[1].scaal", "did you mean 'scale'?"),
        ({"from": 0, "translate": [1e6, 0]}, "formations[1]", "beyond the coordinate limit"),
    ],
)
def test_rejections(entry: dict[str, Any], path: str, reason: str) -> None:
    found = errors_of(square(entry))
    assert path in [p for p, _ in found], found
    assert reason in dict(found)[path], found


def test_the_first_formation_cannot_be_relative() -> None:
    data = square()
    data["formations"][0] = {"at": 0.0, "from": 0}
    assert errors_of(data) == [
        ("formations[0].from", "the first formation cannot be relative: give its slots")
    ]


def test_a_formation_from_an_invalid_one_adds_no_error() -> None:
    data = square({"from": 0})
    data["formations"][0]["slots"] = {**SQUARE, "2": "east"}
    assert [p for p, _ in errors_of(data)] == ["formations[0].slots.2"]


# ---- the transform, property-tested -------------------------------------------------------------

COORD = st.floats(-50, 50, allow_nan=False)
SLOTS = st.lists(st.tuples(COORD, COORD), min_size=3, max_size=6).map(
    lambda points: dict(enumerate(points, start=1))
)


@settings(max_examples=200, deadline=None)
@given(
    SLOTS,
    st.floats(-360, 360),
    st.floats(0.01, 10),
    st.tuples(COORD, COORD),
    st.randoms(use_true_random=False),
)
def test_resolve_keeps_the_shape(
    slots: dict[int, tuple[float, float]],
    rotate: float,
    scale: float,
    translate: tuple[float, float],
    rng: Any,
) -> None:
    """Distances scale by ``scale``, the centroid moves by ``translate``, each vehicle takes its
    permuted slot, and the same transform without the permutation is the same slots permuted."""
    ids = list(slots)
    targets = ids[:]
    rng.shuffle(targets)
    permute = dict(zip(ids, targets, strict=True))
    out = resolve(slots, rotate, scale, translate, permute)
    plain = resolve(slots, rotate, scale, translate, {})
    tol = 10 ** -(RESOLUTION - 1) * (1 + scale)
    for vid in ids:
        assert out[vid] == plain[permute[vid]]
    for a in ids:
        for b in ids:
            expected = math.dist(slots[a], slots[b]) * scale
            assert math.dist(plain[a], plain[b]) == pytest.approx(expected, abs=tol)
    n = len(ids)
    for axis in (0, 1):
        before = sum(p[axis] for p in slots.values()) / n
        after = sum(p[axis] for p in plain.values()) / n
        assert after == pytest.approx(before + translate[axis], abs=tol)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.05, 2.0), st.floats(-180, 180))
def test_accepted_iff_the_resolved_linked_slots_keep_d_min(scale: float, rotate: float) -> None:
    data = square({"from": 0, "scale": scale, "rotate": rotate})
    closest = 12.0 * scale  # the square's sides; the diagonal 1-3 is longer
    if abs(closest - 4.0) < 1e-6:
        return  # the tolerance band is tested with written slots
    if closest >= 4.0 - SPACING_TOL:
        assert parse_scenario(data).formations[1].at == 1.0
    else:
        assert [p for p, _ in errors_of(data)] == ["formations[1]"]
