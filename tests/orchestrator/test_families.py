"""Tests for the draws of a campaign over scenario families (orchestrator/families.py): pure,
fast (no flight); the flights are in test_campaign.py."""

from __future__ import annotations

import json
import math
from collections import Counter
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.scenario import (
    Channel,
    FaultAction,
    ProcessAction,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
)
from agents.scenario.family_spec import FAMILIES, FamilySpec
from bench.short_campaign import FAMILIES_TOML, families_raw
from orchestrator.families import FamilyDraw, draw_family, family_scenario

SEEDS = st.integers(0, 2**32)
INDICES = st.integers(0, 10**6)


@pytest.fixture(scope="module")
def campaign() -> Scenario:
    return load_scenario(FAMILIES_TOML)


def spec_of(base: Scenario) -> FamilySpec:
    assert base.campaign is not None and base.campaign.families is not None
    return base.campaign.families


def check_flown(base: Scenario, draw: FamilyDraw) -> Scenario:
    """The invariants of one draw's scenario; returns it."""
    sc = family_scenario(base, draw)
    assert parse_scenario(json.loads(json.dumps(sc.to_dict()))) == sc  # a valid scenario file
    assert sc.campaign is None and sc.seed == draw.seed
    assert sc.vehicle_ids == tuple(range(1, draw.vehicles + 1))
    assert sc.edges == tuple(sorted(draw.edges))
    assert min(len(sc.neighbours(v)) for v in sc.vehicle_ids) >= 2
    floor = base.safety.d_min + draw.margin
    for formation in sc.formations:  # every commanded formation keeps the linked margin
        slots = formation.as_dict()
        closest = min(math.dist(slots[i], slots[j]) for i, j in sc.edges)
        assert closest >= floor - 1e-9, (formation.at, closest, floor)
    assert [f.at for f in sc.formations] == sorted({f.at for f in sc.formations})
    assert len(sc.formations) == 1 + len(draw.commands)
    times = [e.at for e in sc.faults] + [e.at for e in sc.process_faults]
    assert all(0.0 <= at <= sc.timing.duration for at in times)
    assert sc.slow_delay_steps == draw.delay_steps
    assert (sc.channels.fast_loss, sc.channels.slow_loss) == (draw.fast_loss, draw.slow_loss)
    v = sc.vehicles[0].velocity
    assert all(x.velocity == v for x in sc.vehicles) and sc.target.velocity == v
    assert math.hypot(*v) == pytest.approx(draw.speed)
    return sc


def script_of(sc: Scenario) -> list[tuple[str, int]]:
    """The fault script as (action[:channel], vehicle) in time order."""
    events: list[tuple[float, str, int]] = [
        (e.at, f"{e.action.value}:{e.channel.value}", e.vehicle) for e in sc.faults
    ]
    events += [(e.at, e.action.value, e.vehicle) for e in sc.process_faults]
    return [(what, vid) for _, what, vid in sorted(events, key=lambda e: e[0])]


def check_family_script(sc: Scenario, draw: FamilyDraw, spec: FamilySpec) -> None:
    """The fault script has the shape its family names."""
    script = script_of(sc)
    actions = Counter(what for what, _ in script)
    victims = {vid for _, vid in script}
    family = draw.family
    if family == "fault-free-manoeuvre":
        assert script == []
        return
    assert script, family  # the first event is within the run (fault_time <= duration)
    if family == "fast":
        assert actions == {"fail:fast": 1}
    elif family == "slow":
        assert actions == {"fail:slow": 1}
    elif family == "lost-and-back":
        assert actions["fail:fast"] == actions["fail:slow"] == 1
        assert set(actions) <= {"fail:fast", "fail:slow", "restore:fast", "restore:slow"}
    elif family == "recovery-mid-manoeuvre":
        assert script[0][0] == "fail:fast" and set(actions) <= {"fail:fast", "restore:fast"}
        onset = sc.faults[0].at
        later = [c.at for c in draw.commands if c.at >= onset]
        for restore in (e.at for e in sc.faults if e.action is FaultAction.RESTORE):
            assert restore > onset
            if later:  # restored while the first command after the failure is being flown
                assert 0.0 < restore - later[0] <= spec.restore_after_command[1] + 1e-6
    elif family == "flapping":
        assert actions["fail:fast"] >= 1 and set(actions) <= {"fail:fast", "restore:fast"}
        expected = ("fail:fast", "restore:fast")
        assert all(what == expected[n % 2] for n, (what, _) in enumerate(script))
    elif family == "two-faulty":
        assert actions == {"fail:fast": 2} and len(victims) == 2
    elif family == "process-kill":
        assert script[0][0] == ProcessAction.KILL.value and set(actions) <= {"kill", "restart"}
    elif family == "process-stop":
        assert script[0][0] == ProcessAction.STOP.value and set(actions) <= {"stop", "cont"}
    if family != "two-faulty":
        assert len(victims) == 1
    assert all(e.channel in (Channel.FAST, Channel.SLOW) for e in sc.faults)


@settings(max_examples=150, deadline=None)
@given(seed=SEEDS, index=INDICES)
def test_draws_are_pure_valid_and_keep_the_linked_margin(
    campaign: Scenario, seed: int, index: int
) -> None:
    draw = draw_family(campaign, seed, index)
    again = draw_family(campaign, seed, index)
    assert draw == again and draw.index == index
    assert family_scenario(campaign, draw).to_dict() == family_scenario(campaign, again).to_dict()
    c = campaign.campaign
    assert c is not None and c.families is not None
    spec = c.families
    assert draw.family in spec.drawn
    assert spec.vehicles[0] <= draw.vehicles <= spec.vehicles[1]
    assert spec.margin[0] <= draw.margin <= spec.margin[1]
    assert c.delay_steps is not None and c.delay_steps[0] <= draw.delay_steps <= c.delay_steps[1]
    assert c.fast_loss is not None and c.fast_loss[0] <= draw.fast_loss <= c.fast_loss[1]
    assert all(spec.rotation[0] <= cmd.rotation <= spec.rotation[1] for cmd in draw.commands)
    sc = check_flown(campaign, draw)
    check_family_script(sc, draw, spec)


SPEC_VARIANTS = st.fixed_dictionaries(
    {
        "scale": st.sampled_from([[0.2, 0.5], [0.5, 1.5], [1.0, 3.0]]),
        "margin": st.sampled_from([[0.2, 0.2], [0.2, 2.0], [2.0, 5.0]]),
        "spacing": st.sampled_from([[4.0, 4.5], [6.0, 10.0]]),
        "permute": st.sampled_from([0.0, 1.0]),
        "commands": st.sampled_from([[0, 0], [3, 5]]),
        "command_gap": st.sampled_from([[1e-7, 1e-7], [0.2, 4.0]]),
        "topologies": st.sampled_from([["grid", "complete"], ["ring-chords"]]),
    }
)


@settings(max_examples=100, deadline=None)
@given(seed=SEEDS, index=st.integers(0, 1000), families=SPEC_VARIANTS)
def test_shrinking_swapping_spec_variants_keep_the_invariants(
    seed: int, index: int, families: dict[str, Any]
) -> None:
    data = families_raw()
    data["campaign"]["families"].update(families)
    base = parse_scenario(data)
    draw = draw_family(base, seed, index)
    sc = check_flown(base, draw)
    check_family_script(sc, draw, spec_of(base))


def test_a_stretched_command_puts_the_closest_linked_pair_at_d_min_plus_margin() -> None:
    data = families_raw()
    data["campaign"]["families"].update(scale=[0.2, 0.3], commands=[1, 1])
    base = parse_scenario(data)
    for index in range(10):
        draw = draw_family(base, 3, index)
        assert draw.commands and draw.commands[0].stretch > 1.0
        slots = dict(draw.formations[1][1])
        closest = min(math.dist(slots[i], slots[j]) for i, j in draw.edges)
        assert closest == pytest.approx(base.safety.d_min + draw.margin, abs=1e-9)


def test_draws_cover_every_family_topology_and_fleet_size(campaign: Scenario) -> None:
    draws = [draw_family(campaign, 1, i) for i in range(300)]
    assert {d.family for d in draws} == set(FAMILIES)
    kinds = {d.topology.split("-2x")[0] for d in draws}
    assert kinds == {"ring-chords", "complete", "grid"}
    assert {d.vehicles for d in draws} == set(range(3, 9))
    assert {d.topology for d in draws if d.topology.startswith("grid")} == {
        "grid-2x2",
        "grid-2x3",
        "grid-2x4",
    }
    assert any(cmd.swap for d in draws for cmd in d.commands)
    assert any(len(d.commands) >= 2 for d in draws)
    assert any(cmd.stretch > 1.0 for d in draws for cmd in d.commands)
    gaps = [b.at - a.at for d in draws for a, b in zip(d.commands, d.commands[1:], strict=False)]
    assert min(gaps) < 1.0  # a command before the previous one settled


def test_the_weights_change_only_the_family(campaign: Scenario) -> None:
    data = families_raw()
    data["campaign"]["families"]["weights"] = {"process-kill": 1}
    only = parse_scenario(data)
    for index in range(20):
        a, b = draw_family(campaign, 4, index), draw_family(only, 4, index)
        assert b.family == "process-kill"
        assert (a.vehicles, a.edges, a.margin, a.commands, a.delay_steps) == (
            b.vehicles,
            b.edges,
            b.margin,
            b.commands,
            b.delay_steps,
        )


def test_different_seeds_draw_differently(campaign: Scenario) -> None:
    assert [draw_family(campaign, 1, i) for i in range(5)] != [
        draw_family(campaign, 2, i) for i in range(5)
    ]


def test_negative_seed_or_index_and_a_triangle_campaign_are_refused(campaign: Scenario) -> None:
    with pytest.raises(ValueError):
        draw_family(campaign, -1, 0)
    triangle = load_scenario(FAMILIES_TOML.parent / "campaign_triangle.toml")
    with pytest.raises(ScenarioError) as info:
        draw_family(triangle, 1, 0)
    assert info.value.path == "campaign.families"
