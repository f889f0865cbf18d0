"""Tests for the scenario schema and loader (agents/scenario/)."""

from __future__ import annotations

import itertools
import json
import math
import pickle
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from agents.scenario import (
    SPACING_TOL,
    Algorithm,
    Link,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
)
from agents.scenario.key_sets import all_key_sets
from bus.messages import Channel, FaultAction
from orchestrator.results import summarize
from orchestrator.sim import run_sim

# Four vehicles; links 1-2, 1-3, 2-3, 1-4, 2-4 (degrees 3, 3, 2, 2).
FULL_TOML = """
name = "test_diamond"
description = "four vehicles, two formations, a fault script"
seed = 7
algorithm = "naive"

[timing]
dt = 0.1
horizon = 20
duration = 12.0

[vehicle]
damping = 0.5
u_max = 3.0
v_max = 6.0

[weights]
q_position = 1.0
q_velocity = 1.0
r = 0.1
s_position = 10.0
s_velocity = 1.0
slack_linear = 1000.0
slack_quadratic = 100.0

[safety]
d_min = 4.0

[reconfiguration]
mu = 0.3
recovery_hold = 0.5
lost_after = 1.5
max_age = 20
tube = true

[channels]
t_c = 0.25
fast_latency = 0.0
fast_jitter = 0.0
fast_loss = 0.0
slow_latency = 0.45
slow_jitter = 0.0
slow_loss = 0.0

[target]
position = [1.0, 2.0]
velocity = [0.5, 0.0]

[[vehicles]]
id = 2
position = [10.0, 0.0]

[[vehicles]]
id = 1
position = [0.0, 0.0]
velocity = [1.0, -1.0]

[[vehicles]]
id = 3
position = [5.0, 8.66]

[[vehicles]]
id = 4
position = [5.0, -8.66]

[[links]]
between = [1, 2]

[[links]]
between = [3, 1]

[[links]]
between = [2, 3]

[[links]]
between = [1, 4]

[[links]]
between = [2, 4]

[[formations]]
at = 0
slots = { 1 = [0.0, 0.0], 2 = [10.0, 0.0], 3 = [5.0, 8.66], 4 = [5.0, -8.66] }

[[formations]]
at = 6.0
slots = { 1 = [0.0, 0.0], 2 = [10.0, 0.0], 3 = [20.0, 0.0], 4 = [30.0, 0.0] }

[[faults]]
at = 3.0
vehicle = 2
channel = "fast"
action = "restore"

[[faults]]
at = 1.0
vehicle = 2
channel = "fast"
action = "fail"

[[faults]]
at = 4.0
vehicle = 3
channel = "slow"
action = "degrade"
latency = 0.3
loss = 0.1
"""

MINIMAL_TOML = """
name = "minimal"

[timing]
dt = 0.1
horizon = 10
duration = 2

[vehicle]
damping = 0
u_max = 3
v_max = 6

[weights]
q_position = 1
q_velocity = 1
r = 0.1
s_position = 10
s_velocity = 1
slack_linear = 1000
slack_quadratic = 100

[safety]
d_min = 4

[reconfiguration]
mu = 0.3
recovery_hold = 0.5
lost_after = 1.5
max_age = 20
tube = true

[channels]
t_c = 0.25
fast_latency = 0
fast_jitter = 0
fast_loss = 0
slow_latency = 0.5
slow_jitter = 0
slow_loss = 0

[target]
position = [0, 0]

[[vehicles]]
id = 1
position = [0, 0]

[[vehicles]]
id = 2
position = [10, 0]

[[vehicles]]
id = 3
position = [5, 8.66]

[[links]]
between = [1, 2]

[[links]]
between = [2, 3]

[[links]]
between = [3, 1]

[[formations]]
at = 0
slots = { 1 = [0, 0], 2 = [10, 0], 3 = [5, 8.66] }
"""

DELETE = object()


def full() -> dict[str, Any]:
    return tomllib.loads(FULL_TOML)


def edited(*edits: tuple[tuple[str | int, ...], Any]) -> dict[str, Any]:
    """The full scenario with each ``(key path, value)`` set (or deleted with DELETE)."""
    data = full()
    for keys, value in edits:
        node: Any = data
        for key in keys[:-1]:
            node = node[key]
        if value is DELETE:
            del node[keys[-1]]
        else:
            node[keys[-1]] = value
    return data


def rejection(data: dict[str, Any]) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    return info.value


# ---- valid scenarios ---------------------------------------------------------------------------


def test_minimal_scenario_parses_with_defaults(tmp_path: Path) -> None:
    path = tmp_path / "minimal.toml"
    path.write_text(MINIMAL_TOML)
    sc = load_scenario(path)
    assert sc.name == "minimal"
    assert sc.description == ""
    assert sc.seed == 0
    assert sc.algorithm is Algorithm.RECONFIGURABLE
    assert sc.faults == ()
    assert sc.target.velocity == (0.0, 0.0)
    assert all(v.velocity == (0.0, 0.0) for v in sc.vehicles)
    # ints are accepted where floats are expected, and stored as floats
    assert sc.timing.duration == 2.0 and isinstance(sc.timing.duration, float)
    assert isinstance(sc.vehicle.u_max, float)
    assert sc.vehicles[2].position == (5.0, 8.66)
    assert isinstance(sc.vehicles[1].position[0], float)
    assert sc.steps == 20
    assert sc.slow_delay_steps == 5


def test_full_scenario_parses(tmp_path: Path) -> None:
    path = tmp_path / "full.toml"
    path.write_text(FULL_TOML)
    sc = load_scenario(str(path))
    assert sc.name == "test_diamond"
    assert sc.seed == 7
    assert sc.algorithm is Algorithm.NAIVE
    assert sc.timing.horizon == 20
    assert sc.weights.slack_linear == 1000.0
    assert sc.reconfiguration.max_age == 20
    assert sc.channels.slow_latency == 0.45
    assert sc.target.velocity == (0.5, 0.0)
    assert [v.id for v in sc.vehicles] == [1, 2, 3, 4]
    assert sc.vehicle_init(1).velocity == (1.0, -1.0)
    assert sc.links[1] == Link(1, 3)  # normalised i < j, file order kept
    # faults sorted by time
    assert [(f.at, f.action) for f in sc.faults] == [
        (1.0, FaultAction.FAIL),
        (3.0, FaultAction.RESTORE),
        (4.0, FaultAction.DEGRADE),
    ]
    degrade = sc.faults[2]
    assert degrade.channel is Channel.SLOW
    assert (degrade.latency, degrade.loss) == (0.3, 0.1)
    assert sc.faults[0].latency is None and sc.faults[0].loss is None


def test_degrade_with_only_one_of_latency_and_loss() -> None:
    only_latency = parse_scenario(edited((("faults", 2, "loss"), DELETE)))
    assert (only_latency.faults[2].latency, only_latency.faults[2].loss) == (0.3, None)
    only_loss = parse_scenario(edited((("faults", 2, "latency"), DELETE)))
    assert (only_loss.faults[2].latency, only_loss.faults[2].loss) == (None, 0.1)


def test_boundary_values_accepted() -> None:
    sc = parse_scenario(
        edited(
            (("timing", "duration"), 0.1),  # == dt
            (("timing", "horizon"), 200),
            (("faults",), [{"at": 0.1, "vehicle": 1, "channel": "slow", "action": "fail"}]),
            (("vehicles", 0, "position"), [4.0, 0.0]),  # vehicle 2: exactly d_min from 1
            (("channels", "fast_latency"), 0.099),
            (("reconfiguration", "lost_after"), 0.2501),
            (("reconfiguration", "max_age"), 1),
            (("reconfiguration", "recovery_hold"), 0),
        )
    )
    assert sc.timing.duration == 0.1
    assert sc.steps == 1
    assert sc.faults[0].at == 0.1


def test_linked_slots_exactly_d_min_apart_are_accepted() -> None:
    sc = parse_scenario(edited((("formations", 1, "slots", "2"), [4.0, 0.0])))
    assert sc.formations[1].offset(2) == (4.0, 0.0)
    # floating-point noise below d_min is within the tolerance
    parse_scenario(edited((("formations", 1, "slots", "2"), [4.0 - SPACING_TOL / 10, 0.0])))


def test_unlinked_slots_may_be_closer_than_d_min() -> None:
    # vehicles 3 and 4 are not linked: their slots 1 m apart are allowed
    sc = parse_scenario(edited((("formations", 1, "slots", "4"), [21.0, 0.0])))
    assert (3, 4) not in sc.edges
    assert math.dist(sc.formations[1].offset(3), sc.formations[1].offset(4)) == 1.0


# ---- rejections -----------------------------------------------------------------------------

REJECTIONS: list[tuple[str, dict[str, Any], str, str]] = [
    # unknown keys
    (
        "unknown-timing-key",
        edited((("timing", "dtt"), 0.1)),
        "timing.dtt",
        "unknown key, did you mean 'dt'? (expected one of: dt, duration, horizon)",
    ),
    (
        "unknown-top-key",
        edited((("colour",), "red")),
        "colour",
        "unknown key (expected one of: algorithm, campaign, channels, description, faults,"
        " formations, links, name, reconfiguration, safety, seed, target, timing, vehicle, vehicles,"
        " weights)",
    ),
    (
        "unknown-vehicle-key",
        edited((("vehicles", 1, "mass"), 1.0)),
        "vehicles[1].mass",
        "unknown key (expected one of: id, position, velocity)",
    ),
    (
        "unknown-fault-key",
        edited((("faults", 0, "when"), 1.0)),
        "faults[0].when",
        "unknown key (expected one of: action, at, channel, duplicate, latency, loss, reorder,"
        " vehicle)",
    ),
    (
        "unknown-link-key",
        edited((("links", 0, "weight"), 1.0)),
        "links[0].weight",
        "unknown key (expected one of: between)",
    ),
    # missing keys
    ("missing-name", edited((("name",), DELETE)), "name", "missing required key"),
    ("missing-table", edited((("timing",), DELETE)), "timing", "missing required key"),
    ("missing-dt", edited((("timing", "dt"), DELETE)), "timing.dt", "missing required key"),
    (
        "missing-t_c",
        edited((("channels", "t_c"), DELETE)),
        "channels.t_c",
        "missing required key",
    ),
    (
        "missing-target-position",
        edited((("target", "position"), DELETE)),
        "target.position",
        "missing required key",
    ),
    (
        "missing-vehicle-position",
        edited((("vehicles", 2, "position"), DELETE)),
        "vehicles[2].position",
        "missing required key",
    ),
    ("missing-links", edited((("links",), DELETE)), "links", "missing required key"),
    (
        "missing-between",
        edited((("links", 1), {})),
        "links[1].between",
        "missing required key",
    ),
    (
        "missing-fault-action",
        edited((("faults", 0, "action"), DELETE)),
        "faults[0].action",
        "missing required key",
    ),
    # wrong types
    (
        "bool-is-not-a-number",
        edited((("timing", "dt"), True)),
        "timing.dt",
        "must be a number (got bool True)",
    ),
    (
        "string-number",
        edited((("vehicle", "u_max"), "3")),
        "vehicle.u_max",
        "must be a number (got str '3')",
    ),
    (
        "float-horizon",
        edited((("timing", "horizon"), 20.0)),
        "timing.horizon",
        "must be an integer (got float 20.0)",
    ),
    (
        "bool-seed",
        edited((("seed",), False)),
        "seed",
        "must be an integer (got bool False)",
    ),
    ("int-name", edited((("name",), 3)), "name", "must be a string (got int 3)"),
    (
        "table-not-table",
        edited((("timing",), 5)),
        "timing",
        "must be a table (got int 5)",
    ),
    (
        "vehicles-not-array",
        edited((("vehicles",), {"id": 1})),
        "vehicles",
        "must be an array of tables [[vehicles]] (got dict {'id': 1})",
    ),
    (
        "vehicle-entry-not-table",
        edited((("vehicles", 1), 3)),
        "vehicles[1]",
        "must be a table (got int 3)",
    ),
    (
        "position-wrong-length",
        edited((("vehicles", 0, "position"), [1.0, 2.0, 3.0])),
        "vehicles[0].position",
        "must be a pair of numbers [x, y] (got list [1.0, 2.0, 3.0])",
    ),
    (
        "position-element-type",
        edited((("target", "velocity"), [0.0, "fast"])),
        "target.velocity[1]",
        "must be a number (got str 'fast')",
    ),
    (
        "unknown-algorithm",
        edited((("algorithm",), "clever")),
        "algorithm",
        'must be one of: "naive", "paper", "reconfigurable" (got \'clever\')',
    ),
    (
        "unknown-channel",
        edited((("faults", 0, "channel"), "medium")),
        "faults[0].channel",
        'must be one of: "fast", "slow" (got \'medium\')',
    ),
    (
        "unknown-action",
        edited((("faults", 0, "action"), "break")),
        "faults[0].action",
        'must be one of: "fail", "restore", "degrade", "kill", "stop", "cont", "hang", "restart"'
        " (got 'break')",
    ),
    (
        "vehicle-id-float",
        edited((("vehicles", 3, "id"), 4.0)),
        "vehicles[3].id",
        "must be an integer (got float 4.0)",
    ),
    # out of range
    (
        "negative-dt",
        edited((("timing", "dt"), -0.1)),
        "timing.dt",
        "must be in [0.001, 10] (got -0.1)",
    ),
    ("zero-dt", edited((("timing", "dt"), 0)), "timing.dt", "must be in [0.001, 10] (got 0)"),
    ("horizon-1", edited((("timing", "horizon"), 1)), "timing.horizon", "must be in [2, 200]"),
    (
        "horizon-201",
        edited((("timing", "horizon"), 201)),
        "timing.horizon",
        "must be in [2, 200] (got 201)",
    ),
    (
        "duration-below-dt",
        edited((("timing", "duration"), 0.05)),
        "timing.duration",
        "must be >= timing.dt = 0.1 (got 0.05)",
    ),
    (
        "negative-seed",
        edited((("seed",), -1)),
        "seed",
        "must be in [0, 9223372036854775807] (got -1)",
    ),
    (
        "empty-name",
        edited((("name",), "  ")),
        "name",
        "must be a non-empty string (got '  ')",
    ),
    (
        "negative-damping",
        edited((("vehicle", "damping"), -0.5)),
        "vehicle.damping",
        "must be in [0, 1000] (got -0.5)",
    ),
    (
        "zero-u_max",
        edited((("vehicle", "u_max"), 0.0)),
        "vehicle.u_max",
        "must be in [0.001, 1000] (got 0.0)",
    ),
    (
        "zero-v_max",
        edited((("vehicle", "v_max"), 0)),
        "vehicle.v_max",
        "must be in [0.001, 1000] (got 0)",
    ),
    (
        "zero-r",
        edited((("weights", "r"), 0.0)),
        "weights.r",
        "must be in [1e-09, 1e+09] (got 0.0)",
    ),
    (
        "negative-q",
        edited((("weights", "q_position"), -1.0)),
        "weights.q_position",
        "must be in [0, 1e+09] (got -1.0)",
    ),
    (
        "negative-slack",
        edited((("weights", "slack_quadratic"), -1)),
        "weights.slack_quadratic",
        "must be in [0, 1e+09] (got -1)",
    ),
    (
        "zero-d_min",
        edited((("safety", "d_min"), 0.0)),
        "safety.d_min",
        "must be in [0.001, 10000] (got 0.0)",
    ),
    (
        "zero-mu",
        edited((("reconfiguration", "mu"), 0)),
        "reconfiguration.mu",
        "must be in [0.001, 1000] (got 0)",
    ),
    (
        "negative-recovery_hold",
        edited((("reconfiguration", "recovery_hold"), -0.1)),
        "reconfiguration.recovery_hold",
        "must be in [0, 1e+06] (got -0.1)",
    ),
    (
        "zero-max_age",
        edited((("reconfiguration", "max_age"), 0)),
        "reconfiguration.max_age",
        "must be in [1, 100000] (got 0)",
    ),
    (
        "zero-t_c",
        edited((("channels", "t_c"), 0.0)),
        "channels.t_c",
        "must be >= timing.dt = 0.1",
    ),
    (
        "fast-loss-1",
        edited((("channels", "fast_loss"), 1.0)),
        "channels.fast_loss",
        "must be in [0, 1) (got 1.0)",
    ),
    (
        "negative-slow-loss",
        edited((("channels", "slow_loss"), -0.1)),
        "channels.slow_loss",
        "must be in [0, 1) (got -0.1)",
    ),
    (
        "negative-slow-latency",
        edited((("channels", "slow_latency"), -0.45)),
        "channels.slow_latency",
        "must be in [0, 1e+06] (got -0.45)",
    ),
    (
        "negative-jitter",
        edited((("channels", "fast_jitter"), -0.01)),
        "channels.fast_jitter",
        "must be in [0, 1e+06] (got -0.01)",
    ),
    # non-finite
    ("nan-dt", edited((("timing", "dt"), math.nan)), "timing.dt", "must be finite (got nan)"),
    (
        "inf-duration",
        edited((("timing", "duration"), math.inf)),
        "timing.duration",
        "must be finite (got inf)",
    ),
    (
        "nan-position",
        edited((("vehicles", 0, "position"), [math.nan, 0.0])),
        "vehicles[0].position[0]",
        "must be finite (got nan)",
    ),
    (
        "inf-slot",
        edited((("formations", 1, "slots", "3"), [-math.inf, 0.0])),
        "formations[1].slots.3[0]",
        "must be finite (got -inf)",
    ),
    # cross-field
    (
        "lost_after-equals-t_c",
        edited((("reconfiguration", "lost_after"), 0.25)),
        "reconfiguration.lost_after",
        "must be > channels.t_c = 0.25 (got 0.25)",
    ),
    (
        "lost_after-below-t_c",
        edited((("reconfiguration", "lost_after"), 0.1)),
        "reconfiguration.lost_after",
        "must be > channels.t_c = 0.25 (got 0.1)",
    ),
    (
        "fast_latency-equals-dt",
        edited((("channels", "fast_latency"), 0.1)),
        "channels.fast_latency",
        "must be < timing.dt = 0.1",
    ),
    # vehicles
    (
        "no-vehicles",
        edited((("vehicles",), [])),
        "vehicles",
        "must define at least one vehicle (got an empty list)",
    ),
    (
        "duplicate-vehicle-id",
        edited((("vehicles", 2, "id"), 1)),
        "vehicles[2].id",
        "duplicate vehicle id 1 (already used by vehicles[1])",
    ),
    (
        "zero-vehicle-id",
        edited((("vehicles", 0, "id"), 0)),
        "vehicles[0].id",
        "must be in [1, 2147483647] (got 0)",
    ),
    (
        "vehicles-too-close",
        edited((("vehicles", 3, "position"), [5.0, 5.66])),
        "vehicles",
        "vehicles 3 and 4 start 3 m apart, closer than safety.d_min = 4 m",
    ),
    (
        "linked-vehicles-too-close",
        edited((("vehicles", 0, "position"), [3.0, 0.0])),  # vehicle 2, linked to 1
        "vehicles",
        "vehicles 1 and 2 start 3 m apart, closer than safety.d_min = 4 m",
    ),
    # links
    (
        "link-undefined-vehicle",
        edited((("links", 3, "between"), [1, 7])),
        "links[3].between",
        "vehicle 7 is not defined",
    ),
    (
        "self-link",
        edited((("links", 0, "between"), [2, 2])),
        "links[0].between",
        "a vehicle cannot be linked to itself (got [2, 2])",
    ),
    (
        "duplicate-link-reversed",
        edited((("links", 4, "between"), [2, 1])),
        "links[4].between",
        "duplicate link: vehicles 1 and 2 are already linked by links[0]",
    ),
    (
        "link-not-pair",
        edited((("links", 0, "between"), [1, 2, 3])),
        "links[0].between",
        "must be a pair of vehicle ids [i, j] (got list [1, 2, 3])",
    ),
    (
        "link-id-type",
        edited((("links", 0, "between"), [1, "2"])),
        "links[0].between[1]",
        "must be an integer (got str '2')",
    ),
    (
        "degree-one",
        edited((("links",), [{"between": p} for p in ([1, 2], [1, 3], [1, 4], [2, 4])])),
        "links",
        "vehicle 3 has 1 neighbour; fault isolation needs at least 2 (paper III.A)",
    ),
    (
        "degree-zero",
        edited((("links",), [{"between": p} for p in ([1, 2], [2, 4], [1, 4])])),
        "links",
        "vehicle 3 has 0 neighbours; fault isolation needs at least 2 (paper III.A)",
    ),
    # formations
    (
        "no-formations",
        edited((("formations",), [])),
        "formations",
        "must define at least one formation (got an empty list)",
    ),
    (
        "first-formation-not-at-0",
        edited((("formations", 0, "at"), 0.5)),
        "formations[0].at",
        "the first formation must be at 0 (got 0.5)",
    ),
    (
        "formation-same-time",
        edited((("formations", 1, "at"), 0.0)),
        "formations[1].at",
        "must be > formations[0].at = 0: formations must be strictly increasing in time (got 0.0)",
    ),
    (
        "formation-missing-vehicle",
        edited((("formations", 1, "slots", "3"), DELETE)),
        "formations[1].slots",
        "missing vehicle 3 (every vehicle needs exactly one slot)",
    ),
    (
        "formation-unknown-vehicle",
        edited((("formations", 1, "slots", "7"), [0.0, 0.0])),
        "formations[1].slots.7",
        "vehicle 7 is not defined",
    ),
    (
        "formation-bad-key",
        edited((("formations", 0, "slots", "x"), [0.0, 0.0])),
        "formations[0].slots.x",
        "slot keys must be vehicle ids (got 'x')",
    ),
    (
        "formation-duplicate-slot",
        edited((("formations", 0, "slots", "01"), [0.0, 0.0])),
        "formations[0].slots.01",
        "duplicate slot for vehicle 1",
    ),
    (
        "formation-bad-offset",
        edited((("formations", 1, "slots", "3"), [20.0])),
        "formations[1].slots.3",
        "must be a pair of numbers [x, y] (got list [20.0])",
    ),
    (
        "formation-slots-not-table",
        edited((("formations", 0, "slots"), [[0.0, 0.0]])),
        "formations[0].slots",
        "must be a table (got list [[0.0, 0.0]])",
    ),
    (
        "formation-linked-slots-too-close",
        edited((("formations", 1, "slots", "2"), [3.5, 0.0])),
        "formations[1].slots",
        "vehicles 1 and 2 are linked but their slots are 3.50 m apart, below safety.d_min = 4.00 m",
    ),
    (
        "formation-linked-slots-just-below-d-min",
        edited((("formations", 0, "slots", "2"), [4.0 - 1e-5, 0.0])),
        "formations[0].slots",
        "vehicles 1 and 2 are linked but their slots are 3.99999 m apart, below"
        " safety.d_min = 4.00000 m",
    ),
    (
        "formation-closest-linked-pair-named",
        # 1-2 at 3.5 m, 1-4 at 3 m (both linked), 3-4 at 2 m (not linked)
        edited(
            (("formations", 1, "slots", "2"), [3.5, 0.0]),
            (("formations", 1, "slots", "3"), [0.0, 5.0]),
            (("formations", 1, "slots", "4"), [0.0, 3.0]),
        ),
        "formations[1].slots",
        "vehicles 1 and 4 are linked but their slots are 3.00 m apart",
    ),
    # faults
    (
        "fault-unknown-vehicle",
        edited((("faults", 1, "vehicle"), 9)),
        "faults[1].vehicle",
        "vehicle 9 is not defined",
    ),
    (
        "fault-after-duration",
        edited((("faults", 0, "at"), 12.5)),
        "faults[0].at",
        "must be in [0, timing.duration = 12] (got 12.5)",
    ),
    (
        "fault-before-start",
        edited((("faults", 0, "at"), -1)),
        "faults[0].at",
        "must be in [0, timing.duration = 12] (got -1)",
    ),
    (
        "degrade-without-parameters",
        edited((("faults", 2, "latency"), DELETE), (("faults", 2, "loss"), DELETE)),
        "faults[2]",
        'action "degrade" needs at least one of latency, loss, duplicate, reorder (got none)',
    ),
    (
        "fail-with-latency",
        edited((("faults", 1, "latency"), 0.3)),
        "faults[1].latency",
        'only allowed with action = "degrade" (got action "fail")',
    ),
    (
        "restore-with-loss",
        edited((("faults", 0, "loss"), 0.1)),
        "faults[0].loss",
        'only allowed with action = "degrade" (got action "restore")',
    ),
    (
        "degrade-loss-1",
        edited((("faults", 2, "loss"), 1.0)),
        "faults[2].loss",
        "must be in [0, 1) (got 1.0)",
    ),
    (
        "degrade-negative-latency",
        edited((("faults", 2, "latency"), -0.3)),
        "faults[2].latency",
        "must be in [0, 1e+06] (got -0.3)",
    ),
]


@pytest.mark.parametrize(
    ("data", "path", "reason"),
    [pytest.param(d, p, r, id=name) for name, d, p, r in REJECTIONS],
)
def test_rejection(data: dict[str, Any], path: str, reason: str) -> None:
    error = rejection(data)
    assert error.source == "<scenario>"
    assert error.path == path
    assert reason in error.reason
    assert str(error) == f"<scenario>: {path}: {error.reason}"


def test_rejection_cases_are_otherwise_valid() -> None:
    """The base of every rejection case is valid, so each case fails for its own edit."""
    parse_scenario(full())


def test_error_names_the_source() -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(edited((("timing", "dt"), -0.1)), source="mine.toml")
    assert str(info.value) == "mine.toml: timing.dt: must be in [0.001, 10] (got -0.1)"


def test_unknown_key_from_toml_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(MINIMAL_TOML.replace("dt = 0.1", "dt = 0.1\ndtt = 0.2"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == (
        f"{path}: timing.dtt: unknown key, did you mean 'dt'? (expected one of: dt, duration,"
        " horizon)"
    )


def test_invalid_toml(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\n[timing\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.source == str(path)
    assert info.value.path == "<toml>"
    assert "line 2" in info.value.reason


def test_invalid_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.path == "<toml>"
    assert "UTF-8" in info.value.reason


def test_unreadable_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: <file>: cannot read file: No such file or directory"
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path)
    assert info.value.path == "<file>"


def test_scenario_error_pickles() -> None:
    error = ScenarioError("a.toml", "timing.dt", "must be > 0 (got -0.1)")
    again = pickle.loads(pickle.dumps(error))
    assert (again.source, again.path, again.reason) == ("a.toml", "timing.dt", error.reason)
    assert str(again) == str(error)


# ---- derived properties ---------------------------------------------------------------------


@pytest.fixture
def scenario() -> Scenario:
    return parse_scenario(full())


def test_graph(scenario: Scenario) -> None:
    assert scenario.vehicle_ids == (1, 2, 3, 4)
    assert scenario.neighbours(1) == (2, 3, 4)
    assert scenario.neighbours(2) == (1, 3, 4)
    assert scenario.neighbours(3) == (1, 2)
    assert scenario.neighbours(4) == (1, 2)
    assert scenario.edges == ((1, 2), (1, 3), (1, 4), (2, 3), (2, 4))
    with pytest.raises(KeyError):
        scenario.neighbours(5)
    with pytest.raises(KeyError):
        scenario.vehicle_init(5)


def test_formation_switching_and_offsets(scenario: Scenario) -> None:
    assert scenario.formation_at(0.0).at == 0.0
    assert scenario.formation_at(5.99).at == 0.0
    assert scenario.formation_at(6.0).at == 6.0
    assert scenario.formation_at(100.0).at == 6.0
    assert scenario.formation_at(-1.0).at == 0.0
    # r_ij = slot_i - slot_j of the formation in force
    assert scenario.desired_offset(1, 2, 0.0) == (-10.0, 0.0)
    assert scenario.desired_offset(3, 1, 0.0) == (5.0, 8.66)
    assert scenario.desired_offset(3, 1, 6.0) == (20.0, 0.0)
    assert scenario.desired_offset(4, 3, 7.0) == (10.0, 0.0)
    assert scenario.slot(4, 1.0) == (5.0, -8.66)
    assert scenario.slot(4, 6.5) == (30.0, 0.0)


def test_formation_switches_on_the_step_computed_in_floating_point() -> None:
    # 3 * 0.3 == 0.8999999999999999 < 0.9: step 3 must still fly the new formation
    data = edited(
        (("timing", "dt"), 0.3),
        (("channels", "t_c"), 0.3),
        (("channels", "fast_latency"), 0.0),
        (("formations", 1, "at"), 0.9),
    )
    sc = parse_scenario(data)
    dt = sc.timing.dt
    assert 3 * dt < 0.9
    assert sc.formation_at(2 * dt).at == 0.0
    assert sc.formation_at(3 * dt).at == 0.9
    assert sc.first_step_at(0.9) == 3
    assert sc.first_step_at(0.91) == 4
    assert sc.first_step_at(0.0) == 0


def test_target_position(scenario: Scenario) -> None:
    # target (1, 2) + (0.5, 0) t + slot
    assert scenario.target_position(2, 0.0) == (11.0, 2.0)
    assert scenario.target_position(2, 2.0) == (12.0, 2.0)
    assert scenario.target_position(4, 8.0) == pytest.approx((35.0, 2.0))
    assert scenario.target.at(4.0) == (3.0, 2.0)


@pytest.mark.parametrize(
    ("slow_latency", "dt", "expected"),
    [
        (0.45, 0.1, 5),
        (0.5, 0.1, 5),
        (0.51, 0.1, 6),
        (0.0, 0.1, 0),
        (0.1, 0.1, 1),
        (0.3, 0.1, 3),
        (0.14, 0.02, 7),  # 0.14 / 0.02 == 7.000000000000001
    ],
)
def test_slow_delay_steps(slow_latency: float, dt: float, expected: int) -> None:
    sc = parse_scenario(
        edited((("channels", "slow_latency"), slow_latency), (("timing", "dt"), dt))
    )
    assert sc.slow_delay_steps == expected


def test_steps(scenario: Scenario) -> None:
    assert scenario.steps == 120
    sc = parse_scenario(edited((("timing", "duration"), 0.7), (("faults",), DELETE)))
    assert sc.steps == 7


def test_variants(scenario: Scenario) -> None:
    reconf = scenario.with_algorithm(Algorithm.RECONFIGURABLE)
    assert reconf.algorithm is Algorithm.RECONFIGURABLE
    assert scenario.with_algorithm("naive").algorithm is Algorithm.NAIVE
    assert reconf.faults == scenario.faults and reconf.name == scenario.name
    with pytest.raises(ValueError):
        scenario.with_algorithm("clever")
    quiet = scenario.without_faults()
    assert quiet.faults == () and len(scenario.faults) == 3
    assert quiet.vehicles == scenario.vehicles
    assert scenario.with_seed(42).seed == 42
    assert scenario.seed == 7  # frozen: the original is untouched
    for bad in (-1, True, 1.5):
        with pytest.raises(ValueError):
            scenario.with_seed(bad)  # type: ignore[arg-type]


def test_to_dict_is_json_and_round_trips(scenario: Scenario) -> None:
    data = scenario.to_dict()
    text = json.dumps(data, allow_nan=False)
    again = parse_scenario(json.loads(text))
    assert again == scenario
    assert data["algorithm"] == "naive"
    assert data["faults"][0] == {"at": 1.0, "vehicle": 2, "channel": "fast", "action": "fail"}
    assert data["formations"][1]["slots"]["3"] == [20.0, 0.0]
    assert data["links"][1] == {"between": [1, 3]}
    minimal = parse_scenario(tomllib.loads(MINIMAL_TOML))
    assert parse_scenario(json.loads(json.dumps(minimal.to_dict()))) == minimal


def test_to_dict_has_every_key_of_the_file() -> None:
    """to_dict uses the file's own layout: the full example's keys, no more and no fewer."""

    def keys(node: Any, prefix: str = "") -> set[str]:
        if isinstance(node, dict):
            out: set[str] = set()
            for key, value in node.items():
                out |= {f"{prefix}.{key}"} | keys(value, f"{prefix}.{key}")
            return out
        if isinstance(node, list) and node and isinstance(node[0], dict):
            return set().union(*(keys(item, f"{prefix}[]") for item in node))
        return set()

    assert keys(parse_scenario(full()).to_dict()) == keys(full())


# ---- random interaction graphs ----------------------------------------------------------------

Graph = tuple[list[int], list[tuple[int, int]]]


@st.composite
def graphs(draw: st.DrawFn) -> Graph:
    """Random graphs with minimum degree 2: a Hamiltonian cycle over random ids plus random
    chords, none touching the first vehicle of the cycle (which keeps degree 2)."""
    ids = draw(st.lists(st.integers(1, 10_000), min_size=3, max_size=9, unique=True))
    n = len(ids)
    cycle = {tuple(sorted((ids[k], ids[(k + 1) % n]))) for k in range(n)}
    chords = sorted((a, b) for a in ids[1:] for b in ids[1:] if a < b and (a, b) not in cycle)
    extra = draw(st.lists(st.sampled_from(chords), unique=True)) if chords else []
    edges = [(e[0], e[1]) for e in cycle] + extra
    edges = draw(st.permutations(edges))
    flips = draw(st.lists(st.booleans(), min_size=len(edges), max_size=len(edges)))
    return ids, [(b, a) if flip else (a, b) for (a, b), flip in zip(edges, flips, strict=True)]


def graph_scenario(ids: list[int], edges: list[tuple[int, int]]) -> dict[str, Any]:
    data = full()
    del data["faults"]
    data["vehicles"] = [{"id": vid, "position": [10.0 * k, 0.0]} for k, vid in enumerate(ids)]
    data["links"] = [{"between": [a, b]} for a, b in edges]
    slots = {str(vid): [10.0 * k, 0.0] for k, vid in enumerate(ids)}
    data["formations"] = [{"at": 0.0, "slots": slots}]
    return data


def degrees(ids: list[int], edges: list[tuple[int, int]]) -> dict[int, int]:
    degree = dict.fromkeys(ids, 0)
    for a, b in edges:
        degree[a] += 1
        degree[b] += 1
    return degree


@given(graphs())
def test_random_graphs_with_min_degree_two_load(graph: Graph) -> None:
    ids, edges = graph
    sc = parse_scenario(graph_scenario(ids, edges))
    assert sc.vehicle_ids == tuple(sorted(ids))
    assert sc.edges == tuple(sorted((min(a, b), max(a, b)) for a, b in edges))
    for vid in ids:
        expected = sorted({b for a, b in edges if a == vid} | {a for a, b in edges if b == vid})
        assert sc.neighbours(vid) == tuple(expected)
        assert len(expected) >= 2


@given(graphs(), st.data())
def test_removing_an_edge_below_degree_two_is_rejected(graph: Graph, data: st.DataObject) -> None:
    ids, edges = graph
    degree = degrees(ids, edges)
    critical = [e for e in edges if degree[e[0]] == 2 or degree[e[1]] == 2]
    assert critical  # the first vehicle of the cycle always has degree 2
    removed = data.draw(st.sampled_from(critical))
    victim = min(v for v in removed if degree[v] == 2)
    remaining = [e for e in edges if e != removed]
    error = rejection(graph_scenario(ids, remaining))
    assert error.path == "links"
    assert error.reason == (
        f"vehicle {victim} has 1 neighbour; fault isolation needs at least 2 (paper III.A)"
    )


@given(graphs(), st.data())
def test_removing_any_edge_is_rejected_iff_a_vertex_drops_below_two(
    graph: Graph, data: st.DataObject
) -> None:
    ids, edges = graph
    degree = degrees(ids, edges)
    removed = data.draw(st.sampled_from(edges))
    remaining = [e for e in edges if e != removed]
    if min(degree[removed[0]], degree[removed[1]]) > 2:
        sc = parse_scenario(graph_scenario(ids, remaining))
        assert len(sc.edges) == len(edges) - 1
    else:
        assert rejection(graph_scenario(ids, remaining)).path == "links"


# ---- random formations against d_min -------------------------------------------------------------

D_MIN = 4.0  # m: safety.d_min of full()
TOO_CLOSE = re.compile(
    r"vehicles (\d+) and (\d+) are linked but their slots are ([0-9.]+) m apart,"
    r" below safety\.d_min = ([0-9.]+) m"
)
Slots = dict[int, tuple[float, float]]
LinkedFormations = tuple[list[tuple[int, int]], list[Slots]]


@st.composite
def linked_formations(draw: st.DrawFn) -> LinkedFormations:
    """3-6 vehicles (ids 1..n) linked in a ring in random order plus random chords, and 1-3
    formations of random slots (m): on a 0.5 m grid, so that some pairs are exactly d_min
    apart, or anywhere in a 24 m square."""
    n = draw(st.integers(3, 6))
    order = draw(st.permutations(range(1, n + 1)))
    ring = {(min(a, b), max(a, b)) for a, b in zip(order, [*order[1:], order[0]], strict=True)}
    chords = sorted(set(itertools.combinations(range(1, n + 1), 2)) - ring)
    extra = draw(st.lists(st.sampled_from(chords), unique=True)) if chords else []
    coordinate = st.one_of(
        st.integers(-24, 24).map(lambda half_metres: half_metres / 2),
        st.floats(-12.0, 12.0, allow_nan=False, allow_infinity=False),
    )
    slots = st.fixed_dictionaries({vid: st.tuples(coordinate, coordinate) for vid in order})
    formations = draw(st.lists(slots, min_size=1, max_size=3))
    for formation in formations:
        for a, b in [*ring, *extra]:
            # the tolerance band is tested on its own
            assume(not D_MIN - SPACING_TOL <= math.dist(formation[a], formation[b]) < D_MIN)
    return [*sorted(ring), *extra], formations


def formation_scenario(links: list[tuple[int, int]], formations: list[Slots]) -> dict[str, Any]:
    """full() with vehicles 1..n 10 m apart on a line, ``links`` and ``formations`` (at 0, 1,
    2 s), no fault script."""
    data = full()
    del data["faults"]
    ids = sorted(formations[0])
    data["vehicles"] = [{"id": vid, "position": [10.0 * vid, 0.0]} for vid in ids]
    data["links"] = [{"between": [a, b]} for a, b in links]
    data["formations"] = [
        {"at": float(k), "slots": {str(vid): list(p) for vid, p in slots.items()}}
        for k, slots in enumerate(formations)
    ]
    return data


@given(linked_formations())
def test_random_formations_are_accepted_iff_linked_slots_keep_d_min(
    case: LinkedFormations,
) -> None:
    links, formations = case

    def too_close(slots: Slots) -> list[float]:
        return [
            math.dist(slots[a], slots[b]) for a, b in links if math.dist(slots[a], slots[b]) < D_MIN
        ]

    bad = [k for k, slots in enumerate(formations) if too_close(slots)]
    data = formation_scenario(links, formations)
    if not bad:
        sc = parse_scenario(data)
        assert len(sc.formations) == len(formations)
        return
    error = rejection(data)
    first = bad[0]
    assert error.path == f"formations[{first}].slots"
    match = TOO_CLOSE.fullmatch(error.reason)
    assert match is not None, error.reason
    i, j = int(match[1]), int(match[2])
    assert (i, j) in {(min(a, b), max(a, b)) for a, b in links}
    slots = formations[first]
    distance = math.dist(slots[i], slots[j])
    assert distance < D_MIN  # the pair named is really too close
    assert distance == min(too_close(slots))  # and the closest one
    assert abs(float(match[3]) - distance) <= 0.005
    assert float(match[4]) == D_MIN


# ---- documentation ----------------------------------------------------------------------------

README = Path(__file__).resolve().parents[3] / "scenarios" / "README.md"


def readme_example(heading: str) -> str:
    """The first TOML block of the README after ``heading``."""
    text = README.read_text(encoding="utf-8").split(heading, 1)[1]
    return text.split("```toml\n", 1)[1].split("```", 1)[0]


def test_readme_example_loads_and_flies(tmp_path: Path) -> None:
    """The complete example is a scenario of its own, valid with its defaults left out, and
    Algorithm 2 flies it safely."""
    path = tmp_path / "example.toml"
    path.write_text(readme_example("### Complete example"))
    sc = load_scenario(path)
    shipped = {load_scenario(p).name for p in README.parent.glob("*.toml")}
    assert sc.name == "example_triangle" and sc.name not in shipped
    assert sc.slow_delay_steps == 5 and sc.channels.fast_loss == 0.0
    assert [f.at for f in sc.formations] == [0.0, 2.0]
    summary = summarize(run_sim(sc))
    assert summary["min_distance_linked"] >= sc.safety.d_min
    assert [d["suspect"] for d in summary["detections"]] == [2, 2, 2]


def test_readme_relative_formations_load(tmp_path: Path) -> None:
    complete = readme_example("### Complete example")
    head, tail = complete.split("[[formations]]", 1)
    tail = "[[faults]]" + tail.split("[[faults]]", 1)[1]  # its formations replaced
    path = tmp_path / "relative.toml"
    path.write_text(head + readme_example("**Relative formations.**") + "\n" + tail)
    first, half, swapped = load_scenario(path).formations
    assert (half.at, swapped.at) == (2.0, 6.0)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    centre = (5.0, 8.660254 / 3)
    x, y = first.offset(2)[0] - centre[0], first.offset(2)[1] - centre[1]
    expected = (centre[0] + 0.5 * (c * x - s * y), centre[1] + 0.5 * (s * x + c * y))
    assert half.offset(2) == pytest.approx(expected, abs=1e-9)
    assert swapped.offset(1) == pytest.approx((expected[0] + 3.0, expected[1]), abs=1e-9)
    assert swapped.offset(3)[0] == pytest.approx(half.offset(3)[0] + 3.0, abs=1e-9)


def test_readme_documents_every_key_of_the_key_sets() -> None:
    reference = README.read_text(encoding="utf-8").split("## Scenario file reference", 1)[1]
    for keys in all_key_sets():
        for key in keys.keys:
            if key.kind in ("table", "tables"):
                continue  # a section of its own (test_readme_documents_every_key)
            assert f"| `{key.name}` |" in reference, f"{keys.name}.{key.name}"


def test_readme_documents_every_key() -> None:
    reference = README.read_text().split("## Scenario file reference", 1)[1]
    data = parse_scenario(full()).to_dict()
    tables = {key for key, value in data.items() if isinstance(value, dict | list)}
    leaves = {key for key, value in data.items() if key not in tables}
    for table in tables:
        node = data[table]
        entries = node if isinstance(node, list) else [node]
        heading = f"### `[[{table}]]`" if isinstance(node, list) else f"### `[{table}]`"
        assert heading in reference
        for entry in entries:
            leaves |= set(entry)
    for key in leaves:
        assert f"| `{key}` |" in reference, key
