"""The security of a live run and its Zenoh session (:mod:`bus.credentials`).

Hosting (no ``connect``): the router requires user/password authentication and enforces the
fleet's access-control list, with the credentials of a credentials folder or fresh ones per run
in ``secrets_dir`` (a temporary folder by default). Joining a router (``connect``): the
orchestrator authenticates with the folder's orchestrator credentials. ``secure=False`` is the
unsafe ``--insecure``: whoever reaches the router can read and steer the fleet.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

from agents.scenario import Scenario
from bus.credentials import FleetSecrets, write_fleet_secrets
from bus.keys import KeyBuilder
from bus.zenoh_config import tcp_answers
from bus.zenoh_transport import ZenohError, ZenohTransport
from orchestrator.live_context import LiveError, LiveOptions


@dataclass(frozen=True, slots=True)
class Connection:
    """The orchestrator's Zenoh session, the endpoints the vehicles connect to and the
    credentials they get (None: insecure)."""

    transport: ZenohTransport
    endpoints: tuple[str, ...]
    secrets: FleetSecrets | None


def check_join(opts: LiveOptions) -> None:
    """LiveError when the options join a router securely without a credentials folder."""
    if opts.secure and opts.connect and opts.credentials is None:
        raise LiveError("joining a router securely needs a credentials folder")


def open_connection(opts: LiveOptions, keys: KeyBuilder, scenario: Scenario) -> Connection:
    """Join the router of ``opts.connect``, or host one (on ``opts.listen``, default a free
    loopback port); LiveError when the router refuses the session."""
    if opts.connect:
        secrets = opts.credentials if opts.secure else None
        try:
            transport = ZenohTransport.client(
                opts.connect,
                allow_remote=opts.allow_remote,
                blocking_keys=(keys.ctl_all(),),
                auth=secrets.orchestrator if secrets is not None else None,
                tls=opts.tls,
            )
        except ZenohError:
            raise LiveError(refusal(opts.connect, secure=secrets is not None)) from None
        return Connection(transport, opts.connect, secrets)
    security, secrets = hosted_security(opts, keys.namespace, scenario)
    transport = ZenohTransport.router(
        opts.listen or None,
        allow_remote=opts.allow_remote,
        blocking_keys=(keys.ctl_all(),),
        security=security,
        tls=opts.tls,
    )
    return Connection(transport, transport.listen_endpoints, secrets)


def hosted_security(
    opts: LiveOptions, namespace: str, scenario: Scenario
) -> tuple[dict[str, object] | None, FleetSecrets | None]:
    """The hosted router's authentication and ACL (keyword arguments of
    ``bus.zenoh_config.router_config``) and the credentials behind them: the credentials
    folder's, or fresh credentials for the router and every vehicle
    (``bus.credentials.write_fleet_secrets``); ``(None, None)`` when insecure."""
    if not opts.secure:
        return None, None
    if opts.credentials is not None:
        secrets = opts.credentials
        if secrets.dictionary_file is None:
            raise LiveError(f"{secrets.folder}: no router dictionary to host with")
    else:
        folder = opts.secrets_dir
        if folder is None:
            folder = Path(tempfile.mkdtemp(prefix="fleet-secrets-"))
        neighbours = {vid: scenario.neighbours(vid) for vid in scenario.vehicle_ids}
        secrets = write_fleet_secrets(folder, namespace, neighbours)
    security: dict[str, object] = {
        "auth": secrets.orchestrator,
        "dictionary_file": secrets.dictionary_file,
        "access_control": secrets.access_control,
    }
    return security, secrets


def refusal(endpoints: tuple[str, ...], *, secure: bool) -> str:
    """Why joining the router at ``endpoints`` failed, as far as can be told from here."""
    where = ", ".join(endpoints)
    if any(tcp_answers(ep) for ep in endpoints):
        why = (
            "wrong or missing credentials, or a TLS certificate that does not verify"
            if secure
            else "it requires credentials (pass --credentials DIR), or TLS settings differ"
        )
        return f"the router at {where} accepts connections but refused this session: {why}"
    return f"no router answers at {where}"
