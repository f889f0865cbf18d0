"""Credentials folders and the fleet's access-control list (``bus/credentials.py``).

The ACL is checked against a real Zenoh router in this process, with one client session per
participant holding that participant's credentials: each may publish, subscribe and announce
exactly what the module docstring says, and nothing it forges reaches anyone. Every negative
check is followed by a positive control from the same session to the same receiver, so that
"not received" means "dropped", not "not yet arrived".
"""

from __future__ import annotations

import json
import os
import stat
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

import bus.credentials as cr
from bus.keys import KeyBuilder
from bus.messages import Channel
from bus.zenoh_transport import ZenohTransport
from tests.helpers import wait_until

DEADLINE = 10.0  # s; generous, for a loaded machine
NS = "acltest"
KEYS = KeyBuilder(NS)
# vehicle 1 hears 2 and 3; 2 and 3 hear only 1
NEIGHBOURS = {1: (2, 3), 2: (1,), 3: (1,)}


# -- the ACL, as data -------------------------------------------------------------------------


def test_acl_keys_come_from_the_key_builder() -> None:
    acl = cr.fleet_access_control(NS, NEIGHBOURS)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["v2-publish"]["key_exprs"] == [
        KEYS.plan(2, Channel.FAST), KEYS.plan(2, Channel.SLOW), KEYS.telemetry(2),
    ]  # fmt: skip
    assert rules["v2-token"]["key_exprs"] == [KEYS.alive(2)]
    assert rules["v2-receive"]["key_exprs"] == [
        KEYS.plan(1, Channel.FAST), KEYS.plan(1, Channel.SLOW), KEYS.ctl_all(),
    ]  # fmt: skip
    assert rules["v2-watch"]["key_exprs"] == [KEYS.alive_orchestrator(), KEYS.alive_vehicles()]
    assert rules["orch-publish"]["key_exprs"] == [KEYS.ctl_all()]
    orch_heard = [
        KEYS.telemetry_all(), KEYS.plans(Channel.FAST), KEYS.plans(Channel.SLOW), KEYS.ctl_all(),
    ]  # fmt: skip
    assert rules["orch-subscribe"]["key_exprs"] == orch_heard
    assert rules["orch-receive"]["key_exprs"] == orch_heard
    assert rules["declarations"]["key_exprs"] == [KEYS.everything()]
    # only the orchestrator may put on the control keys
    ctl_writers = [
        r["id"]
        for r in acl["rules"]
        if "put" in r["messages"] and "ingress" in r["flows"] and KEYS.ctl_all() in r["key_exprs"]
    ]
    assert ctl_writers == ["orch-publish"]
    for rule in acl["rules"]:
        assert set(rule["messages"]) <= set(cr.ACL_MESSAGES)
        assert all(k.startswith(f"fleet/{NS}/") for k in rule["key_exprs"])
    assert [s["usernames"] for s in acl["subjects"]] == [
        ["orchestrator"], ["vehicle-1"], ["vehicle-2"], ["vehicle-3"],
    ]  # fmt: skip
    with pytest.raises(ValueError, match="namespace"):
        cr.fleet_access_control("a/b", NEIGHBOURS)


# -- the ACL, enforced by a real router -------------------------------------------------------


class Inbox:
    """Keys received by one session (data, and liveliness changes as ``+key`` / ``-key``)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.keys: list[str] = []

    def data(self, key: str, _payload: bytes) -> None:
        with self._lock:
            self.keys.append(key)

    def token(self, key: str, alive: bool) -> None:
        with self._lock:
            self.keys.append(("+" if alive else "-") + key)

    def has(self, key: str) -> bool:
        with self._lock:
            return key in self.keys

    def snapshot(self) -> set[str]:
        with self._lock:
            return set(self.keys)


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[dict[str, ZenohTransport]]:
    """A secure router and a client session per participant (``orch``, ``v1``..``v3``)."""
    secrets = cr.write_fleet_secrets(tmp_path / "creds", NS, NEIGHBOURS)
    router = ZenohTransport.router(
        security={
            "dictionary_file": secrets.dictionary_file,
            "access_control": secrets.access_control,
        }
    )
    sessions = {"router": router}
    try:
        ep = router.listen_endpoints
        sessions["orch"] = ZenohTransport.client(ep, auth=secrets.orchestrator)
        for vid in (1, 2, 3):
            sessions[f"v{vid}"] = ZenohTransport.client(ep, auth=secrets.vehicle(vid))
        yield sessions
    finally:
        for s in reversed(list(sessions.values())):
            s.close()


def test_each_participant_gets_exactly_its_own_rights(fleet: dict[str, ZenohTransport]) -> None:
    orch, v1, v2, v3 = fleet["orch"], fleet["v1"], fleet["v2"], fleet["v3"]
    got = {name: Inbox() for name in ("orch", "v1", "v2", "v3")}
    for vid, session in ((1, v1), (2, v2), (3, v3)):
        inbox = got[f"v{vid}"]
        for j in (1, 2, 3):  # also the plans it may not hear: the router refuses those
            if j != vid:
                session.subscribe(KEYS.plan(j, Channel.FAST), inbox.data)
        session.subscribe(KEYS.ctl_all(), inbox.data)
        session.subscribe(KEYS.telemetry_all(), inbox.data)  # refused
        session.subscribe_liveliness(KEYS.alive_vehicles(), inbox.token)
        session.subscribe_liveliness(KEYS.alive_orchestrator(), inbox.token)
    orch.subscribe(KEYS.telemetry_all(), got["orch"].data)
    orch.subscribe(KEYS.plans(Channel.FAST), got["orch"].data)  # what --record records
    orch.subscribe(KEYS.ctl_all(), got["orch"].data)
    orch.subscribe_liveliness(KEYS.alive_vehicles(), got["orch"].token)

    # every subscription the positive controls need has reached the publishers
    for session, key in (
        (v2, KEYS.plan(2, Channel.FAST)),
        (v2, KEYS.telemetry(2)),
        (v3, KEYS.plan(3, Channel.FAST)),
        (orch, KEYS.ctl("stop")),
    ):
        assert session.wait_for_subscribers(key, DEADLINE), key
    # forgeries and key misuse first, then a positive control per receiver, same session
    v2.publish(KEYS.plan(1, Channel.FAST), b"forged plan")  # 3 subscribes to it
    v2.publish(KEYS.telemetry(1), b"forged telemetry")  # the orchestrator subscribes
    v2.publish(KEYS.ctl("start"), b"forged start")
    v2.publish(KEYS.fault(1), b"forged fault")
    v2.declare_liveliness(KEYS.alive(1))
    v2.declare_liveliness(KEYS.alive_orchestrator())
    orch.publish(KEYS.plan(1, Channel.FAST), b"the orchestrator forging a plan")
    orch.declare_liveliness(KEYS.alive(3))
    v3.publish(KEYS.telemetry(3), b"real telemetry")
    v3.publish(KEYS.plan(3, Channel.FAST), b"real plan")  # 2 subscribed, but may not hear 3
    v2.publish(KEYS.plan(2, Channel.FAST), b"real plan")
    v2.publish(KEYS.telemetry(2), b"real telemetry")
    v2.declare_liveliness(KEYS.alive(2))

    def arrived(name: str, key: str) -> None:
        wait_until(lambda: got[name].has(key), DEADLINE, message=f"{name} <- {key}")

    for name in ("v1", "v3", "orch"):  # a neighbour's token: how a dead process is noticed
        arrived(name, "+" + KEYS.alive(2))
    arrived("v1", KEYS.plan(2, Channel.FAST))
    arrived("v1", KEYS.plan(3, Channel.FAST))
    arrived("orch", KEYS.telemetry(2))
    arrived("orch", KEYS.telemetry(3))
    arrived("orch", KEYS.plan(2, Channel.FAST))
    arrived("orch", KEYS.plan(3, Channel.FAST))
    # v2's forged orchestrator token came before its own token, on the same link: not passed
    assert not any(got[n].has("+" + KEYS.alive_orchestrator()) for n in ("v1", "v3", "orch"))
    orch.declare_liveliness(KEYS.alive_orchestrator())
    orch.publish(KEYS.ctl("stop"), b"real stop")
    for name in ("v1", "v2", "v3"):
        arrived(name, KEYS.ctl("stop"))
    for name in ("v1", "v3"):
        arrived(name, "+" + KEYS.alive_orchestrator())

    # what reached each session from the others (Zenoh also delivers a session's own
    # publications and tokens to its own subscriptions: those say nothing about the router)
    own = {
        "v1": set(),
        "v2": {
            KEYS.plan(1, Channel.FAST), KEYS.telemetry(1), KEYS.telemetry(2), KEYS.ctl("start"),
            KEYS.fault(1), "+" + KEYS.alive(1), "+" + KEYS.alive(2),
            "+" + KEYS.alive_orchestrator(),
        },
        "v3": {KEYS.telemetry(3)},
        "orch": {KEYS.plan(1, Channel.FAST), KEYS.ctl("stop"), "+" + KEYS.alive(3)},
    }  # fmt: skip
    seen = {name: inbox.snapshot() - own[name] for name, inbox in got.items()}
    print(f"\n[acl] received from the others: { {n: sorted(k) for n, k in seen.items()} }")
    assert seen["v1"] == {
        KEYS.plan(2, Channel.FAST), KEYS.plan(3, Channel.FAST), KEYS.ctl("stop"),
        "+" + KEYS.alive(2), "+" + KEYS.alive_orchestrator(),
    }  # fmt: skip
    assert seen["v2"] == {KEYS.ctl("stop")}
    assert seen["v3"] == {KEYS.ctl("stop"), "+" + KEYS.alive(2), "+" + KEYS.alive_orchestrator()}
    # the real plans and telemetry; neither v2's forged plan nor its forged control
    assert seen["orch"] == {
        KEYS.telemetry(2), KEYS.telemetry(3), KEYS.plan(2, Channel.FAST),
        KEYS.plan(3, Channel.FAST), "+" + KEYS.alive(2),
    }  # fmt: skip


def test_a_stranger_cannot_open_a_session(fleet: dict[str, ZenohTransport]) -> None:
    endpoints = fleet["router"].listen_endpoints
    for auth in (None, cr.Credentials("vehicle-1", "0" * 32), cr.Credentials("mallory", "x")):
        with pytest.raises(zenoh.ZError):
            ZenohTransport.client(endpoints, auth=auth, connect_timeout=1.0).close()


# -- credentials folders ----------------------------------------------------------------------


def _modes(folder: Path) -> dict[str, int]:
    return {p.name: stat.S_IMODE(p.stat().st_mode) for p in [folder, *folder.iterdir()]}


def test_a_router_folder_is_made_once_then_reused(tmp_path: Path) -> None:
    folder = tmp_path / "creds"
    made, created = cr.open_fleet_secrets(folder, vehicles=[3, 1, 2])
    assert created
    assert made.vehicles == (1, 2, 3)
    assert made.neighbours == {1: (2, 3), 2: (1, 3), 3: (1, 2)}
    assert sorted(p.name for p in folder.iterdir()) == [
        "access_control.json", "credentials.txt", "fleet.json", "orchestrator.json",
        "vehicle-1.json", "vehicle-2.json", "vehicle-3.json",
    ]  # fmt: skip
    assert set(_modes(folder).values()) == {0o700, 0o600}
    assert _modes(folder)["creds"] == 0o700
    again, created = cr.open_fleet_secrets(folder)
    assert not created
    assert (again.namespace, again.orchestrator) == (made.namespace, made.orchestrator)
    assert again.vehicle(2) == made.vehicle(2)
    assert again.access_control == made.access_control
    lines = sorted(made.dictionary_file.read_text().split()) if made.dictionary_file else []
    assert [line.split(":")[0] for line in lines] == [
        "orchestrator", "vehicle-1", "vehicle-2", "vehicle-3",
    ]  # fmt: skip
    assert json.loads((folder / "fleet.json").read_text())["namespace"] == made.namespace
    assert made.orchestrator.password not in repr(made)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda f: None, "holds credentials for vehicles"),  # other vehicles asked for
        (lambda f: (f / "vehicle-2.json").unlink(), "incomplete"),
        (lambda f: (f / "credentials.txt").unlink(), "incomplete"),
        (lambda f: os.chmod(f / "vehicle-2.json", 0o644), "chmod 600"),
        (lambda f: os.chmod(f, 0o755), "chmod 700"),
        (lambda f: (f / "fleet.json").write_text("[]"), "not a fleet file"),
        (lambda f: cr.Credentials.generate("vehicle-2").write(f / "vehicle-2.json"), "exactly"),
        (lambda f: cr.Credentials.generate("vehicle-3").write(f / "vehicle-2.json"), "user"),
    ],
)
def test_a_folder_that_does_not_fit_is_refused(
    tmp_path: Path, change: object, message: str
) -> None:
    folder = tmp_path / "creds"
    cr.open_fleet_secrets(folder, vehicles=[1, 2, 3])
    change(folder)  # type: ignore[operator]
    vehicles = [1, 2] if message == "holds credentials for vehicles" else None
    with pytest.raises(ValueError, match=message):
        cr.open_fleet_secrets(folder, vehicles=vehicles)


def test_a_new_folder_needs_vehicles_and_an_empty_place(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="give the vehicles"):
        cr.open_fleet_secrets(tmp_path / "new")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a credentials folder"):
        cr.open_fleet_secrets(tmp_path / "busy", vehicles=[1])
    (tmp_path / "empty").mkdir()
    made, created = cr.open_fleet_secrets(tmp_path / "empty", vehicles=[1], namespace="ns9")
    assert created and made.namespace == "ns9"
    with pytest.raises(ValueError, match="namespace"):
        cr.open_fleet_secrets(tmp_path / "empty", namespace="other")


def test_a_copy_for_another_machine_needs_only_its_files(tmp_path: Path) -> None:
    made = cr.write_fleet_secrets(tmp_path / "creds", NS, NEIGHBOURS)
    copy = tmp_path / "copy"
    copy.mkdir(mode=0o700)
    for name in ("fleet.json", "orchestrator.json", "vehicle-1.json"):
        (copy / name).write_bytes((made.folder / name).read_bytes())
        os.chmod(copy / name, 0o600)
    found = cr.read_fleet_secrets(copy)
    assert found.dictionary_file is None
    assert sorted(found.vehicle_files) == [1]
    assert found.neighbours == made.neighbours
    assert found.coverage_problem({1: (2, 3), 2: (1,), 3: (1,)}) is None
    assert "vehicles [4]" in (found.coverage_problem({1: (2,), 4: ()}) or "")
    assert "hear" in (found.coverage_problem({2: (3,), 3: (2,)}) or "")


def test_a_credentials_file_others_can_read_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "vehicle-1.json"
    cr.Credentials.generate("vehicle-1").write(path)
    assert cr.Credentials.read(path).user == "vehicle-1"
    os.chmod(path, 0o640)
    with pytest.raises(ValueError, match="chmod 600"):
        cr.Credentials.read(path)
