"""Fuzzing the scenario loader from the shipped scenarios: replace any value with one of any type
(huge, tiny, negative, nan and inf floats, huge integers, strings, lists, tables), delete keys,
add unknown ones. Whatever comes out, the loader returns a Scenario or raises ScenarioError with
one line per error, never any other exception; a mutated scenario that loads flies a few steps.

``FLEET_FUZZ_EXAMPLES`` sets the number of examples (default 300, e.g. 10000 for a long run).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import random
import re
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from agents.scenario import Scenario, ScenarioError, load_scenario, parse_scenario
from agents.scenario.loader import MAX_ERRORS_SHOWN
from orchestrator.sim import run_sim

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"
SHIPPED: dict[str, dict[str, Any]] = {
    p.name: tomllib.loads(p.read_text(encoding="utf-8")) for p in sorted(SCENARIOS.glob("*.toml"))
}
EXAMPLES = int(os.environ.get("FLEET_FUZZ_EXAMPLES", "300"))
FLOWN_STEPS = 3  # steps a loaded mutant flies


def _keys(node: Any) -> Iterator[str]:
    if isinstance(node, dict):
        for key, value in node.items():
            yield key
            yield from _keys(value)
    elif isinstance(node, list):
        for value in node:
            yield from _keys(value)


KNOWN_KEYS = sorted({key for data in SHIPPED.values() for key in _keys(data)})
"""Every key of the shipped files: added where it does not belong, it must be an unknown key."""

FLOATS = st.one_of(
    st.floats(),  # nan, inf, subnormals, +-1.8e308
    st.sampled_from([0.0, -0.0, 5e-324, 1e-300, 1e-9, 1e9, 1e300, 1e308, -1e308]),
    st.sampled_from([math.nan, math.inf, -math.inf]),
)
INTS = st.one_of(
    st.integers(),
    st.integers(-(2**70), 2**70),
    st.sampled_from([0, 1, -1, 2, 3, 2**31, 2**53 + 1, 2**63, 99999999999999999, 10**400]),
)
STRINGS = st.one_of(
    st.text(max_size=12),
    st.sampled_from(["", " ", "/", "..", "a/b", "\x00", "/some/absolute/path", "any", "1"]),
    st.sampled_from(["fast", "slow", "fail", "restore", "degrade", "kill", "stop", "naive"]),
)
SCALARS = st.one_of(FLOATS, INTS, STRINGS, st.booleans())
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.one_of(st.text(max_size=6), st.sampled_from(KNOWN_KEYS)), inner),
    ),
    max_leaves=6,
)
FACTORS = st.sampled_from([-1.0, 0.0, 1e-300, 1e-9, 0.5, 0.99, 1.01, 2.0, 10.0, 1e3, 1e9, 1e300])


def _positions(node: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """The key path of every value below ``node``."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        yield (*prefix, key)
        if isinstance(value, dict | list):
            yield from _positions(value, (*prefix, key))


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _at(data: Any, path: tuple[Any, ...]) -> Any:
    for key in path:
        data = data[key]
    return data


def _scaled_int(old: int, factor: float) -> int:
    scaled = float(old) * factor if abs(old) < 2**1000 else math.inf
    return round(scaled) if math.isfinite(scaled) else 10**400


@st.composite
def _near(draw: st.DrawFn, old: Any) -> Any:
    """A value of the same kind as ``old``: a number scaled, a pair with one number changed."""
    if isinstance(old, bool):
        return not old
    if isinstance(old, int):
        return draw(st.one_of(INTS, FACTORS.map(lambda f: _scaled_int(old, f))))
    if isinstance(old, float):
        return draw(st.one_of(FLOATS, FACTORS.map(lambda f: old * f)))
    if isinstance(old, list) and old and all(isinstance(x, int | float) for x in old):
        new = list(old)
        index = draw(st.integers(0, len(new) - 1))
        new[index] = draw(_near(new[index]))
        return new
    return draw(VALUES)


MUTATIONS = ("near", "near", "any", "delete", "add")


@st.composite
def mutants(
    draw: st.DrawFn, kinds: tuple[str, ...] = MUTATIONS, most: int = 3, numbers: bool = False
) -> tuple[str, Any]:
    """A shipped scenario with 1 to ``most`` mutations of ``kinds``: a value replaced by a near
    one (``near``) or anything (``any``), a key or entry deleted (``delete``), a key added, a
    known or a random one (``add``). With ``numbers`` only numbers are mutated."""
    name = draw(st.sampled_from(sorted(SHIPPED)))
    data: Any = copy.deepcopy(SHIPPED[name])
    pick = random.Random(draw(st.integers(0, 2**32)))  # positions uniformly, not the first ones
    for _ in range(draw(st.integers(1, most))):
        positions = list(_positions(data)) if isinstance(data, dict | list) else []
        if numbers:
            positions = [p for p in positions if _is_number(_at(data, p))]
        kind = draw(st.sampled_from(kinds))
        if not positions:
            data = draw(VALUES)
            continue
        if kind == "add":
            tables = [p for p in [(), *positions] if isinstance(_at(data, p), dict)]
            if tables:
                key = draw(st.one_of(st.sampled_from(KNOWN_KEYS), st.text(max_size=8)))
                _at(data, pick.choice(tables))[key] = draw(VALUES)
            continue
        path = pick.choice(positions)
        parent = _at(data, path[:-1])
        if kind == "delete":
            del parent[path[-1]]
        else:
            old = parent[path[-1]]
            parent[path[-1]] = draw(_near(old)) if kind == "near" else draw(VALUES)
    return name, data


_TOP_KEY = re.compile(r"[.\[].*")
"""What follows the top-level key of a dotted path."""

TOP_KEYS = {"<root>", "<toml>", *(key for data in SHIPPED.values() for key in data)}


def _check_message(exc: ScenarioError, source: str) -> None:
    """One error on one line (``source: path: reason``); several as a count and one line per
    error (up to MAX_ERRORS_SHOWN); no path or reason spans lines."""
    lines = str(exc).splitlines()
    for path, reason in exc.errors:
        assert "\n" not in path + reason, (path, reason)
    assert (exc.path, exc.reason) == exc.errors[0]
    if len(exc.errors) == 1:
        assert lines == [f"{source}: {exc.path}: {exc.reason}"]
        return
    assert lines[0] == f"{len(exc.errors)} errors in {source}:"
    listed = exc.errors[:MAX_ERRORS_SHOWN]
    assert lines[1 : 1 + len(listed)] == [f"  {path}: {reason}" for path, reason in listed]
    assert len(lines) == 1 + len(listed) + (len(exc.errors) > MAX_ERRORS_SHOWN)


def _load(name: str, data: Any) -> Scenario | None:
    """The mutant parsed, or None for a ScenarioError (any other exception fails the test)."""
    try:
        scenario = parse_scenario(data, name)
    except ScenarioError as exc:
        _check_message(exc, name)
        top = _TOP_KEY.sub("", exc.path)
        event(f"rejected at {top if top in TOP_KEYS else 'an unknown top-level key'}")
        return None
    event("loads")
    return scenario


FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@FUZZ
@given(mutants())
def test_a_mutant_loads_or_is_a_scenario_error(case: tuple[str, Any]) -> None:
    _load(*case)


@settings(FUZZ, max_examples=max(40, EXAMPLES // 5))
@given(mutants(kinds=("near",), most=1, numbers=True))
def test_a_mutant_that_loads_flies(case: tuple[str, Any]) -> None:
    scenario = _load(*case)
    if scenario is None:
        return
    steps = min(scenario.steps, FLOWN_STEPS)
    timing = dataclasses.replace(scenario.timing, duration=steps * scenario.timing.dt)
    record = run_sim(dataclasses.replace(scenario, timing=timing))
    assert record.positions.shape == (steps + 1, len(scenario.vehicles), 2)
    assert np.isfinite(record.positions).all()


@FUZZ
@given(
    st.sampled_from(sorted(SHIPPED)),
    st.floats(0, 1),
    st.integers(0, 40),
    st.one_of(st.text(max_size=12), st.sampled_from(["[", "]]", "= 1e999", "\n[a.b]\n"])),
)
def test_a_mangled_file_loads_or_is_a_scenario_error(
    tmp_path_factory: Any, name: str, where: float, cut: int, insert: str
) -> None:
    text = (SCENARIOS / name).read_text(encoding="utf-8")
    at = int(where * len(text))
    path = tmp_path_factory.getbasetemp() / f"mangled-{name}"
    path.write_text(text[:at] + insert + text[at + cut :], encoding="utf-8")
    try:
        load_scenario(path)
    except ScenarioError as exc:
        _check_message(exc, str(path))
