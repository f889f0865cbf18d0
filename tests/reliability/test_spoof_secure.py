"""Spoofing, at the transport: ``fleet live`` (secure by default) turns on Zenoh user/password
authentication and a per-vehicle access-control list (``bus/credentials.py``).

* the fleet flies exactly as without it (every step, no detection, 0 rejects);
* a session without credentials, with a wrong password or with an unknown user cannot even
  open (refused in the transport handshake): it gets no sample of the fleet's keys;
* an insider (a session with vehicle 1's own credentials) gets only what vehicle 1 may read
  (its neighbours' plans and the control keys; no telemetry), and what it publishes on vehicle
  2's keys never reaches anyone (dropped by the router's ACL), while what it publishes on its
  own key does (positive control: rejected exactly by both neighbours);
* the credentials live in ``<out>/secrets`` (folder 0700, files 0600), never on a command line.
"""

from __future__ import annotations

import stat
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

import bus.credentials as cr
import bus.zenoh_config as zc
from bus.codec import encode
from bus.messages import Channel, FaultAction, FaultCmd, HangCmd, StopMsg
from bus.zenoh_transport import ZenohTransport
from tests.integration.procs import REPO, ProcessTracker, proc_cmdline
from tests.reliability.clean_runs import until_clean
from tests.reliability.hostile_checks import check_completed, check_rejects, vehicle_counters
from tests.reliability.hostile_fleet import SCENARIO_PATH, FleetClock, attacker, finish, start_fleet
from tests.reliability.hostile_payloads import garbage

NEIGHBOURS = {1: (2, 3), 2: (1, 3), 3: (1, 2)}


# -- configs (no process) ----------------------------------------------------------------------


def test_secure_configs_stay_loopback_and_carry_the_secrets(tmp_path: Path) -> None:
    secrets = cr.write_fleet_secrets(tmp_path / "secrets", "ns1", NEIGHBOURS)
    assert stat.S_IMODE(secrets.folder.stat().st_mode) == 0o700
    for f in [secrets.dictionary_file, *secrets.vehicle_files.values()]:
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    lines = secrets.dictionary_file.read_text().split()
    assert sorted(line.split(":")[0] for line in lines) == [
        "orchestrator", "vehicle-1", "vehicle-2", "vehicle-3",
    ]  # fmt: skip
    v2 = secrets.vehicle(2)
    assert v2.user == "vehicle-2" and v2.password not in repr(v2)
    router = zc.router_config(
        [zc.loopback_endpoint(21001)],
        auth=secrets.orchestrator,
        dictionary_file=secrets.dictionary_file,
        access_control=secrets.access_control,
    )
    client = zc.client_config([zc.loopback_endpoint(21001)], auth=secrets.vehicle(1))
    for config in (router, client):
        eff = zc.effective_settings(config)
        assert eff["scouting/multicast/enabled"] is False
        assert all(e.startswith("tcp/127.0.0.1:") for e in eff["listen/endpoints"])
        assert all(e.startswith("tcp/127.0.0.1:") for e in eff["connect/endpoints"])
    assert zc.security_settings(router) == {
        "user": "orchestrator",
        "password_set": True,
        "dictionary_file": str(secrets.dictionary_file),
        "acl_enabled": True,
        "acl_default": "deny",
        "tls_ca": None,
        "tls_certificate": None,
    }
    assert zc.security_settings(client)["user"] == "vehicle-1"
    plain = zc.client_config([zc.loopback_endpoint(21001)])
    assert zc.security_settings(plain)["password_set"] is False
    assert zc.security_settings(plain)["acl_enabled"] is False
    with pytest.raises(ValueError):
        zc.config_dict("client", connect=["tcp/127.0.0.1:1"], access_control={})


def test_acl_gives_each_vehicle_its_own_keys_only() -> None:
    acl = cr.fleet_access_control("ns1", NEIGHBOURS)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["v2-publish"]["key_exprs"] == [
        "fleet/ns1/v/2/fast", "fleet/ns1/v/2/slow", "fleet/ns1/telemetry/2",
    ]  # fmt: skip
    assert rules["v2-publish"]["flows"] == ["ingress"]
    assert rules["v2-token"]["key_exprs"] == ["fleet/ns1/alive/v/2"]
    assert set(rules["v2-receive"]["key_exprs"]) == {
        "fleet/ns1/v/1/fast", "fleet/ns1/v/1/slow", "fleet/ns1/v/3/fast", "fleet/ns1/v/3/slow",
        "fleet/ns1/ctl/**",
    }  # fmt: skip
    for rule in acl["rules"]:
        assert set(rule["messages"]) <= set(cr.ACL_MESSAGES)
        assert all(k.startswith("fleet/ns1/") for k in rule["key_exprs"])
    assert [s["usernames"] for s in acl["subjects"]] == [
        ["orchestrator"],
        ["vehicle-1"],
        ["vehicle-2"],
        ["vehicle-3"],
    ]


def test_connect_without_credentials_is_refused() -> None:
    """Joining a router needs its credentials folder (or the unsafe --insecure)."""
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "live", str(SCENARIO_PATH),
         "--connect", "tcp/127.0.0.1:21001", "--headless"],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: --connect joins a router that requires credentials")
    assert "--credentials DIR" in proc.stderr and "--insecure" in proc.stderr


# -- live ------------------------------------------------------------------------------------


class KeyLog:
    """Counts samples per key (a subscription handler)."""

    def __init__(self) -> None:
        self.keys: Counter[str] = Counter()
        self._lock = threading.Lock()

    def __call__(self, key: str, _payload: bytes) -> None:
        with self._lock:
            self.keys[key] += 1

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.keys)


def _refused(endpoint: str, auth: cr.Credentials | None) -> tuple[bool, str, int]:
    """Try to open a client session; (refused, error, samples seen if it did open)."""
    try:
        session = ZenohTransport.client([endpoint], auth=auth, connect_timeout=3.0)
    except zenoh.ZError as exc:
        return True, str(exc).split(" at ")[0], 0
    log = KeyLog()
    try:
        session.subscribe("**", log)
        time.sleep(2.0)
    finally:
        session.close()
    return False, "", sum(log.snapshot().values())


@pytest.mark.integration
def test_secure_fleet_refuses_strangers_and_confines_insiders(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    path = tmp_path / "paper_triangle_20s.toml"
    path.write_text(SCENARIO_PATH.read_text().replace("duration = 12.0", "duration = 20.0"))

    def fly(out: Path) -> None:
        fleet = start_fleet(tracker, out, scenario_path=path)
        secrets_dir = out / "secrets"
        clock = FleetClock(fleet)
        clock.sync(1.5)
        creds = {vid: cr.Credentials.read(secrets_dir / f"vehicle-{vid}.json") for vid in (1, 2, 3)}
        # never on a command line; the run id is (the strongest forger knows it)
        run_ids = set()
        for pid in fleet.vehicles().values():
            argv = proc_cmdline(pid)
            cmdline = " ".join(argv)
            assert "--credentials" in cmdline
            assert all(c.password not in cmdline for c in creds.values())
            run_ids.add(argv[argv.index("--run-id") + 1])
        (run_id,) = run_ids
        # control as the orchestrator would send it, with the run's own id: obeyed, any of them
        # would stop, fault or hang the fleet (check_completed below); the ACL lets only the
        # orchestrator publish on ctl/**, so no vehicle even receives them (ctl_foreign stays 0)
        forged_ctl = [
            (fleet.keys.ctl("stop"), StopMsg("end of scenario", run_id)),
            (fleet.keys.fault(2), FaultCmd(2, Channel.FAST, FaultAction.FAIL, run_id=run_id)),
            (fleet.keys.fault(2), FaultCmd(2, Channel.SLOW, FaultAction.FAIL, run_id=run_id)),
            (fleet.keys.fault(3), HangCmd(3, run_id)),
        ]
        # an insider with vehicle 1's credentials
        insider = attacker(fleet, auth=creds[1])
        reads = KeyLog()
        rng = np.random.default_rng(3)
        expected: Counter[str] = Counter()
        forged_on_2 = own_on_1 = 0
        try:
            insider.subscribe(f"fleet/{fleet.namespace}/**", reads)
            for key_vid in (2, 3):
                insider.subscribe(fleet.keys.plan(key_vid, Channel.FAST), reads)
            insider.subscribe(fleet.keys.telemetry_all(), reads)
            for _ in range(200):
                for ch in (Channel.FAST, Channel.SLOW):
                    payload, _ = garbage(rng, 4096)
                    insider.publish(fleet.keys.plan(2, ch), payload)  # not its key: ACL drops
                    forged_on_2 += 1
                    payload, reason = garbage(rng, 4096)
                    insider.publish(fleet.keys.plan(1, ch), payload)  # its own key: delivered
                    own_on_1 += 1
                    expected[reason] += 2  # vehicles 2 and 3 hear vehicle 1
                for key, msg in forged_ctl:
                    insider.publish(key, encode(msg))
                time.sleep(0.005)
            time.sleep(1.0)
            assert clock.now() < fleet.scenario.timing.duration - 1.5
            seen = reads.snapshot()
        finally:
            insider.close()
        # strangers, in parallel, while the fleet still flies
        strangers = {
            "no credentials": None,
            "wrong password": cr.Credentials("vehicle-1", "0" * 32),
            "unknown user": cr.Credentials("mallory", creds[1].password),
        }
        refused: dict[str, tuple[bool, str, int]] = {}

        def attempt(name: str, auth: cr.Credentials | None) -> None:
            refused[name] = _refused(fleet.endpoint, auth)

        threads = [threading.Thread(target=attempt, args=item) for item in strangers.items()]
        for th in threads:
            th.start()
        for th in threads:
            th.join(timeout=30.0)
        assert clock.now() < fleet.scenario.timing.duration, "the strangers came after the run"
        summary = finish(fleet)
        check_completed(fleet, summary)
        counters = vehicle_counters(summary)
        print(
            f"\n[secure] strangers: {refused}"
            f"\n[secure] insider (vehicle 1's credentials) received per key: {seen}"
            f"\n[secure] insider published {forged_on_2} on vehicle 2's keys (ACL) and {own_on_1}"
            f" on its own; fleet rejected {summary['messages']['rejected_by_reason']}"
            f" (vehicle 1: {counters[1].get('rejected')}, 2: {counters[2].get('rejected')},"
            f" 3: {counters[3].get('rejected')}); deadline misses {summary['deadline_misses']}"
        )
        for name, (was_refused, _err, samples) in refused.items():
            assert was_refused, f"{name}: the session opened (and saw {samples} samples)"
        # what the insider read: its neighbours' plans and the control keys (plus, locally, what it
        # published itself: Zenoh delivers to the publishing session's own subscriptions)
        permitted = {fleet.keys.plan(j, ch) for j in (1, 2, 3) for ch in Channel}
        permitted |= {fleet.keys.ctl("start"), fleet.keys.ctl("stop")}
        permitted |= {key for key, _ in forged_ctl}  # its own forgeries, delivered locally
        assert set(seen) <= permitted, seen
        assert not any("/telemetry/" in k for k in seen), seen
        assert seen.get(fleet.keys.plan(3, Channel.FAST), 0) > 0  # positive control: it can read
        # nothing it forged on vehicle 2's keys reached a vehicle; its own key's garbage did
        check_rejects(summary, expected)
        assert sum(expected.values()) == 2 * own_on_1
        assert counters[1].get("rejected_malformed", 0) == 0  # vehicle 1 hears 2 and 3 only
        assert summary["stop_reason"] == "end of scenario"
        for vid, c in counters.items():  # the forged control reached nobody
            assert c.get("ctl_foreign", 0) == 0, (vid, c)

    until_clean("test_secure_fleet_refuses_strangers_and_confines_insiders", tmp_path, fly)


@pytest.mark.integration
def test_secure_fleet_flies_like_an_open_one(
    tracker: ProcessTracker,
    tmp_path: Path,
) -> None:
    def fly(out: Path) -> None:
        fleet = start_fleet(tracker, out)
        summary = finish(fleet)
        rows = check_completed(fleet, summary)
        check_rejects(summary, {})
        counts: dict[str, Any] = summary["messages"]
        print(
            f"\n[secure] clean run: {len(rows)} telemetry rows, messages {counts},"
            f" deadline misses {summary['deadline_misses']}, solve {summary['solve_ms']}"
        )

    until_clean("test_secure_fleet_flies_like_an_open_one", tmp_path, fly)
