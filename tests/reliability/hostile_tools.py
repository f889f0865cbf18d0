"""Shared machinery of the hostile-payload, spoofing and two-fleet tests (no tests here).

* :func:`start_fleet`: ``fleet live ... --headless --no-faults --listen tcp/127.0.0.1:<port>
  --namespace <ns>`` through a :class:`tests.integration.procs.ProcessTracker`, so the test
  knows the router's endpoint and the keys, and every PID is cleaned up and proven gone;
  secure (the default) unless ``insecure``: the tests of what the vehicles and the
  orchestrator refuse by themselves need an attacker that can reach every key;
* :func:`attacker`: a Zenoh client session on that router whose publishers use congestion
  control BLOCK on every fleet key (a hostile payload is then never dropped silently on the
  way, so "rejected == received" can be checked exactly);
* :func:`garbage` / :func:`mutations`: hostile payloads whose reject reason is known before
  they are sent (computed with the very :func:`bus.codec.decode` the vehicles run; a mutation
  that would still decode is re-drawn, so every mutation is guaranteed invalid);
* the checks of a run's verdicts, exact on a run whose host did not stall (a stalled one raises
  :class:`~tests.reliability.clean_runs.HostStalled`: fly it again with ``until_clean``);
* ``/proc`` readers (VmRSS), the result files.
"""

from __future__ import annotations

import json
import sys
import threading
import time
import uuid
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.scenario import Scenario, load_scenario
from bus.codec import DecodeError, decode
from bus.credentials import Credentials
from bus.keys import KeyBuilder
from bus.messages import Channel
from bus.zenoh_config import free_port, loopback_endpoint
from bus.zenoh_transport import ZenohTransport
from tests.integration.procs import REPO, RUN_TIMEOUT, Proc, ProcessTracker, fleet_pids, wait_for
from tests.reliability.clean_runs import HostStalled, require_unstalled, until_clean

SCENARIO_PATH = REPO / "scenarios" / "paper_triangle.toml"
SCENARIO = load_scenario(SCENARIO_PATH)
MAX_PAYLOAD = 64 * 1024


# -- the fleet under test --------------------------------------------------------------------


@dataclass
class Fleet:
    proc: Proc
    out: Path
    endpoint: str
    keys: KeyBuilder
    scenario: Scenario

    @property
    def namespace(self) -> str:
        return self.keys.namespace

    def vehicles(self) -> dict[int, int]:
        return fleet_pids(self.out)[1]

    def plan_keys(self) -> list[tuple[int, str]]:
        """(vehicle, key) of every plan key of the fleet, fast and slow."""
        return [
            (vid, self.keys.plan(vid, ch))
            for vid in self.scenario.vehicle_ids
            for ch in (Channel.FAST, Channel.SLOW)
        ]

    def subscribers(self, vid: int) -> int:
        """How many vehicles subscribe to ``vid``'s plan keys (its neighbours)."""
        return sum(1 for v in self.scenario.vehicle_ids if vid in self.scenario.neighbours(v))

    def summary(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.out / "summary.json").read_text())
        return data

    def telemetry(self) -> list[dict[str, Any]]:
        text = (self.out / "telemetry.jsonl").read_text()
        return [json.loads(line) for line in text.splitlines() if line.strip()]


def start_fleet(
    tracker: ProcessTracker,
    out: Path,
    *extra: str,
    scenario_path: Path = SCENARIO_PATH,
    namespace: str | None = None,
    insecure: bool = False,
) -> Fleet:
    """Start a headless fault-free live run on a known port and namespace (``insecure``: with
    ``--insecure``, an open bus); returns once all its vehicle processes are listed in
    processes.json (not yet flying)."""
    port = free_port()
    endpoint = loopback_endpoint(port)
    ns = namespace or f"hostile{uuid.uuid4().hex[:8]}"
    tracker.watch(out)
    argv = [
        sys.executable, "-m", "orchestrator", "live", str(scenario_path), "--out", str(out),
        "--headless", "--no-faults", "--listen", endpoint, "--namespace", ns, *extra,
        *(["--insecure"] if insecure else []),
    ]  # fmt: skip
    proc = tracker.spawn(argv)
    scenario = load_scenario(scenario_path)
    fleet = Fleet(proc, out, endpoint, KeyBuilder(ns), scenario)
    want = sorted(scenario.vehicle_ids)

    def listed() -> bool:
        orch, vehicles = fleet_pids(out)
        return orch == proc.pid and sorted(vehicles) == want

    wait_for(listed, 60.0, f"processes.json listing vehicles {want}")
    return fleet


class FleetClock:
    """The fleet's time axis as seen from the headless progress lines: after
    :meth:`sync` at a line with ``t``, ``now()`` extrapolates with the wall clock."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self._t0 = 0.0
        self._w0 = 0.0

    def sync(self, t_min: float, timeout: float = 90.0) -> float:
        t = self.fleet.proc.wait_progress(t_min, timeout=timeout)
        self._t0, self._w0 = t, time.monotonic()
        return t

    def now(self) -> float:
        return self._t0 + (time.monotonic() - self._w0)


def attacker(
    fleet: Fleet, auth: Credentials | None = None, connect_timeout: float = 10.0
) -> ZenohTransport:
    """A client session on the fleet's router; BLOCK congestion control on every fleet key."""
    return ZenohTransport.client(
        [fleet.endpoint],
        blocking_keys=(f"fleet/{fleet.namespace}/**",),
        auth=auth,
        connect_timeout=connect_timeout,
    )


def capture_plans(session: ZenohTransport, fleet: Fleet, count: int, timeout: float) -> list[bytes]:
    """``count`` real plan payloads of the fleet (from its fast keys)."""
    got: list[bytes] = []
    lock = threading.Lock()

    def on(_key: str, payload: bytes) -> None:
        with lock:
            if len(got) < count:
                got.append(payload)

    sub = session.subscribe(fleet.keys.plans(Channel.FAST), on)
    try:
        wait_for(lambda: len(got) >= count, timeout, f"{count} real plans captured")
    finally:
        sub.close()
    with lock:
        return list(got)


# -- hostile payloads ------------------------------------------------------------------------


def reason_of(payload: bytes) -> str | None:
    """The reason decode() rejects ``payload`` with, or None if it decodes."""
    try:
        decode(payload)
    except DecodeError as err:
        return err.reason.value
    return None


def garbage(rng: np.random.Generator, max_len: int = MAX_PAYLOAD) -> tuple[bytes, str]:
    """A random byte string of uniform length in [0, max_len] and its reject reason (a random
    string that decodes is re-drawn: astronomically unlikely, but then it is exact)."""
    while True:
        payload = rng.bytes(int(rng.integers(0, max_len + 1)))
        reason = reason_of(payload)
        if reason is not None:
            return payload, reason


MUTATIONS = ("bitflip", "truncate", "append", "splice")


def mutate(real: bytes, rng: np.random.Generator) -> tuple[bytes, str, str]:
    """A guaranteed-invalid mutation of the real payload ``real``: (payload, kind, reason).

    bit flips (1 to 8 random bits), truncation (a strict prefix, possibly empty), appended
    bytes (1 to 64 random ones), or a splice (a random run of bytes overwritten). A candidate
    that still decodes (e.g. a flip inside a float) is re-drawn."""
    while True:
        kind = MUTATIONS[int(rng.integers(0, len(MUTATIONS)))]
        buf = bytearray(real)
        if kind == "bitflip":
            for _ in range(int(rng.integers(1, 9))):
                pos = int(rng.integers(0, len(buf)))
                buf[pos] ^= 1 << int(rng.integers(0, 8))
        elif kind == "truncate":
            buf = buf[: int(rng.integers(0, len(buf)))]
        elif kind == "append":
            buf += rng.bytes(int(rng.integers(1, 65)))
        else:
            start = int(rng.integers(0, len(buf)))
            run = rng.bytes(int(rng.integers(1, 33)))
            buf[start : start + len(run)] = run
        payload = bytes(buf)
        reason = reason_of(payload)
        if reason is not None:
            return payload, kind, reason


@dataclass
class Barrage:
    """What an attack published and what the fleet must therefore have rejected."""

    published: int = 0
    delivered: int = 0  # payloads x subscribing vehicles
    expected: Counter[str] | None = None
    kinds: Counter[str] | None = None
    bytes_published: int = 0
    seconds: float = 0.0

    def __post_init__(self) -> None:
        self.expected = Counter()
        self.kinds = Counter()


def paced(items: Sequence[Any], rate: float) -> Iterator[Any]:
    """Yield ``items`` at about ``rate`` per second (sleeping between batches)."""
    t0 = time.monotonic()
    for i, item in enumerate(items):
        due = t0 + i / rate
        delay = due - time.monotonic()
        if delay > 0.002:
            time.sleep(delay)
        yield item


# -- processes -------------------------------------------------------------------------------


def vmrss_kib(pid: int) -> int | None:
    """VmRSS of ``pid`` in KiB from /proc/<pid>/status (None when gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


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


def finish(fleet: Fleet) -> dict[str, Any]:
    """Wait for the run to end by itself (exit code 0) and return its summary."""
    rc = fleet.proc.wait_exit(RUN_TIMEOUT + fleet.scenario.timing.duration)
    assert rc == 0, fleet.proc.output()
    return fleet.summary()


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


class RssWatch:
    """Samples VmRSS of some PIDs every ``interval`` s in a thread: first, peak and last."""

    def __init__(self, pids: dict[int, int], interval: float = 0.1) -> None:
        self.pids = pids
        self.first = {v: vmrss_kib(p) or 0 for v, p in pids.items()}
        self.peak = dict(self.first)
        self.last = dict(self.first)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            for v, p in self.pids.items():
                r = vmrss_kib(p)
                if r:
                    self.peak[v] = max(self.peak[v], r)
                    self.last[v] = r

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def growth_mib(self) -> dict[int, float]:
        """Peak minus first VmRSS, MiB, per key."""
        return {v: (self.peak[v] - self.first[v]) / 1024.0 for v in self.pids}

    def mark_after(self) -> None:
        """Take the "after" reading (call it once the attack is over)."""
        self.after = {v: vmrss_kib(p) or self.last[v] for v, p in self.pids.items()}

    def after_growth_mib(self) -> dict[int, float]:
        """VmRSS at :meth:`mark_after` minus the first reading, MiB, per key."""
        after = getattr(self, "after", self.last)
        return {v: (after[v] - self.first[v]) / 1024.0 for v in self.pids}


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
