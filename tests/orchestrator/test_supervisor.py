"""Tests of the process supervisor: the escalation logic on a fake clock and fake processes
(fast, deterministic), then the real thing with real child processes (``sys.executable -c``).

Every real test goes through the ``sup`` fixture, whose teardown SIGKILLs and reaps whatever a
failing test left behind and then proves that no spawned PID survives.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from orchestrator.supervisor import (
    DEFAULT_POLL_INTERVAL,
    Ending,
    ExitEvent,
    ProcessSpec,
    StopReport,
    Supervisor,
    pid_alive,
)
from tests.helpers import wait_until

# --------------------------------------------------------------------------- fakes


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0
        self.sleeps.append(seconds)
        self.now += seconds


class FakeProc:
    """A Popen-like child on the fake clock.

    ``exits_at``: clock time at which it exits by itself with ``code``; ``on_term``: "die"
    (killed by SIGTERM, -15), "exit0" (handles SIGTERM, exits 0) or "ignore".
    """

    def __init__(
        self,
        clock: FakeClock,
        pid: int,
        exits_at: float | None = None,
        code: int = 0,
        on_term: str = "die",
    ) -> None:
        self.clock = clock
        self.pid = pid
        self.exits_at = exits_at
        self.code = code
        self.on_term = on_term
        self.returncode: int | None = None
        self.signals: list[tuple[int, float]] = []
        self.kwargs: dict[str, Any] = {}

    def poll(self) -> int | None:
        if self.returncode is None and self.exits_at is not None and self.clock() >= self.exits_at:
            self.returncode = self.code
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        rc = self.poll()
        assert rc is not None, "blocking wait on a fake that never exits"
        return rc

    def deliver(self, sig: int) -> None:
        assert self.returncode is None, "signal sent to a reaped child"
        self.signals.append((sig, self.clock()))
        if sig == signal.SIGKILL:
            self.exits_at, self.code = self.clock(), -signal.SIGKILL
        elif sig == signal.SIGTERM and self.on_term != "ignore":
            code = -signal.SIGTERM if self.on_term == "die" else 0
            self.exits_at, self.code = self.clock(), code


class FakeWorld:
    """Supervisor wired to fake processes: ``plan(exits_at=..., on_term=...)`` before each
    spawn describes the next child."""

    def __init__(self, tmp_path: Path) -> None:
        self.clock = FakeClock()
        self.procs: dict[int, FakeProc] = {}
        self._plans: list[dict[str, Any]] = []
        self.sup = Supervisor(
            self.clock,
            self.clock.sleep,
            tmp_path / "logs",
            popen=self._popen,
            killpg=self._killpg,
        )

    def plan(self, **behaviour: Any) -> None:
        self._plans.append(behaviour)

    def spawn(self, key: int, **behaviour: Any) -> FakeProc:
        self.plan(**behaviour)
        pid = self.sup.spawn(key, ProcessSpec(f"v{key}", ["vehicle", str(key)]))
        return self.procs[pid]

    def _popen(self, argv: list[str], **kwargs: Any) -> FakeProc:
        proc = FakeProc(self.clock, 1000 + len(self.procs), **self._plans.pop(0))
        proc.kwargs = {"argv": argv, **kwargs}
        self.procs[proc.pid] = proc
        return proc

    def _killpg(self, pgid: int, sig: int) -> None:
        proc = self.procs.get(pgid)
        if proc is None:
            raise ProcessLookupError(pgid)
        proc.deliver(sig)


@pytest.fixture
def world(tmp_path: Path) -> FakeWorld:
    return FakeWorld(tmp_path)


# --------------------------------------------------------------------------- fake: escalation


def test_popen_gets_exec_semantics_and_no_pipes(world: FakeWorld) -> None:
    proc = world.spawn(1)
    kw = proc.kwargs
    assert kw["argv"] == ["vehicle", "1"]
    assert "preexec_fn" not in kw
    assert kw["start_new_session"] is True
    assert kw["stdin"] is subprocess.DEVNULL
    assert kw["stderr"] is subprocess.STDOUT
    assert kw["stdout"].name == str(world.sup.log_path(1))
    assert kw["env"] is None


def test_env_is_laid_over_the_inherited_environment(world: FakeWorld) -> None:
    world.plan()
    pid = world.sup.spawn(1, ProcessSpec("v", ["x"], env={"FLEET_TEST_VAR": "42"}))
    env = world.procs[pid].kwargs["env"]
    assert env["FLEET_TEST_VAR"] == "42"
    assert env["PATH"] == os.environ["PATH"]


def test_children_exiting_in_grace_period_get_no_signal(world: FakeWorld) -> None:
    t0 = world.clock.now
    a = world.spawn(1, exits_at=t0 + 0.5)
    b = world.spawn(2, exits_at=t0 + 1.0, code=3)
    hook_calls: list[float] = []
    report = world.sup.stop_all(grace=3.0, before_term=lambda: hook_calls.append(world.clock()))
    assert hook_calls == [t0]
    assert report.exited == [1, 2] and report.terminated == [] and report.killed == []
    assert report.returncodes == {1: 0, 2: 3}
    assert a.signals == [] and b.signals == []
    assert world.clock.now < t0 + 1.0 + 2 * DEFAULT_POLL_INTERVAL  # returned early
    assert all(0 < s <= DEFAULT_POLL_INTERVAL for s in world.clock.sleeps)


def test_escalation_order_and_timing(world: FakeWorld) -> None:
    t0 = world.clock.now
    polite = world.spawn(1, exits_at=t0 + 1.0)
    termed = world.spawn(2)  # dies on SIGTERM
    graceful = world.spawn(3, on_term="exit0")
    stubborn = world.spawn(4, on_term="ignore")
    report = world.sup.stop_all(grace=3.0, term_grace=2.0)

    assert polite.signals == []
    for proc in (termed, graceful, stubborn):
        sig, at = proc.signals[0]
        assert sig == signal.SIGTERM and t0 + 3.0 <= at < t0 + 3.0 + 1e-9
    assert [s for s, _ in termed.signals] == [signal.SIGTERM]
    sig, at = stubborn.signals[1]
    assert sig == signal.SIGKILL and t0 + 5.0 <= at < t0 + 5.0 + 1e-9

    assert report.exited == [1] and report.terminated == [2, 3] and report.killed == [4]
    assert report.returncodes == {1: 0, 2: -15, 3: 0, 4: -9}
    assert report.outcomes[4].ending is Ending.KILLED and report.outcomes[4].pid == stubborn.pid
    assert all(0 < s <= DEFAULT_POLL_INTERVAL for s in world.clock.sleeps)


def test_zero_grace_goes_straight_to_sigterm(world: FakeWorld) -> None:
    proc = world.spawn(1)
    report = world.sup.stop_all(grace=0, term_grace=0)
    assert proc.signals == [(signal.SIGTERM, world.clock.now)]
    assert report.terminated == [1]


def test_stop_all_is_idempotent_and_closes(world: FakeWorld) -> None:
    proc = world.spawn(1, on_term="ignore")
    calls: list[int] = []
    first = world.sup.stop_all(grace=0.1, term_grace=0.1, before_term=lambda: calls.append(1))
    n_signals = len(proc.signals)
    second = world.sup.stop_all(before_term=lambda: calls.append(2))
    assert second is first and calls == [1] and len(proc.signals) == n_signals
    assert first.killed == [1]
    with pytest.raises(RuntimeError):
        world.spawn(2)
    assert world.sup.poll() == []


def test_failing_hook_still_stops_everything_then_reraises(world: FakeWorld) -> None:
    t0 = world.clock.now
    proc = world.spawn(1, on_term="ignore")

    def hook() -> None:
        raise ConnectionError("bus down")

    with pytest.raises(ConnectionError):
        world.sup.stop_all(grace=3.0, term_grace=1.0, before_term=hook)
    assert proc.signals[0] == (signal.SIGTERM, t0)  # grace skipped: nobody was told to stop
    assert proc.poll() == -9
    report = world.sup.stop_all()
    assert report.killed == [1]


def test_interrupted_wait_kills_and_reaps(world: FakeWorld) -> None:
    proc = world.spawn(1)

    def hook() -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        world.sup.stop_all(before_term=hook)
    assert [s for s, _ in proc.signals] == [signal.SIGKILL]
    assert world.sup.stop_all().killed == [1]


def test_context_manager_stops(world: FakeWorld) -> None:
    with world.sup as sup:
        proc = world.spawn(1)
        assert sup.running() == {1: proc.pid}
    assert proc.poll() == -15
    assert world.sup.running() == {}


def test_poll_reports_each_exit_once(world: FakeWorld) -> None:
    t0 = world.clock.now
    world.spawn(1, exits_at=t0 + 1.0, code=7)
    world.spawn(2)
    assert world.sup.poll() == []
    world.clock.now = t0 + 1.5
    assert world.sup.running() == {2: world.sup.pid(2)}  # reaps key 1 without reporting it
    events = world.sup.poll()
    assert events == [ExitEvent(1, "v1", world.sup.pid(1), 7, t0 + 1.5)]
    assert world.sup.poll() == []
    report = world.sup.stop_all()
    assert list(report.outcomes) == [2]  # key 1 was already reported by poll


def test_exit_reported_in_stop_report_when_not_polled(world: FakeWorld) -> None:
    t0 = world.clock.now
    world.spawn(1, exits_at=t0, code=5)
    report = world.sup.stop_all()
    assert report.exited == [1] and report.returncodes == {1: 5}
    assert world.sup.poll() == []


def test_respawn_keeps_the_unpolled_exit(world: FakeWorld) -> None:
    t0 = world.clock.now
    first = world.spawn(1, exits_at=t0, code=2)
    second = world.spawn(1)
    assert world.sup.pid(1) == second.pid
    assert world.sup.poll() == [ExitEvent(1, "v1", first.pid, 2, t0)]
    assert world.sup.poll() == []


def test_spawn_live_key_raises(world: FakeWorld) -> None:
    world.spawn(1)
    with pytest.raises(ValueError, match="still running"):
        world.spawn(1)


def test_signal_to_gone_child_is_ignored(world: FakeWorld) -> None:
    proc = world.spawn(1)
    world.sup.signal(1, signal.SIGSTOP)
    assert proc.signals[-1][0] == signal.SIGSTOP
    del world.procs[proc.pid]  # killpg now raises ProcessLookupError
    world.sup.kill(1)
    world.procs[proc.pid] = proc
    proc.deliver(signal.SIGKILL)
    world.sup.kill(1)  # reaped: no signal sent at all
    assert [s for s, _ in proc.signals] == [signal.SIGSTOP, signal.SIGKILL]


def test_argument_validation(world: FakeWorld) -> None:
    with pytest.raises(ValueError):
        world.sup.spawn(1, ProcessSpec("empty", []))
    with pytest.raises(ValueError):
        world.sup.stop_all(grace=-1)
    with pytest.raises(KeyError):
        world.sup.pid(9)
    with pytest.raises(ValueError):
        pid_alive(0)


# --------------------------------------------------------------------------- real processes


def py(code: str, name: str = "child", env: dict[str, str] | None = None) -> ProcessSpec:
    return ProcessSpec(name, [sys.executable, "-c", code], env)


SLEEPER = "import time; time.sleep(60)"


class Tracked(Supervisor):
    """Supervisor that remembers every PID it spawned, for the no-orphan proof."""

    def __init__(self, log_dir: Path) -> None:
        super().__init__(log_dir=log_dir)
        self.spawned: list[int] = []

    def spawn(self, key: int, spec: ProcessSpec) -> int:
        pid = super().spawn(key, spec)
        self.spawned.append(pid)
        return pid


def assert_gone(pids: list[int]) -> None:
    for pid in pids:
        assert not pid_alive(pid), f"pid {pid} survived"
        with pytest.raises(ChildProcessError):  # reaped: not even a zombie child left
            os.waitpid(pid, os.WNOHANG)


@pytest.fixture
def sup(tmp_path: Path) -> Iterator[Tracked]:
    supervisor = Tracked(tmp_path / "logs")
    try:
        yield supervisor
    finally:
        supervisor.stop_all(grace=0, term_grace=0.5)
        assert_gone(supervisor.spawned)


def collect(s: Supervisor, n: int, timeout: float = 15.0) -> list[ExitEvent]:
    events: list[ExitEvent] = []

    def got() -> bool:
        events.extend(s.poll())
        return len(events) >= n

    wait_until(got, timeout=timeout, interval=0.01, message=f"{n} exit(s)")
    return events


@pytest.mark.integration
def test_normal_exit_reported_once_with_its_code(sup: Tracked) -> None:
    pid = sup.spawn(1, py("import sys; sys.exit(3)", "three"))
    (event,) = collect(sup, 1)
    assert (event.key, event.name, event.pid, event.returncode) == (1, "three", pid, 3)
    assert event.signal is None
    assert sup.poll() == [] and sup.poll() == []
    assert sup.running() == {}
    assert_gone([pid])
    assert sup.stop_all().outcomes == {}


@pytest.mark.integration
def test_sigkill_reported_as_minus_nine(sup: Tracked) -> None:
    pid = sup.spawn(1, py(SLEEPER))
    assert sup.running() == {1: pid} and pid_alive(pid)
    sup.kill(1)
    (event,) = collect(sup, 1)
    assert event.returncode == -9 and event.signal == signal.SIGKILL
    assert_gone([pid])


@pytest.mark.integration
def test_sigstop_and_sigcont(sup: Tracked) -> None:
    pid = sup.spawn(1, py(SLEEPER))

    def state() -> str:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]

    sup.signal(1, signal.SIGSTOP)
    wait_until(lambda: state() == "T", timeout=10, interval=0.01, message="stopped")
    assert pid_alive(pid)
    sup.signal(1, signal.SIGCONT)
    wait_until(lambda: state() != "T", timeout=10, interval=0.01, message="continued")


@pytest.mark.integration
def test_own_session_and_process_group(sup: Tracked) -> None:
    pid = sup.spawn(1, py(SLEEPER))
    assert os.getsid(pid) == pid
    assert os.getpgid(pid) == pid
    assert os.getsid(pid) != os.getsid(0)


@pytest.mark.integration
def test_output_and_env_go_to_the_log_and_stdin_is_devnull(sup: Tracked) -> None:
    code = (
        "import os, sys\n"
        "print('out', os.environ['FLEET_TEST_VAR'], flush=True)\n"
        "print('err', file=sys.stderr, flush=True)\n"
        "print('stdin', repr(sys.stdin.read()))\n"
    )
    sup.spawn(4, py(code, "vehicle 4", env={"FLEET_TEST_VAR": "hello"}))
    (event,) = collect(sup, 1)
    assert event.returncode == 0
    log = sup.log_path(4)
    assert log.parent == sup.log_dir and log.name == "4-vehicle_4.log"
    lines = log.read_text().splitlines()
    assert lines == ["out hello", "err", "stdin ''"]


@pytest.mark.integration
def test_spawning_a_live_key_twice_raises(sup: Tracked) -> None:
    sup.spawn(1, py(SLEEPER))
    with pytest.raises(ValueError, match="still running"):
        sup.spawn(1, py(SLEEPER))
    sup.kill(1)
    collect(sup, 1)
    pid = sup.spawn(1, py("pass"))  # the key is free again once its process has exited
    assert collect(sup, 1)[0].pid == pid


@pytest.mark.integration
def test_stop_all_children_exit_by_themselves_after_hook(sup: Tracked, tmp_path: Path) -> None:
    stop_file = tmp_path / "stop"
    watcher = (
        "import os, time\n"
        f"while not os.path.exists({str(stop_file)!r}): time.sleep(0.01)\n"
        "raise SystemExit(0)\n"
    )
    pids = [sup.spawn(k, py(watcher, f"v{k}")) for k in (1, 2)]
    report = sup.stop_all(grace=15.0, term_grace=1.0, before_term=stop_file.touch)
    assert report.exited == [1, 2], report
    assert report.returncodes == {1: 0, 2: 0}
    assert_gone(pids)


@pytest.mark.integration
def test_escalation_with_real_processes(sup: Tracked, tmp_path: Path) -> None:
    ready = tmp_path / "ready"
    stubborn = (
        "import pathlib, signal, time\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        f"pathlib.Path({str(ready)!r}).touch()\n"
        "time.sleep(60)\n"
    )
    pids = [sup.spawn(1, py(SLEEPER, "sleeper")), sup.spawn(2, py(stubborn, "stubborn"))]
    wait_until(ready.exists, timeout=15, interval=0.01, message="SIGTERM ignored")
    report = sup.stop_all(grace=0.1, term_grace=3.0)
    assert report.terminated == [1] and report.killed == [2], report
    assert report.returncodes == {1: -signal.SIGTERM, 2: -signal.SIGKILL}
    assert_gone(pids)  # the no-orphan proof
    assert sup.stop_all() is report
    assert sup.running() == {} and sup.poll() == []


@pytest.mark.integration
def test_context_manager_reaps_everything(tmp_path: Path) -> None:
    with Tracked(tmp_path) as s:
        pids = [s.spawn(k, py(SLEEPER)) for k in range(3)]
        assert set(s.running()) == {0, 1, 2}
    assert_gone(pids)


def test_stop_report_default_is_empty() -> None:
    report = StopReport()
    assert report.exited == report.terminated == report.killed == []
    assert report.returncodes == {}
