"""Credentials and the access-control list of a secure fleet; no Zenoh object here
(:mod:`bus.zenoh_config` turns them into session configs).

A credentials folder (0700, files 0600) holds ``fleet.json``, the router's ``credentials.txt``,
``orchestrator.json``, one ``vehicle-<id>.json`` per vehicle and ``access_control.json``;
:func:`fleet_access_control` is the default-deny ACL built from :class:`bus.keys.KeyBuilder`.
What each participant may do and the folder's rules: ``docs/transport.md``, "Security".
"""

from __future__ import annotations

import json
import os
import re
import secrets
import stat
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bus.keys import MAX_VEHICLE_ID, KeyBuilder
from bus.messages import Channel

__all__ = [
    "ACL_MESSAGES",
    "DICTIONARY_FILE",
    "FLEET_FILE",
    "ORCHESTRATOR_FILE",
    "ORCHESTRATOR_USER",
    "Credentials",
    "FleetSecrets",
    "all_neighbours",
    "fleet_access_control",
    "open_fleet_secrets",
    "read_fleet_secrets",
    "vehicle_file",
    "vehicle_user",
    "write_fleet_secrets",
]

ORCHESTRATOR_USER = "orchestrator"
"""User name of the orchestrator's credentials (also those of the router it hosts)."""

FLEET_FILE = "fleet.json"
DICTIONARY_FILE = "credentials.txt"
ORCHESTRATOR_FILE = "orchestrator.json"
ACL_FILE = "access_control.json"

ACL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
"""The message kinds zenoh 1.x access control filters (``AclMessage``)."""

_USER_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")


def vehicle_user(vehicle: int) -> str:
    """The user name of vehicle ``vehicle``'s credentials: ``vehicle-<id>``."""
    return f"vehicle-{int(vehicle)}"


def vehicle_file(vehicle: int) -> str:
    """The name of vehicle ``vehicle``'s credentials file in a folder: ``vehicle-<id>.json``."""
    return f"{vehicle_user(vehicle)}.json"


def _private(path: Path, what: str) -> None:
    """ValueError unless ``path`` exists and is accessible to its owner only."""
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise ValueError(f"{path}: {what}: {exc.strerror or exc}") from exc
    if mode & 0o077:
        fix = "700" if stat.S_ISDIR(mode) else "600"
        raise ValueError(
            f"{path}: {what} is accessible to others (mode {stat.S_IMODE(mode):04o});"
            f" chmod {fix} {path}"
        )


@dataclass(frozen=True, slots=True)
class Credentials:
    """A Zenoh user/password pair (``transport/auth/usrpwd``). ``repr`` hides the password."""

    user: str
    password: str

    def __post_init__(self) -> None:
        for name in ("user", "password"):
            value = getattr(self, name)
            if not isinstance(value, str) or _USER_RE.fullmatch(value) is None:
                raise ValueError(f"{name} must be 1-64 characters of [A-Za-z0-9_-]")

    def __repr__(self) -> str:
        return f"Credentials(user={self.user!r}, password=<hidden>)"

    @classmethod
    def generate(cls, user: str) -> Credentials:
        """``user`` with a fresh random password (128 bits, hex)."""
        return cls(user, secrets.token_hex(16))

    def write(self, path: Path) -> None:
        """Write as JSON to ``path``, readable by its owner only (mode 0600)."""
        _write_private(path, json.dumps({"user": self.user, "password": self.password}) + "\n")

    @classmethod
    def read(cls, path: str | os.PathLike[str]) -> Credentials:
        """Read a file written by :meth:`write`; ValueError if it is not one, or if others
        may read it (it must be mode 0600 or stricter)."""
        path = Path(path)
        _private(path, "credentials file")
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a credentials file: {exc}") from exc
        if not isinstance(data, dict) or set(data) != {"user", "password"}:
            raise ValueError(f"{path}: not a credentials file: expected {{user, password}}")
        try:
            return cls(data["user"], data["password"])
        except ValueError as exc:
            raise ValueError(f"{path}: not a credentials file: {exc}") from exc


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)  # also when the file existed with wider permissions


def _rule(rid: str, flow: str, messages: Sequence[str], keys: Sequence[str]) -> dict[str, Any]:
    return {
        "id": rid,
        "permission": "allow",
        "flows": [flow],
        "messages": list(messages),
        "key_exprs": list(keys),
    }


def _policy(rid: str, rules: Iterable[str]) -> dict[str, Any]:
    return {"id": f"{rid}-policy", "rules": list(rules), "subjects": [f"{rid}-user"]}


def fleet_access_control(namespace: str, neighbours: Mapping[int, Sequence[int]]) -> dict[str, Any]:
    """The ``access_control`` block of a secure fleet (pure).

    Default deny; nothing outside ``fleet/<namespace>/`` is allowed to anyone. For each vehicle
    ``i`` (user :func:`vehicle_user`) with neighbours ``neighbours[i]``:

    * ingress ``put`` only on its own keys (plans on both channels, telemetry);
    * ingress ``liveliness_token`` only on its own liveliness key;
    * ingress ``declare_subscriber`` only on its neighbours' plan keys and ``ctl/**``;
      ``declare_liveliness_subscriber`` / ``liveliness_query`` only on the orchestrator's and
      the vehicles' liveliness keys (a neighbour's token vanishing is how a dead process is
      noticed at once);
    * egress ``put`` (samples delivered to it) only from its neighbours' plan keys and
      ``ctl/**``.

    For the orchestrator (user :data:`ORCHESTRATOR_USER`; only filtered when it joins a router
    as a client, the router it hosts is its own session): ingress ``put`` only on ``ctl/**``,
    its liveliness token only on its own key, subscriptions only to telemetry, every vehicle's
    plans on both channels and ``ctl/**`` (what ``fleet live --record`` records) and the
    vehicles' liveliness; egress ``put`` only from those same keys.

    Everyone may receive declarations (``declare_subscriber``, ``declare_liveliness_subscriber``,
    ``liveliness_token``, ``reply``) anywhere in the namespace: they carry key expressions,
    never data, and publishers need them to see their subscribers.
    """
    keys = KeyBuilder(namespace)
    watch = ("declare_liveliness_subscriber", "liveliness_query")
    orch_heard = [keys.telemetry_all(), *(keys.plans(ch) for ch in Channel), keys.ctl_all()]
    rules: list[dict[str, Any]] = [
        _rule(
            "declarations",
            "egress",
            ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_token", "reply"),
            [keys.everything()],
        ),
        _rule("orch-publish", "ingress", ["put"], [keys.ctl_all()]),
        _rule("orch-token", "ingress", ["liveliness_token"], [keys.alive_orchestrator()]),
        _rule("orch-subscribe", "ingress", ["declare_subscriber"], orch_heard),
        _rule("orch-watch", "ingress", watch, [keys.alive_vehicles()]),
        _rule("orch-receive", "egress", ["put"], orch_heard),
    ]
    subjects: list[dict[str, Any]] = [{"id": "orch-user", "usernames": [ORCHESTRATOR_USER]}]
    parts = ("publish", "token", "subscribe", "watch", "receive")
    policies = [_policy("orch", ["declarations", *(f"orch-{r}" for r in parts)])]
    for vid in sorted(neighbours):
        own = [keys.plan(vid, Channel.FAST), keys.plan(vid, Channel.SLOW), keys.telemetry(vid)]
        heard = [keys.plan(j, ch) for j in sorted(neighbours[vid]) for ch in Channel]
        heard.append(keys.ctl_all())
        rid = f"v{vid}"
        rules += [
            _rule(f"{rid}-publish", "ingress", ["put"], own),
            _rule(f"{rid}-token", "ingress", ["liveliness_token"], [keys.alive(vid)]),
            _rule(f"{rid}-subscribe", "ingress", ["declare_subscriber"], heard),
            _rule(
                f"{rid}-watch", "ingress", watch, [keys.alive_orchestrator(), keys.alive_vehicles()]
            ),
            _rule(f"{rid}-receive", "egress", ["put"], heard),
        ]
        subjects.append({"id": f"{rid}-user", "usernames": [vehicle_user(vid)]})
        policies.append(_policy(rid, ["declarations", *(f"{rid}-{r}" for r in parts)]))
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def all_neighbours(vehicles: Iterable[int]) -> dict[int, tuple[int, ...]]:
    """Every vehicle of ``vehicles`` hearing every other one: the neighbours of a credentials
    folder made without a scenario (``fleet router --credentials DIR --vehicles IDS``)."""
    ids = sorted(set(vehicles))
    return {v: tuple(j for j in ids if j != v) for v in ids}


@dataclass(frozen=True, slots=True)
class FleetSecrets:
    """A credentials folder (see the module docstring), as read or written."""

    folder: Path
    namespace: str
    neighbours: dict[int, tuple[int, ...]]  # vehicle id -> the vehicles whose plans it may hear
    orchestrator: Credentials  # the orchestrator's (and its hosted router's) credentials
    dictionary_file: Path | None  # the router's user:password lines (None: not in this copy)
    vehicle_files: dict[int, Path]  # vehicle id -> its credentials file (those in this copy)
    access_control: dict[str, Any]

    @property
    def vehicles(self) -> tuple[int, ...]:
        return tuple(sorted(self.neighbours))

    def vehicle(self, vid: int) -> Credentials:
        return Credentials.read(self.vehicle_files[vid])

    def coverage_problem(self, neighbours: Mapping[int, Sequence[int]]) -> str | None:
        """Why a fleet with these vehicles and ``neighbours`` cannot fly on this folder's
        credentials and ACL, or None."""
        missing = sorted(set(neighbours) - set(self.neighbours))
        if missing:
            return f"{self.folder} has no credentials for vehicles {missing}"
        for vid, nbs in sorted(neighbours.items()):
            unheard = sorted(set(nbs) - set(self.neighbours[vid]))
            if unheard:
                return (
                    f"{self.folder}: its access-control list does not let vehicle {vid} hear"
                    f" vehicles {unheard}"
                )
        return None


def _dictionary(creds: Iterable[Credentials]) -> str:
    return "".join(f"{c.user}:{c.password}\n" for c in creds)


def write_fleet_secrets(
    folder: Path, namespace: str, neighbours: Mapping[int, Sequence[int]]
) -> FleetSecrets:
    """Generate fresh credentials for the orchestrator and every vehicle of ``neighbours`` and
    write a credentials folder (created 0700; existing files are replaced)."""
    keys = KeyBuilder(namespace)  # validates the namespace
    nbs = _checked_neighbours(neighbours, str(folder))
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    orchestrator = Credentials.generate(ORCHESTRATOR_USER)
    creds = {vid: Credentials.generate(vehicle_user(vid)) for vid in sorted(nbs)}
    dictionary = folder / DICTIONARY_FILE
    _write_private(dictionary, _dictionary((orchestrator, *creds.values())))
    orchestrator.write(folder / ORCHESTRATOR_FILE)
    files = {}
    for vid, c in creds.items():
        files[vid] = folder / vehicle_file(vid)
        c.write(files[vid])
    acl = fleet_access_control(keys.namespace, nbs)
    _write_private(folder / ACL_FILE, json.dumps(acl, indent=2) + "\n")
    fleet = {"namespace": keys.namespace, "neighbours": {str(v): list(n) for v, n in nbs.items()}}
    _write_private(folder / FLEET_FILE, json.dumps(fleet, indent=2) + "\n")
    return FleetSecrets(folder, keys.namespace, nbs, orchestrator, dictionary, files, acl)


def _checked_neighbours(raw: object, where: str) -> dict[int, tuple[int, ...]]:
    def vehicle_id(value: object) -> int:
        if isinstance(value, str) and re.fullmatch(r"0|[1-9][0-9]{0,15}", value):
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: vehicle id {value!r} is not an integer")
        if not 0 <= value <= MAX_VEHICLE_ID:
            raise ValueError(f"{where}: vehicle id {value} is out of [0, {MAX_VEHICLE_ID}]")
        return value

    if not isinstance(raw, Mapping) or not raw:
        raise ValueError(f"{where}: needs at least one vehicle")
    out: dict[int, tuple[int, ...]] = {}
    for key, value in raw.items():
        vid = vehicle_id(key)
        if isinstance(value, str | bytes) or not isinstance(value, Sequence):
            raise ValueError(f"{where}: the neighbours of vehicle {vid} are not a list")
        out[vid] = tuple(sorted({vehicle_id(j) for j in value} - {vid}))
    for vid, nbs in out.items():
        unknown = sorted(set(nbs) - set(out))
        if unknown:
            raise ValueError(f"{where}: vehicle {vid} hears undefined vehicles {unknown}")
    return dict(sorted(out.items()))


def read_fleet_secrets(folder: Path) -> FleetSecrets:
    """Read a credentials folder; ValueError (saying what is wrong and with which file) if it
    is not one or if others may read it. A copy may lack the router's dictionary and the
    files of vehicles that run elsewhere; ``fleet.json`` and ``orchestrator.json`` it needs."""
    _private(folder, "credentials folder")
    fleet_path = folder / FLEET_FILE
    _private(fleet_path, "fleet file")
    try:
        data = json.loads(fleet_path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{fleet_path}: not a fleet file: {exc}") from exc
    if not isinstance(data, dict) or set(data) != {"namespace", "neighbours"}:
        raise ValueError(f"{fleet_path}: not a fleet file: expected {{namespace, neighbours}}")
    try:
        keys = KeyBuilder(data["namespace"])
    except ValueError as exc:
        raise ValueError(f"{fleet_path}: {exc}") from exc
    nbs = _checked_neighbours(data["neighbours"], str(fleet_path))
    orchestrator = Credentials.read(folder / ORCHESTRATOR_FILE)
    if orchestrator.user != ORCHESTRATOR_USER:
        raise ValueError(f"{folder / ORCHESTRATOR_FILE}: user is not {ORCHESTRATOR_USER!r}")
    files: dict[int, Path] = {}
    for vid in nbs:
        path = folder / vehicle_file(vid)
        if path.exists():
            if Credentials.read(path).user != vehicle_user(vid):
                raise ValueError(f"{path}: user is not {vehicle_user(vid)!r}")
            files[vid] = path
    dictionary = folder / DICTIONARY_FILE
    if dictionary.exists():
        _private(dictionary, "router dictionary")
    acl = fleet_access_control(keys.namespace, nbs)
    return FleetSecrets(
        folder,
        keys.namespace,
        nbs,
        orchestrator,
        dictionary if dictionary.exists() else None,
        files,
        acl,
    )


def open_fleet_secrets(
    folder: Path, vehicles: Sequence[int] | None = None, namespace: str | None = None
) -> tuple[FleetSecrets, bool]:
    """The credentials folder ``folder`` for a router: reused if it holds one (``vehicles`` and
    ``namespace``, if given, must be the ones it was made for, and it must be complete: the
    router's dictionary and every vehicle's file), else created (``folder`` missing or empty)
    for ``vehicles`` (required then), each hearing all the others, under ``namespace`` (a fresh
    random one if None). Returns the folder and whether it was created. ValueError for anything
    else (a folder holding other files, a mismatch)."""
    if (folder / FLEET_FILE).exists():
        found = read_fleet_secrets(folder)
        if vehicles is not None and set(vehicles) != set(found.vehicles):
            raise ValueError(
                f"{folder} holds credentials for vehicles {list(found.vehicles)}, not"
                f" {sorted(set(vehicles))}: use another folder, or delete this one to start over"
            )
        if namespace is not None and namespace != found.namespace:
            raise ValueError(
                f"{folder} was made for namespace {found.namespace!r}, not {namespace!r}"
            )
        lacking = [vehicle_file(v) for v in found.vehicles if v not in found.vehicle_files]
        if found.dictionary_file is None:
            lacking.insert(0, DICTIONARY_FILE)
        if lacking:
            raise ValueError(f"{folder} is incomplete (no {', '.join(lacking)})")
        assert found.dictionary_file is not None
        creds = [found.orchestrator, *(found.vehicle(v) for v in found.vehicles)]
        if sorted(found.dictionary_file.read_text().split()) != sorted(_dictionary(creds).split()):
            raise ValueError(
                f"{found.dictionary_file} does not hold exactly the folder's credentials"
            )
        return found, False
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise ValueError(f"{folder} exists and is not a credentials folder (no {FLEET_FILE})")
    if not vehicles:
        raise ValueError(f"{folder} does not exist yet: give the vehicles to make credentials for")
    ns = namespace if namespace is not None else f"f{uuid.uuid4().hex[:10]}"
    return write_fleet_secrets(folder, ns, all_neighbours(vehicles)), True
