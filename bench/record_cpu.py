"""The orchestrator's CPU with and without ``--record``: ``python -m bench.record_cpu [RUNS
[SCENARIO]]`` (defaults 3, ``scenarios/paper_triangle.toml``).

Flies ``fleet live SCENARIO --headless`` RUNS times each way, alternating, and samples the
orchestrator process's own CPU time (utime + stime of ``/proc/<pid>/stat``: all its threads,
Zenoh's and the recording's writer included, none of its vehicle processes) over the flight,
from the first progress line past step 0 to the last one (a line per wall second). Prints, per
run, that CPU time over the interval's wall time (the share of one core) and the medians.
Results: ``docs/recording.md``, "Cost".
"""

from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")
PROGRESS = re.compile(r"^t=\s*-?[0-9.]+ s\s+step\s+([0-9]+)")
TIMEOUT_S = 180.0


def cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` alone (its threads, not its children), s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def flight_share(scenario: Path, record: bool, out: Path) -> float:
    """CPU s per wall s of the orchestrator over one live run's flight."""
    argv = [sys.executable, "-m", "orchestrator", "live", str(scenario), "--headless"]
    argv += ["--out", str(out), *(["--record"] if record else [])]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, text=True, bufsize=1)
    assert proc.stdout is not None
    start: tuple[float, float] | None = None
    end: tuple[float, float] | None = None
    deadline = time.monotonic() + TIMEOUT_S
    for line in proc.stdout:
        m = PROGRESS.match(line.strip())
        if m is not None and int(m.group(1)) >= 1:
            sample = (cpu_s(proc.pid), time.monotonic())
            start, end = start or sample, sample
        if time.monotonic() > deadline:
            proc.kill()
            break
    rc = proc.wait(timeout=TIMEOUT_S)
    if rc != 0 or start is None or end is None or end[1] <= start[1]:
        raise RuntimeError(f"fleet live exited {rc} before its flight was measured")
    return (end[0] - start[0]) / (end[1] - start[1])


def main(argv: list[str]) -> None:
    runs = int(argv[0]) if argv else 3
    scenario = Path(argv[1]) if len(argv) > 1 else ROOT / "scenarios" / "paper_triangle.toml"
    shares: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory(prefix="record-cpu-") as tmp:
        for n in range(runs):
            for record in (False, True):
                share = flight_share(scenario, record, Path(tmp) / f"run-{n}-{int(record)}")
                shares[record].append(share)
                label = "--record" if record else "without"
                print(f"run {n + 1} {label:>8}: {100 * share:5.1f} % of a core", flush=True)
    for record in (False, True):
        label = "--record" if record else "without"
        print(f"median {label:>8}: {100 * statistics.median(shares[record]):5.1f} % of a core")


if __name__ == "__main__":
    main(sys.argv[1:])
