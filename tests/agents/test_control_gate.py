"""The vehicle's control filter: its own run id only, and only a plausible start epoch."""

from __future__ import annotations

import pytest

from agents.__main__ import parse_args
from agents.control_gate import MAX_START_AHEAD_S, ControlGate, start_plausible
from bus.codec import decode, encode
from bus.messages import Channel, FaultAction, FaultCmd, HangCmd, StartMsg, StopMsg
from orchestrator.live_loop import START_LEAD_S

PERIOD = 0.1  # wall s per step
NOW = 1.7e9  # wall s


def test_commands_of_the_run_are_obeyed_others_counted() -> None:
    gate = ControlGate("run-a", PERIOD)
    own = [
        StopMsg("end", "run-a"),
        FaultCmd(1, Channel.FAST, FaultAction.FAIL, run_id="run-a"),
        HangCmd(1, "run-a"),
    ]
    forged = [
        StopMsg("end of scenario", "run-b"),
        StopMsg("end of scenario"),  # no run id at all
        FaultCmd(1, Channel.SLOW, FaultAction.FAIL, run_id="RUN-A"),
        HangCmd(1, "run-a "),
        StartMsg(NOW + START_LEAD_S, "run-b"),
    ]
    # what the vehicle sees went through the wire format
    assert all(gate.admit(decode(encode(m))) for m in own)  # type: ignore[arg-type]
    assert not any(gate.admit(decode(encode(m))) for m in forged)  # type: ignore[arg-type]
    assert gate.counters() == {"ctl_foreign": len(forged)}


def test_the_orchestrators_start_is_plausible() -> None:
    assert START_LEAD_S < MAX_START_AHEAD_S
    gate = ControlGate("r", PERIOD)
    assert gate.admit_start(StartMsg(NOW + START_LEAD_S, "r"), NOW)
    assert gate.admit_start(StartMsg(NOW - PERIOD, "r"), NOW)  # one step late still starts
    assert gate.counters() == {}


@pytest.mark.parametrize("offset", [3600.0, MAX_START_AHEAD_S + 0.01, -2 * PERIOD, -NOW])
def test_an_implausible_start_is_refused_and_counted(offset: float) -> None:
    gate = ControlGate("r", PERIOD)
    assert not gate.admit_start(StartMsg(NOW + offset, "r"), NOW)
    assert gate.counters() == {"ctl_implausible_start": 1}
    # and the vehicle still takes the plausible one that follows
    assert gate.admit_start(StartMsg(NOW + START_LEAD_S, "r"), NOW)


def test_a_forged_start_of_another_run_is_foreign_not_implausible() -> None:
    gate = ControlGate("r", PERIOD)
    assert not gate.admit_start(StartMsg(NOW + 3600.0, "x"), NOW)
    assert gate.counters() == {"ctl_foreign": 1}


def test_plausibility_bounds() -> None:
    assert start_plausible(NOW + MAX_START_AHEAD_S, NOW, PERIOD)
    assert not start_plausible(NOW + MAX_START_AHEAD_S + 1e-3, NOW, PERIOD)
    assert start_plausible(NOW - PERIOD, NOW, PERIOD)
    assert not start_plausible(NOW - PERIOD - 1e-3, NOW, PERIOD)


BASE = ["s.toml", "--vehicle", "1", "--connect", "tcp/127.0.0.1:7447", "--namespace", "n"]


def test_the_vehicle_needs_a_run_id(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        parse_args(BASE)
    assert "--run-id" in capsys.readouterr().err
    opts = parse_args([*BASE, "--run-id", "abc", "--epoch", "1700000000.5"])
    assert (opts.run_id, opts.epoch) == ("abc", 1700000000.5)
    assert parse_args([*BASE, "--run-id", "abc"]).epoch is None


@pytest.mark.parametrize("bad", ["nan", "inf", "-1"])
def test_the_vehicle_refuses_a_bad_epoch(bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        parse_args([*BASE, "--run-id", "abc", "--epoch", bad])
    assert "--epoch" in capsys.readouterr().err
