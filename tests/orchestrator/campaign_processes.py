"""``fleet campaign`` run as a command in the tests: the draws its log holds so far and the child
processes it started (its pool's workers, the resource tracker), to prove them gone."""

from __future__ import annotations

import json
from pathlib import Path

from orchestrator.campaign_log import LOG_FILE

__all__ = ["child_pids", "logged_indices"]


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
