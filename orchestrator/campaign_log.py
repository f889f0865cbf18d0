"""The campaign's draw log, ``draws.jsonl``: every draw's result appended as it arrives, so an
interrupted campaign loses no finished draw and ``fleet campaign --resume`` skips them.

Line 1 names the campaign (``kind``, ``scenario`` as :meth:`Scenario.to_dict`, ``seed``,
``all_algorithms_first`` and ``code``, a digest of the project's Python sources, so that draws
flown by other code are never mixed in); every later line is ``{"index", "wall_s", "result"}``. A draw's
result depends only on that header and its index, so the log may hold draws from any number of
sessions, in any order, and a longer ``--runs`` extends it. JSON keeps every float exactly
(``repr``), so a report aggregated from the log equals one from memory. A last line cut off by
a kill is dropped (that draw is flown again); any other bad line is an error naming it.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

__all__ = [
    "LOG_FILE",
    "LOG_KIND",
    "CampaignLogError",
    "DrawLog",
    "LoggedDraw",
    "code_digest",
    "log_header",
]

LOG_FILE = "draws.jsonl"
LOG_KIND = "fleet-campaign-draws/1"


class CampaignLogError(ValueError):
    """A draw log that does not belong to this campaign or cannot be read."""


@dataclass(frozen=True)
class LoggedDraw:
    """One finished draw: its result (as :func:`orchestrator.campaign.run_index` returns it,
    through JSON) and its wall time in s."""

    result: dict[str, Any]
    wall_s: float


PACKAGES = ("agents", "bus", "orchestrator")  # the code a draw's result can depend on
SOURCE_ROOT = Path(__file__).resolve().parents[1]  # where PACKAGES are (checkout or site)


def code_digest(root: Path = SOURCE_ROOT) -> str:
    """SHA-256 of every ``.py`` file of :data:`PACKAGES` under ``root`` (paths and bytes)."""
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def log_header(
    scenario: Mapping[str, Any], seed: int, first: int, code: str | None = None
) -> dict[str, Any]:
    """The first line of a campaign's log: what a draw's result depends on (``code``:
    :func:`code_digest` unless given)."""
    return {
        "kind": LOG_KIND,
        "scenario": json.loads(json.dumps(scenario)),
        "seed": seed,
        "all_algorithms_first": first,
        "code": code_digest() if code is None else code,
    }


def _read(path: Path, header: Mapping[str, Any]) -> tuple[dict[int, LoggedDraw], int]:
    """The draws logged in ``path`` and the byte length of its complete lines."""
    data = path.read_bytes()
    lines = data.split(b"\n")
    complete = lines[:-1]  # after the last newline: empty, or a line cut off by a kill
    if not complete:
        return {}, 0
    try:
        found = json.loads(complete[0])
    except ValueError as exc:
        raise CampaignLogError(f"{path}: line 1 is not JSON ({exc})") from None
    if found != header:
        differ = sorted(
            k for k in header if not isinstance(found, dict) or found.get(k) != header[k]
        )
        raise CampaignLogError(
            f"{path} was written by another campaign (differs in: {', '.join(differ)});"
            " use another --out, or delete it to start again"
        )
    draws: dict[int, LoggedDraw] = {}
    for number, raw in enumerate(complete[1:], start=2):
        try:
            line = json.loads(raw)
            index, wall, result = int(line["index"]), float(line["wall_s"]), line["result"]
        except (ValueError, KeyError, TypeError) as exc:
            raise CampaignLogError(f"{path}: line {number} is not a logged draw ({exc})") from None
        if not isinstance(result, dict) or result.get("index") != index:
            raise CampaignLogError(f"{path}: line {number}: the result is not draw {index}'s")
        draws[index] = LoggedDraw(result, wall)
    return draws, len(data) - len(lines[-1])


class DrawLog:
    """An open ``draws.jsonl``: :meth:`append` writes one draw and flushes it to disk."""

    def __init__(self, out_dir: Path, header: Mapping[str, Any], resume: bool) -> None:
        """Open the log in ``out_dir``. ``resume``: keep the draws already logged (the header
        must match) and drop a cut-off last line; else start a new log."""
        path = Path(out_dir) / LOG_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.done: dict[int, LoggedDraw] = {}
        if resume and path.exists():
            self.done, keep = _read(path, header)
            self._file: IO[str] = path.open("r+", encoding="utf-8")
            self._file.truncate(keep)
            self._file.seek(keep)
            if keep == 0:
                self._write(header)
        else:
            self._file = path.open("w", encoding="utf-8")
            self._write(header)
        self.indices = set(self.done)  # the draws in the log: those resumed and appended

    def _write(self, line: Mapping[str, Any]) -> None:
        self._file.write(json.dumps(line, separators=(",", ":")) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def append(self, result: Mapping[str, Any], wall_s: float) -> None:
        """Log one finished draw (its ``index`` is in ``result``)."""
        self._write({"index": result["index"], "wall_s": wall_s, "result": result})
        self.indices.add(result["index"])

    def close(self) -> None:
        """Close the file (every appended line is already on disk)."""
        self._file.close()

    def __enter__(self) -> DrawLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
