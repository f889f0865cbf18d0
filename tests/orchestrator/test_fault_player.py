"""Tests for the fault-script player (orchestrator/fault_player.py): played step by step (the
sim's use) or by time (the live runner's use), every scripted event comes out once, in script
order, on the step or at the first time it is due; and its bus commands."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from agents.scenario import (
    TIME_EPS,
    FaultEvent,
    ProcessAction,
    ProcessFault,
    Scenario,
    load_scenario,
)
from bus.messages import Channel, FaultAction, FaultCmd, HangCmd
from orchestrator.fault_player import (
    ChannelChange,
    FaultPlayer,
    FaultStep,
    ProcessChange,
    channel_command,
    hang_command,
)

PAPER = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "paper_triangle.toml")
DURATION = PAPER.timing.duration

Script = tuple[tuple[FaultEvent, ...], tuple[ProcessFault, ...]]


def _times(grid: bool) -> st.SearchStrategy[float]:
    """Script times in [0, duration]: any float, or whole milliseconds."""
    if grid:
        return st.integers(0, round(DURATION * 1000)).map(lambda ms: ms / 1000)
    return st.floats(0.0, DURATION)


@st.composite
def scripts(draw: st.DrawFn, grid: bool = False) -> Script:
    """A random fault script of the paper's fleet, sorted by time like the loader's."""
    vehicles = st.sampled_from(PAPER.vehicle_ids)
    channel = draw(
        st.lists(
            st.builds(
                FaultEvent,
                at=_times(grid),
                vehicle=vehicles,
                channel=st.sampled_from(Channel),
                action=st.sampled_from(FaultAction),
                latency=st.none() | st.floats(0.0, 1.0),
                loss=st.none() | st.floats(0.0, 0.9),
            ),
            max_size=12,
        )
    )
    process = draw(
        st.lists(
            st.builds(
                ProcessFault,
                at=_times(grid),
                vehicle=vehicles,
                action=st.sampled_from(ProcessAction),
            ),
            max_size=12,
        )
    )
    return (
        tuple(sorted(channel, key=lambda ev: ev.at)),
        tuple(sorted(process, key=lambda ev: ev.at)),
    )


def _scenario(script: Script) -> Scenario:
    return dataclasses.replace(PAPER, faults=script[0], process_faults=script[1])


def _expected(script: Script) -> tuple[list[ChannelChange], list[ProcessChange]]:
    """The script's events as the player's actions, in script order."""
    channel = [
        ChannelChange(ev.at, ev.vehicle, ev.channel, ev.action, ev.latency, ev.loss)
        for ev in script[0]
    ]
    process = [ProcessChange(ev.at, ev.vehicle, ev.action) for ev in script[1]]
    return channel, process


def _by_kind(calls: list[list[FaultStep]]) -> tuple[list[ChannelChange], list[ProcessChange]]:
    """All actions handed out over ``calls``, channel and process actions apart, in order;
    each call must hand out its channel actions before its process actions."""
    channel: list[ChannelChange] = []
    process: list[ProcessChange] = []
    for actions in calls:
        kinds = [isinstance(a, ProcessChange) for a in actions]
        assert kinds == sorted(kinds)  # channel actions first
        channel += [a for a in actions if isinstance(a, ChannelChange)]
        process += [a for a in actions if isinstance(a, ProcessChange)]
    return channel, process


@given(scripts())
def test_played_step_by_step_every_event_once_in_order(script: Script) -> None:
    sc = _scenario(script)
    player = FaultPlayer.of(sc)
    calls = [player.at_step(k) for k in range(sc.steps)]
    for k, actions in enumerate(calls):
        assert all(sc.first_step_at(a.at) == k for a in actions)  # on its first step
    late = sum(sc.first_step_at(ev.at) >= sc.steps for ev in (*script[0], *script[1]))
    assert player.pending == late  # scripted at the very end: after the last step
    calls.append(player.at_step(sc.steps))
    assert _by_kind(calls) == _expected(script)
    assert player.pending == 0 and player.at_step(sc.steps + 1) == []


@given(scripts(), st.lists(st.floats(-1.0, DURATION + 1.0), max_size=30))
def test_played_by_time_every_event_once_in_order(script: Script, ticks: list[float]) -> None:
    player = FaultPlayer.of(_scenario(script))
    times = [*sorted(ticks), DURATION + 1.0]
    calls = [player.at_time(t) for t in times]
    for n, actions in enumerate(calls):
        for a in actions:
            assert a.at <= times[n] + TIME_EPS  # due
            assert n == 0 or a.at > times[n - 1] + TIME_EPS  # and not due at the call before
    assert _by_kind(calls) == _expected(script)
    assert player.pending == 0 and player.at_time(DURATION + 2.0) == []


@given(scripts(grid=True))
def test_sim_and_live_use_hand_out_the_same(script: Script) -> None:
    """Script times on whole milliseconds: the live runner polling at the step times gets
    what the sim gets on each step."""
    sc = _scenario(script)
    by_step, by_time = FaultPlayer.of(sc), FaultPlayer.of(sc)
    for k in range(sc.steps + 1):
        assert by_step.at_step(k) == by_time.at_time(k * sc.timing.dt)
    assert by_step.pending == by_time.pending == 0


def test_channel_command() -> None:
    degrade = FaultEvent(2.0, 3, Channel.SLOW, FaultAction.DEGRADE, latency=0.3, loss=0.1)
    fail = FaultEvent(1.0, 2, Channel.FAST, FaultAction.FAIL)
    ordered = FaultPlayer.of(dataclasses.replace(PAPER, faults=(fail, degrade))).at_time(DURATION)
    assert [channel_command(a) for a in ordered if isinstance(a, ChannelChange)] == [
        FaultCmd(vehicle=2, channel=Channel.FAST, action=FaultAction.FAIL),
        FaultCmd(
            vehicle=3, channel=Channel.SLOW, action=FaultAction.DEGRADE, latency=0.3, loss=0.1
        ),
    ]
    change = ChannelChange(0.5, 1, Channel.SLOW, FaultAction.RESTORE)
    assert channel_command(change, "r1") == FaultCmd(
        1, Channel.SLOW, FaultAction.RESTORE, run_id="r1"
    )
    assert hang_command(3, "r1") == HangCmd(3, "r1")


def test_event_kinds() -> None:
    assert ChannelChange(1.0, 2, Channel.FAST, FaultAction.FAIL).kind == "fail_fast"
    assert ChannelChange(1.0, 2, Channel.SLOW, FaultAction.DEGRADE).kind == "degrade_slow"
    assert ProcessChange(1.0, 2, ProcessAction.RESTART).kind == "restart"
