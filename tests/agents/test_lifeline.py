"""agents/lifeline.py: the verdict as a pure function, then the watcher in real processes.

The process tests build a three-generation family, so that the orphan's exit code can be read:
a *grandparent* that is a child subreaper (``PR_SET_CHILD_SUBREAPER``: orphans of its
descendants are reparented to it, and it reaps them), a *parent*, and the *child* that runs a
:class:`Lifeline` watching that parent. The test kills the parent with SIGKILL, as a kill -9 of
the orchestrator does, and the grandparent prints the orphan's exit code.
"""

from __future__ import annotations

import os
import re
import signal
import sys
import textwrap

import pytest

from agents.lifeline import EXIT_OK, EXIT_ORPHANED, classify
from tests.integration.procs import Proc, ProcessTracker

# ------------------------------------------------------------------ the verdict


def test_a_changed_parent_pid_is_an_orphaning() -> None:
    assert classify(None, 1, 4242, ignore_sigterm=False) == ("parent died", EXIT_ORPHANED)


def test_the_parent_death_signal_counts_as_an_orphaning_not_a_stop() -> None:
    # PR_SET_PDEATHSIG sends SIGTERM after the reparenting: the pid has changed by then
    verdict = classify(signal.SIGTERM, 1, 4242, ignore_sigterm=False)
    assert verdict == ("parent died", EXIT_ORPHANED)


def test_an_orphaning_is_not_ignored_by_a_stubborn_process() -> None:
    verdict = classify(signal.SIGTERM, 1, 4242, ignore_sigterm=True)
    assert verdict == ("parent died", EXIT_ORPHANED)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_with_the_parent_alive_is_an_orderly_stop(signum: signal.Signals) -> None:
    verdict = classify(signum, 4242, 4242, ignore_sigterm=False)
    assert verdict == (f"signal {signum.name}", EXIT_OK)


def test_a_stubborn_process_ignores_sigterm_not_sigint() -> None:
    assert classify(signal.SIGTERM, 4242, 4242, ignore_sigterm=True) is None
    assert classify(signal.SIGINT, 4242, 4242, ignore_sigterm=True) == ("signal SIGINT", EXIT_OK)


def test_nothing_happened_is_no_verdict() -> None:
    assert classify(None, 4242, 4242, ignore_sigterm=False) is None
    assert classify(None, 4242, None, ignore_sigterm=False) is None


# ------------------------------------------------------------------ real processes

_CHILD = textwrap.dedent(
    """
    import sys, threading
    from agents.lifeline import Lifeline
    parent_pid, mode = int(sys.argv[1]), sys.argv[2]
    stopped, codes = threading.Event(), []
    def request(reason, code):
        print(f"stop: {reason} {code}", flush=True)
        codes.append(code)
        stopped.set()
    line = Lifeline(request, parent_pid, ignore_sigterm=mode == "stubborn", grace_s=1.0)
    assert line.start()
    print("ready", flush=True)
    if mode == "wedged":
        threading.Event().wait()  # a shutdown that never ends
    stopped.wait()
    line.close()
    sys.exit(codes[0])
    """
)
_PARENT = textwrap.dedent(
    """
    import os, subprocess, sys, time
    child = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(os.getpid()), sys.argv[2]])
    print(f"child {child.pid}", flush=True)
    time.sleep(600)
    """
)
_GRANDPARENT = textwrap.dedent(
    """
    import ctypes, os, subprocess, sys
    ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
    parent = subprocess.Popen([sys.executable, "-c", *sys.argv[1:]])
    print(f"parent {parent.pid}", flush=True)
    parent.wait()
    pid, status = os.wait()  # the orphan, now ours
    print(f"orphan {pid} exit {os.waitstatus_to_exitcode(status)}", flush=True)
    """
)
DEADLINE_S = 60.0  # generous: the defined behaviour is within POLL_S (+ 1 s of grace)

linux_only = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="PR_SET_CHILD_SUBREAPER is Linux's"
)


def _family(tracker: ProcessTracker, mode: str) -> tuple[Proc, int, int]:
    """The grandparent's :class:`Proc` (its output merges all three), the parent's and the
    child's pid, once the child's lifeline is watching."""
    grandparent = tracker.spawn([sys.executable, "-c", _GRANDPARENT, _PARENT, _CHILD, mode])
    parent = _pid_after(grandparent, "parent")
    child = _pid_after(grandparent, "child")
    tracker.adopt(parent)
    tracker.adopt(child)
    grandparent.wait_line(lambda line: line == "ready", DEADLINE_S, "the child's lifeline")
    return grandparent, parent, child


def _pid_after(proc: Proc, word: str) -> int:
    pattern = re.compile(rf"{word} (\d+)$")
    match = proc.wait_line(pattern.match, DEADLINE_S, f"the {word}'s pid")
    return int(match.group(1))


def _orphan_exit(grandparent: Proc, child: int) -> int:
    pattern = re.compile(rf"orphan {child} exit (-?\d+)$")
    match = grandparent.wait_line(pattern.match, DEADLINE_S, "the orphan's exit")
    assert grandparent.wait_exit(DEADLINE_S) == 0, grandparent.output()
    return int(match.group(1))


@pytest.mark.integration
@linux_only
class TestInRealProcesses:
    """The family of processes above; the test kills the parent or signals the child."""

    def test_an_orphan_stops_in_order_when_its_parent_is_killed(
        self, tracker: ProcessTracker
    ) -> None:
        grandparent, parent, child = _family(tracker, "orderly")
        os.kill(parent, signal.SIGKILL)
        assert _orphan_exit(grandparent, child) == EXIT_ORPHANED, grandparent.output()
        assert f"stop: parent died {EXIT_ORPHANED}" in grandparent.lines(), grandparent.output()

    def test_a_wedged_orphan_is_ended_by_its_watchdog_with_every_threads_traceback(
        self, tracker: ProcessTracker
    ) -> None:
        grandparent, parent, child = _family(tracker, "wedged")
        os.kill(parent, signal.SIGKILL)
        # faulthandler's exit code, after the stop was asked for and the grace ran out
        assert _orphan_exit(grandparent, child) == 1, grandparent.output()
        out = grandparent.output()
        assert f"stop: parent died {EXIT_ORPHANED}" in out
        assert "Timeout (0:00:01)!" in out, out
        assert "most recent call first" in out, out

    def test_sigterm_with_the_parent_alive_is_an_orderly_stop(
        self, tracker: ProcessTracker
    ) -> None:
        grandparent, parent, child = _family(tracker, "orderly")
        os.kill(child, signal.SIGTERM)
        grandparent.wait_line(
            lambda line: line == f"stop: signal SIGTERM {EXIT_OK}", DEADLINE_S, "the SIGTERM stop"
        )
        os.kill(parent, signal.SIGKILL)  # the child exited 0 already: the grandparent reaps it
        assert _orphan_exit(grandparent, child) == EXIT_OK, grandparent.output()

    def test_a_stubborn_process_ignores_sigterm_but_not_its_orphaning(
        self, tracker: ProcessTracker
    ) -> None:
        grandparent, parent, child = _family(tracker, "stubborn")
        os.kill(child, signal.SIGTERM)
        os.kill(parent, signal.SIGKILL)
        assert _orphan_exit(grandparent, child) == EXIT_ORPHANED, grandparent.output()
        stops = [line for line in grandparent.lines() if line.startswith("stop: ")]
        assert stops == [f"stop: parent died {EXIT_ORPHANED}"], grandparent.output()
