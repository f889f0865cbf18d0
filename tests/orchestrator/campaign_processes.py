"""``fleet campaign`` run as a command in the tests: the draws its log holds so far and the child
processes it started (its pool's workers, the resource tracker), to prove them gone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

from orchestrator.campaign_log import LOG_FILE
from orchestrator.supervisor import pid_alive
from tests.helpers import wait_until

__all__ = ["child_pids", "end_and_check_gone", "logged_indices", "wait_gone"]


def child_pids(pid: int) -> list[int]:
    """The live (not zombie) child processes of ``pid``, from /proc."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rpartition(")")[2].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(entry.name))
    return out


def logged_indices(out: Path) -> list[int]:
    """The indices of the draws in ``out/draws.jsonl`` (complete lines after the header), in
    the log's order; empty while there is no log."""
    try:
        lines = (out / LOG_FILE).read_bytes().split(b"\n")[1:-1]
    except OSError:
        return []
    return [json.loads(line)["index"] for line in lines]


def wait_gone(pids: list[int], timeout: float) -> None:
    """Wait (up to ``timeout`` s) until none of ``pids`` is alive; fail naming those left."""
    wait_until(
        lambda: not any(pid_alive(p) for p in pids),
        timeout=timeout,
        interval=0.05,
        message=f"children left behind: {[p for p in pids if pid_alive(p)]}",
    )


def end_and_check_gone(
    proc: subprocess.Popen[str] | subprocess.Popen[bytes], pids: list[int]
) -> None:
    """Cleanup after a test: kill ``proc`` if it still runs and SIGKILL any of ``pids`` left
    (the test itself asserts, with :func:`wait_gone`, that none was)."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    for p in pids:
        if pid_alive(p):
            os.kill(p, signal.SIGKILL)
