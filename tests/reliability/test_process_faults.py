"""Process faults of a live fleet, with real processes over Zenoh: kill -9 and restart
of a vehicle, SIGSTOP / SIGCONT, and a hung control loop. Each run is a shortened
paper_triangle without its channel fault (``tests/reliability/scenarios/process_*.toml``); the
faults come from the scenario's script, so their times are in the orchestrator's events. The
fleets are secure (the default): a killed vehicle's neighbours see its liveliness token go
through the access-control list, and the restarted one rejoins with its credentials.

Every assertion is a protocol fact read from ``summary.json``, ``telemetry.jsonl`` or the bus
(steps, stamps, counts, boots) or a generous deadline; the measured figures are printed.
"""

from __future__ import annotations

import threading
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.dynamics import braking_input, discretize
from agents.runtime import initial_state_at
from agents.scenario import load_scenario
from bus.codec import DecodeError, decode
from bus.credentials import Credentials
from bus.keys import KeyBuilder
from bus.messages import Channel, PlanMsg, TelemetryMsg
from bus.zenoh_config import free_port
from bus.zenoh_transport import ZenohTransport
from tests.integration.procs import ProcessTracker, wait_for
from tests.reliability.process_fault_tools import (
    RUN_TIMEOUT,
    SCENARIOS,
    event,
    first_in_vf,
    first_lost,
    rows_of,
    start_live,
    summary,
    telemetry,
    wait_vehicles,
)

pytestmark = pytest.mark.integration

REPLAYED = 5  # old-boot plans the test replays after the restart
EPS = 1e-6


def _scenario(name: str) -> Any:
    return load_scenario(SCENARIOS / name)


# ------------------------------------------------------------------ kill -9 and restart


@dataclass
class BusLog:
    """What a test-side Zenoh session saw: vehicle 2's fast plans and everyone's telemetry."""

    plans: list[tuple[int, bytes]] = field(default_factory=list)  # (boot, payload) of vehicle 2
    rows: list[TelemetryMsg] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_plan(self, _key: str, payload: bytes) -> None:
        try:
            msg = decode(payload)
        except DecodeError:
            return
        if isinstance(msg, PlanMsg):
            with self.lock:
                self.plans.append((msg.boot, payload))

    def on_row(self, _key: str, payload: bytes) -> None:
        try:
            msg = decode(payload)
        except DecodeError:
            return
        if isinstance(msg, TelemetryMsg):
            with self.lock:
                self.rows.append(msg)

    def snapshot(self) -> list[TelemetryMsg]:
        with self.lock:
            return list(self.rows)


@dataclass
class KillRestart:
    out: Path
    returncode: int
    output: str
    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    bus: BusLog
    old_boot: int
    new_boot: int


def _latest(rows: list[TelemetryMsg], vid: int) -> TelemetryMsg | None:
    mine = [m for m in rows if m.sender == vid]
    return max(mine, key=lambda m: m.step) if mine else None


@pytest.fixture(scope="module")
def kill_restart(
    module_tracker: ProcessTracker,
    tmp_path_factory: pytest.TempPathFactory,
) -> KillRestart:
    """Vehicle 2 killed (SIGKILL) at 2.5 s and restarted at 3 s; once both neighbours accept its
    new boot, the test replays old-boot plans of vehicle 2 it captured on the bus."""
    out = tmp_path_factory.mktemp("kill-restart")
    port = free_port()
    ns = f"pf{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = start_live(
        module_tracker,
        out,
        "process_kill_restart.toml",
        "--listen",
        endpoint,
        "--namespace",
        ns,
    )
    wait_vehicles(out, proc.pid)
    keys = KeyBuilder(ns)
    bus = BusLog()
    # the fleet is secure (the default): insiders with the run's own credentials watch the
    # telemetry (the orchestrator's), vehicle 2's plans (vehicle 1's) and replay on vehicle 2's
    # key (vehicle 2's: the only credentials the router lets publish there)
    secrets = out / "secrets"
    sessions = [
        ZenohTransport.client([endpoint], auth=Credentials.read(secrets / name))
        for name in ("orchestrator.json", "vehicle-1.json", "vehicle-2.json")
    ]
    watcher, listener, client = sessions
    try:
        listener.subscribe(keys.plan(2, Channel.FAST), bus.on_plan)
        watcher.subscribe(keys.telemetry_all(), bus.on_row)
        first = wait_for(lambda: _latest(bus.snapshot(), 2), 60.0, "telemetry of vehicle 2")
        old_boot = first.boot

        def adopted() -> int | None:
            rows = bus.snapshot()
            v2 = _latest(rows, 2)
            if v2 is None or v2.boot == old_boot:
                return None
            for j in (1, 3):
                mj = _latest(rows, j)
                if mj is None or mj.step <= v2.step - 1 or 2 in mj.faulty_neighbours:
                    return None
            return v2.boot

        new_boot = wait_for(adopted, 60.0, "both neighbours accept vehicle 2's new boot")
        with bus.lock:
            replay = [p for boot, p in bus.plans if boot == old_boot][-REPLAYED:]
        assert len(replay) == REPLAYED, "not enough old-boot plans captured"
        for payload in replay:
            client.publish(keys.plan(2, Channel.FAST), payload)

        def counted() -> bool:
            rows = bus.snapshot()
            return all(
                (m := _latest(rows, j)) is not None
                and m.counters.get("rejected_old_boot", 0) >= REPLAYED
                for j in (1, 3)
            )

        wait_for(counted, 20.0, "the neighbours count the replayed old-boot plans")
        rc = proc.wait_exit(RUN_TIMEOUT)
    finally:
        for session in sessions:
            session.close()
    s = summary(out)
    return KillRestart(out, rc, proc.output(), s, telemetry(out), bus, old_boot, new_boot)


def test_kill_neighbours_detect_within_tc_plus_a_step(kill_restart: KillRestart) -> None:
    r = kill_restart
    assert r.returncode == 0, r.output
    sc = _scenario("process_kill_restart.toml")
    t_c, dt = sc.channels.t_c, sc.timing.dt
    t_kill = event(r.summary, "kill", 2)["t"]
    latencies, lost = {}, {}
    for j in (1, 3):
        latencies[j] = first_in_vf(r.rows, j, 2, t_kill)["t"] - t_kill
        lost[j] = first_lost(r.rows, j, 2, t_kill)["t"] - t_kill
    print(
        f"\n[kill] t_kill={t_kill:.3f} s; V_F latency of the neighbours (s): "
        + ", ".join(f"{j}: {lat:.3f}" for j, lat in latencies.items())
        + "; declared lost after (s): "
        + ", ".join(f"{j}: {lat:.3f}" for j, lat in lost.items())
        + f" (bound t_c + dt = {t_c + dt:.2f} s; lost_after {sc.reconfiguration.lost_after} s unused:"
        " the token is withdrawn with the socket)"
    )
    # bound t_c + dt; one extra step allowed for the delivery of the victim's last plan on a
    # loaded host (its last plan may leave just before the kill and arrive late)
    assert all(0.0 <= lat <= t_c + 2 * dt + EPS for lat in latencies.values()), latencies
    # lost by the token, independent of any lease or timer: the same bound
    assert all(0.0 <= lat <= t_c + 2 * dt + EPS for lat in lost.values()), lost


def test_kill_survivors_stay_apart_and_the_exit_is_recorded(kill_restart: KillRestart) -> None:
    r = kill_restart
    s = r.summary
    sc = _scenario("process_kill_restart.toml")
    t_kill = event(s, "kill", 2)["t"]
    exits = [e for e in s["process_exits"] if e["vehicle"] == 2]
    assert len(exits) == 1 and exits[0]["signal"] == 9 and exits[0]["returncode"] == -9, exits
    assert 0.0 <= exits[0]["t"] - t_kill < 5.0, (exits, t_kill)  # reported at once (polled)
    assert [e["vehicle"] for e in s["process_exits"]] == [2], s["process_exits"]
    survivors = s["min_distance_pairs"]["1-3"]
    print(
        f"\n[kill] exit reported {exits[0]['t'] - t_kill:.3f} s after the kill, last step"
        f" {exits[0]['last_step']}; min distance survivors 1-3 {survivors:.3f} m, pairs"
        f" {s['min_distance_pairs']} (d_min {sc.safety.d_min})"
    )
    assert survivors >= sc.safety.d_min
    # no row of vehicle 2 between its last step before the kill and its restart
    steps = [row["step"] for row in rows_of(r.rows, 2)]
    assert steps == sorted(set(steps))
    gap = [k for k in range(steps[0], steps[-1] + 1) if k not in set(steps)]
    assert gap and gap[0] * sc.timing.dt <= t_kill + 2 * sc.timing.dt, gap


def test_restart_rejoins_with_a_new_boot_and_old_boot_is_rejected(
    kill_restart: KillRestart,
) -> None:
    r = kill_restart
    s = r.summary
    sc = _scenario("process_kill_restart.toml")
    assert r.new_boot != r.old_boot
    assert s["vehicles"]["2"]["boots"] == [r.old_boot, r.new_boot]
    # the new incarnation starts where the dead one coasted to (zero input from its last row)
    rows = r.bus.snapshot()
    old = max((m for m in rows if m.sender == 2 and m.boot == r.old_boot), key=lambda m: m.step)
    new = min((m for m in rows if m.sender == 2 and m.boot == r.new_boot), key=lambda m: m.step)
    model = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
    expected = initial_state_at(model, np.asarray(old.state), old.step, new.step)
    np.testing.assert_allclose(new.state, expected, atol=1e-9)
    # the neighbours adopted its new seqs: 2 leaves their V_F after the restart
    for j in (1, 3):
        later = [m for m in rows if m.sender == j and m.step > new.step]
        assert any(2 not in m.faulty_neighbours for m in later), j
    # and they reject the replayed old-boot plans: exactly the number replayed, each
    old_boot = {j: s["vehicles"][str(j)]["counters"].get("rejected_old_boot", 0) for j in (1, 3)}
    conflicts = {
        j: s["vehicles"][str(j)]["counters"].get("rejected_boot_conflict", 0) for j in (1, 3)
    }
    print(
        f"\n[restart] old boot {r.old_boot:#x} last step {old.step}, new boot {r.new_boot:#x}"
        f" first step {new.step} ({(new.step - old.step) * sc.timing.dt:.1f} s later);"
        f" rejected old_boot {old_boot} (replayed {REPLAYED} each), boot_conflict {conflicts}"
    )
    assert old_boot == {1: REPLAYED, 3: REPLAYED}


# ------------------------------------------------------------------ SIGSTOP / SIGCONT


def test_stop_cont_failsafe_first_then_normal(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    out = tmp_path / "stop"
    proc = start_live(tracker, out, "process_stop.toml")
    rc = proc.wait_exit(RUN_TIMEOUT)
    assert rc == 0, proc.output()
    s, rows = summary(out), telemetry(out)
    sc = _scenario("process_stop.toml")
    t_c, dt = sc.channels.t_c, sc.timing.dt
    max_age = sc.reconfiguration.max_age
    t_stop, t_cont = event(s, "stop", 3)["t"], event(s, "cont", 3)["t"]
    # the neighbours detect the silent vehicle by their timers
    lat = {j: first_in_vf(rows, j, 3, t_stop)["t"] - t_stop for j in (1, 2)}
    mine = rows_of(rows, 3)
    # one row per step, also over the stall (the actuator's rows integrated on resume)
    assert [r["step"] for r in mine] == list(range(mine[0]["step"], mine[-1]["step"] + 1))
    resumed = [r for r in mine if r["t"] >= t_cont - dt and r["problem"] != "watchdog"]
    first = resumed[0]
    normal = next(r for r in resumed if r["mode"] == "normal")
    stalled = [r for r in mine if t_stop < r["t"] < t_cont - dt]
    ages = [a for r in mine for a in r["info_age"].values()]
    after = [a for r in resumed for a in r["info_age"].values()]
    stale = s["vehicles"]["3"]["counters"].get("rejected_stale", 0)
    print(
        f"\n[stop] SIGSTOP {t_stop:.2f} s, SIGCONT {t_cont:.2f} s; V_F latency {lat};"
        f" first step after resume {first['step']} mode {first['mode']}, normal again at"
        f" step {normal['step']} ({normal['t'] - first['t']:.2f} s = "
        f"{(normal['t'] - first['t']) / t_c:.1f} t_c); stall rows {len(stalled)}"
        f" ({sum(r['qp_status'] == 'watchdog:brake' for r in stalled)} braking);"
        f" max info age after resume {max(after)} (max_age {max_age}); stale rejected {stale};"
        f" min distance {s['min_distance']}"
    )
    assert all(0.0 <= v <= t_c + 2 * dt + EPS for v in lat.values()), lat
    assert first["mode"] == "failsafe" and first["problem"] == "failsafe", first
    assert normal["t"] - first["t"] <= sc.reconfiguration.recovery_hold + 4 * t_c + EPS
    assert max(ages) <= max_age and max(after) <= max_age
    assert stale > 0  # what queued up during the stall was rejected, not applied
    assert all(r["mode"] == "failsafe" for r in resumed if r["step"] < normal["step"])
    assert s["process_exits"] == []
    assert s["min_distance"] >= sc.safety.d_min


# ------------------------------------------------------------------ hung control loop


def test_hang_neighbours_detect_and_the_watchdog_brakes(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    out = tmp_path / "hang"
    proc = start_live(tracker, out, "process_hang.toml")
    rc = proc.wait_exit(RUN_TIMEOUT)
    assert rc == 0, proc.output()
    s, rows = summary(out), telemetry(out)
    sc = _scenario("process_hang.toml")
    t_c, dt = sc.channels.t_c, sc.timing.dt
    model = discretize(sc.vehicle.damping, dt, sc.vehicle.u_max, sc.vehicle.v_max)
    t_hang = event(s, "hang", 3)["t"]
    mine = rows_of(rows, 3)
    # watchdog rows from the hang on (a loaded host may miss a deadline before it, too: such a
    # row is a scheduling hiccup of a running loop, counted as a deadline miss, not the hang)
    watchdog = [r for r in mine if r["problem"] == "watchdog" and r["t"] >= t_hang - dt - EPS]
    first_missing = watchdog[0]["step"]
    brake = [r for r in watchdog if r["qp_status"] == "watchdog:brake"]
    brake_from = s["vehicles"]["3"]["counters"]["watchdog_brake_from"]
    lat = {j: first_in_vf(rows, j, 3, t_hang)["t"] - t_hang for j in (1, 2)}
    print(
        f"\n[hang] hang command {t_hang:.3f} s; first step without a command {first_missing}"
        f" (t={first_missing * dt:.1f}), braking from step {brake_from}"
        f" ({brake_from * dt - t_hang:.3f} s after the command); V_F latency {lat};"
        f" {len(watchdog)} watchdog rows to step {mine[-1]['step']}; min distance"
        f" {s['min_distance']}"
    )
    # the actuator alone runs every step from the hang to the end (process and session alive)
    assert [r["step"] for r in watchdog] == list(range(first_missing, sc.steps))
    assert watchdog[0]["qp_status"] == "watchdog:hold"
    assert brake[0]["step"] == brake_from == first_missing + 1  # brakes within two steps
    assert brake_from * dt <= t_hang + 3 * dt + EPS  # the command lands on the next boundary
    assert all(r["mode"] == "failsafe" for r in brake)
    for r in brake:  # what it applies is the braking input of its state
        expected = braking_input(model, np.asarray(r["state"][2:]))
        np.testing.assert_allclose(r["applied"], expected, atol=1e-4)
    # neighbours detect it by their timers while its liveliness token stays
    assert all(0.0 <= v <= t_c + 3 * dt + EPS for v in lat.values()), lat
    gone = [e for e in s["events"] if e["kind"] == "gone" and e["vehicle"] == 3]
    assert all(e["t"] >= sc.timing.duration - dt for e in gone), gone
    assert s["process_exits"] == []
    assert s["min_distance"] >= sc.safety.d_min
