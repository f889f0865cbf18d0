"""The checks of a hostile run's verdicts (no tests here): every step flown, no false
detection, rejects counted exactly by reason, the fleet's own plans still delivered; exact on a
run whose host did not stall (a stalled one raises
:class:`~tests.reliability.clean_runs.HostStalled`: fly it again with ``until_clean``), and the
clean baseline run they compare with."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tests.integration.procs import ProcessTracker
from tests.reliability.clean_runs import HostStalled, require_unstalled, until_clean
from tests.reliability.hostile_fleet import SCENARIO_PATH, Fleet, finish, start_fleet


def steps_per_vehicle(rows: Sequence[dict[str, Any]]) -> dict[int, int]:
    """Distinct steps each vehicle reported telemetry for."""
    seen: dict[int, set[int]] = {}
    for r in rows:
        seen.setdefault(int(r["vehicle"]), set()).add(int(r["step"]))
    return {v: len(s) for v, s in sorted(seen.items())}


def false_detections(rows: Sequence[dict[str, Any]]) -> list[tuple[int, int, str]]:
    """(vehicle, step, what) of every telemetry row that shows a detection (no faults run)."""
    bad = []
    for r in rows:
        if r["faulty_neighbours"] or r["lost_neighbours"] or r["mode"] != "normal":
            bad.append(
                (
                    int(r["vehicle"]),
                    int(r["step"]),
                    f"{r['mode']} {r['faulty_neighbours']} lost {r['lost_neighbours']}",
                )
            )
    return bad


def late_ms(rows: Sequence[dict[str, Any]]) -> tuple[float, float]:
    """(p50, p99) of the step lateness (ms) over all rows."""
    a = np.array([float(r["step_late_ms"]) for r in rows])
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


# -- a run's verdicts ------------------------------------------------------------------------

DEADLINE_SLACK = 5  # deadline misses allowed above the baseline run's
TIMING_REASONS = ("future", "stale")
TIMING_SLACK = 5
"""The fleet's own plans can be rejected FUTURE / STALE when a receiver's step runs late (a
scheduling hiccup of this 2-core machine, one such per deadline miss or so). No hostile payload
of these tests can be (they never decode), so the hostile count is checked exactly on the other
reasons and these are only bounded (and printed)."""


def timing_slack(summary: dict[str, Any]) -> int:
    """How many timing rejects of its own plans a run may show: a few, plus up to 10 per
    deadline miss (after a stall every plan queued during it is rejected STALE)."""
    return TIMING_SLACK + 10 * int(summary["deadline_misses"])


def split_timing(by_reason: dict[str, int]) -> tuple[dict[str, int], dict[str, int]]:
    """(every other reason, the timing reasons) of a ``rejected_by_reason`` map."""
    other = {r: n for r, n in by_reason.items() if r not in TIMING_REASONS}
    timing = {r: n for r, n in by_reason.items() if r in TIMING_REASONS}
    return dict(sorted(other.items())), timing


def check_rejects(summary: dict[str, Any], expected: Counter[str] | dict[str, int]) -> None:
    """The fleet rejected exactly ``expected`` (by reason), apart from a few timing rejects of
    its own plans (see :data:`TIMING_REASONS`)."""
    by_reason = dict(summary["messages"]["rejected_by_reason"])
    other, timing = split_timing(by_reason)
    want = {r: n for r, n in sorted(expected.items()) if n}
    assert other == want, (other, want)
    assert sum(timing.values()) <= timing_slack(summary), timing
    assert summary["messages"]["rejected"] == sum(want.values()) + sum(timing.values())


def check_completed(
    fleet: Fleet, summary: dict[str, Any], *, detections: bool = False
) -> list[dict[str, Any]]:
    """No vehicle process ended early, every vehicle reported every step, and (unless
    ``detections``) no detection fired in this fault-free run: on a run whose host stalled a
    neighbour may fairly be silent for more than ``t_c``, so that raises
    :class:`~tests.reliability.clean_runs.HostStalled` (fly it again). Returns the rows."""
    steps = fleet.scenario.steps
    assert summary["process_exits"] == [], summary["process_exits"]
    rows = fleet.telemetry()
    assert steps_per_vehicle(rows) == {v: steps for v in fleet.scenario.vehicle_ids}
    if not detections:
        require_unstalled(fleet.scenario.timing.dt, summary, rows)
        assert false_detections(rows) == []
        assert summary["detections"] == []
    return rows


def _require_no_misses(summary: dict[str, Any], what: str) -> None:
    if int(summary["deadline_misses"]) > 0:
        raise HostStalled(f"{summary['deadline_misses']} deadline misses ({what})")


def check_own_messages(summary: dict[str, Any], base: dict[str, Any], per_plan: int = 4) -> None:
    """The fleet's own plans still arrive: every plan a vehicle sent reached its neighbours,
    as many as in the clean baseline run ``base``, give or take one plan (``per_plan`` = 2
    channels x 2 neighbours deliveries in paper_triangle) where the run's end cuts the slow
    channel. A run with a deadline miss raises ``HostStalled``: plans queued behind a stall are
    rejected STALE and the router drops what a stalled receiver cannot take (DROP congestion
    control), which is no loss the attack caused."""
    _require_no_misses(summary, "own messages")
    assert int(base["deadline_misses"]) == 0, "the baseline is a clean run"
    msgs, base_msgs = summary["messages"], base["messages"]

    def timing(m: dict[str, Any]) -> int:
        return sum(split_timing(dict(m["rejected_by_reason"]))[1].values())

    got = msgs["received"] + timing(msgs)
    want = base_msgs["received"] + timing(base_msgs)
    assert got >= want - per_plan, (msgs, base_msgs)


def baseline_run(
    out: Path, scenario_path: Path = SCENARIO_PATH, *, insecure: bool = False
) -> dict[str, Any]:
    """A clean fault-free run of the scenario on this machine, for comparison: flown again
    (into ``out/run<i>``) while the host stalls, see :func:`until_clean`."""

    def fly(run: Path) -> dict[str, Any]:
        t = ProcessTracker()
        try:
            fleet = start_fleet(t, run, scenario_path=scenario_path, insecure=insecure)
            summary = finish(fleet)
            rows = check_completed(fleet, summary)
            summary["late_ms"] = late_ms(rows)
            check_rejects(summary, {})
        finally:
            t.cleanup()
        return summary

    return until_clean(f"baseline {scenario_path.stem}", out, fly)


def vehicle_counters(summary: dict[str, Any]) -> dict[int, dict[str, int]]:
    """Each vehicle's last telemetry counters (summary ``vehicles``)."""
    return {int(v): dict(d["counters"]) for v, d in summary["vehicles"].items()}


def check_rejects_capped(summary: dict[str, Any], expected: Counter[str] | dict[str, int]) -> None:
    """Every hostile payload the vehicles received was rejected, exactly ``expected`` by reason
    (:func:`check_rejects`), on a run where no receiver fell behind. The flood cap
    (``bus/rx_cap.py``) drops a payload on arrival only when a receiver has not polled its
    (sender, channel) budget for a step or more: then the payload dropped may be a plan of the
    fleet's own as well as the attack's, and no exact count holds. Such a run, like one with a
    deadline miss, raises ``HostStalled``."""
    _require_no_misses(summary, "rejects")
    overflow = {v: c.get("rx_overflow", 0) for v, c in vehicle_counters(summary).items()}
    if any(overflow.values()):
        raise HostStalled(f"the flood cap dropped payloads on arrival: {overflow}")
    check_rejects(summary, expected)
