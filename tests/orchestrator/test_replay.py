"""``fleet replay`` (orchestrator/replay.py, replay_screen.py): a run folder played into the
dashboard state gives what the run's own rows give, at every step and after any seek; the
replay clock's keys; the command off a terminal."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.scenario import load_scenario
from orchestrator.cli import main
from orchestrator.fleet_state import FleetState
from orchestrator.replay import Replay
from orchestrator.replay_screen import SEEK_S, ReplayClock
from orchestrator.results import write_run
from orchestrator.run_folder import write_run_inputs
from orchestrator.sim import RunRecord, run_sim

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunRecord, Path]:
    text = (ROOT / "scenarios" / "paper_triangle.toml").read_text(encoding="utf-8")
    path = tmp_path_factory.mktemp("replay") / "short.toml"
    path.write_text(text.replace("duration = 12.0", "duration = 4.0", 1), encoding="utf-8")
    record = run_sim(load_scenario(path))
    out = path.parent / "run"
    write_run(record, out)
    write_run_inputs(record, out)
    return record, out


def _r(value: object) -> object:
    """Floats to 4 decimals (the run folder keeps 6), tuples element-wise."""
    if isinstance(value, float):
        return round(value, 4)
    if isinstance(value, tuple):
        return tuple(_r(v) for v in value)
    return value


def _view(state: FleetState) -> tuple[object, ...]:
    vehicles = tuple(
        (
            v.vid,
            v.mode,
            _r(v.position),
            None if v.telemetry is None else v.telemetry.faulty_neighbours,
            None if v.telemetry is None else v.telemetry.lost_neighbours,
        )
        for v in state.vehicles.values()
    )
    pairs = tuple((p.key, _r(p.distance), _r(p.min_distance)) for p in state.pairs.values())
    return (state.step, _r(state.min_distance), state.min_pair, vehicles, pairs)


def _fed(record: RunRecord, k: int) -> FleetState:
    """The state the run's own telemetry messages give after step ``k``."""
    state = FleetState.from_scenario(record.scenario)
    for row in sorted(
        (r for r in record.telemetry if r.step <= k), key=lambda r: (r.step, r.sender)
    ):
        state.on_telemetry(row)
    return state


def test_the_replayed_state_is_the_run_s(flown: tuple[RunRecord, Path]) -> None:
    record, out = flown
    replay = Replay.from_folder(out)
    assert len(replay.steps) == record.scenario.steps and replay.events
    for k in (0, 9, 10, 11, 25, len(replay.steps) - 1):
        state = replay.state_at(k)
        assert _view(state) == _view(_fed(record, k)), k
        logged = [(e.t, e.kind) for e in state.events if e.kind in {"fail_fast", "restore_fast"}]
        due = [(float(e["t"]), e["kind"]) for e in replay.events if float(e["t"]) <= k * 0.1 + 1e-9]
        assert logged == [d for d in due if d[1] in {"fail_fast", "restore_fast"}], k
    assert any(e.kind == "fail_fast" for e in replay.state_at(39).events)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(0, 39), min_size=1, max_size=6))
def test_playing_forward_equals_a_fresh_state_at_every_seek(
    flown: tuple[RunRecord, Path], stops: list[int]
) -> None:
    _, out = flown
    replay = Replay.from_folder(out)
    state, done = replay.state_at(0), 0
    for k in stops:
        if k < done:
            state = replay.state_at(k)
        else:
            replay.advance(state, done, k)
        done = k
        fresh = replay.state_at(k)
        assert _view(state) == _view(fresh)
        assert [(e.t, e.kind) for e in state.events] == [(e.t, e.kind) for e in fresh.events]


def test_the_replay_clock_runs_pauses_and_seeks() -> None:
    clock = ReplayClock(duration=4.0, speed=2.0, wall=100.0)
    assert clock.tick(100.5) == pytest.approx(1.0)
    assert clock.key(" ") and clock.paused
    assert clock.tick(110.0) == pytest.approx(1.0)  # paused: no time passes
    assert clock.key(".") and clock.t == pytest.approx(1.0 + SEEK_S)
    assert clock.key(",") and clock.key(",") and clock.t == 0.0  # not below the start
    assert clock.key(" ") and not clock.paused
    assert clock.tick(120.0) == 4.0 and clock.ended  # not beyond the end
    assert clock.key("0") and clock.t == 0.0
    assert clock.key("x")  # other keys do nothing
    assert not clock.key("q")


def test_replay_off_a_terminal_prints_the_last_frame(
    flown: tuple[RunRecord, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    _, out = flown
    assert main(["replay", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "t = " in printed and "events" in printed
    assert main(["replay", str(tmp_path)]) == 2
    assert "no scenario.toml" in capsys.readouterr().err
