"""The one place that builds Zenoh configurations for the fleet.

One router listening on an explicit endpoint, every vehicle a client; multicast scouting,
gossip and shared memory off in every config; loopback-only endpoints unless
``allow_remote``; user/password authentication, the access-control list and TLS when asked.
:func:`config_dict` is pure (what is inserted into ``zenoh.Config()``). The topology, the
endpoint rules and the security settings, and why: ``docs/transport.md``.
"""

from __future__ import annotations

import ipaddress
import json
import os
import random
import re
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from bus.credentials import Credentials

__all__ = [
    "DEFAULT_CONNECT_TIMEOUT",
    "MAX_MESSAGE_SIZE",
    "PORT_RANGE",
    "TlsFiles",
    "client_config",
    "config_dict",
    "effective_settings",
    "free_port",
    "loopback_endpoint",
    "router_config",
    "security_settings",
    "tcp_answers",
    "validate_endpoint",
]

PORT_RANGE = (20000, 32000)
"""Ports :func:`free_port` picks from: below the kernel's ephemeral range (32768-60999), so a
port chosen here cannot collide with the source port of some outgoing connection."""

MAX_MESSAGE_SIZE = 128 * 1024
"""Bytes: the largest Zenoh message any fleet session accepts (twice the codec's payload cap,
so a payload just over the cap still reaches the codec and is counted as OVERSIZE)."""

DEFAULT_CONNECT_TIMEOUT = 10.0
"""Seconds a client keeps retrying to reach the router before ``zenoh.open`` fails."""

_LOOPBACK_HOSTS = {"127.0.0.1": "127.0.0.1", "localhost": "127.0.0.1"}
_LOOPBACK_RE = re.compile(r"(tcp|tls)/(127\.0\.0\.1|localhost):([0-9]{1,5})")
_REMOTE_RE = re.compile(r"(tcp|tls|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})")

_MODES = ("router", "client")

# The settings every config gets, whatever the mode (insert_json5 paths -> values).
_BASE_SETTINGS: dict[str, Any] = {
    "scouting/multicast/enabled": False,
    "scouting/multicast/listen": False,
    "scouting/gossip/enabled": False,
    # Nothing is scouted, so do not wait for scouting: zenoh.open of a router otherwise sleeps
    # for the default delay (500 ms).
    "scouting/delay": 0,
    "transport/shared_memory/enabled": False,
    "adminspace/enabled": False,
    # A DROP-congestion sample (plans) is dropped only once the TX queue has stayed full for
    # this long (microseconds; Zenoh's default is 1 ms, which a loaded machine's scheduling
    # hiccups exceed, losing samples when nothing is congested). While a link stays congested,
    # Zenoh drops further samples at once, so a stalled receiver costs one such wait.
    "transport/link/tx/queue/congestion_control/drop/wait_before_drop": 50_000,
    # The largest message a session reassembles from fragments (Zenoh's default is 1 GiB).
    # Every fleet message is far smaller (the codec caps payloads at 64 KiB); anything larger
    # is dropped by Zenoh at the first hop (the router), before it is copied to any vehicle.
    "transport/link/rx/max_message_size": MAX_MESSAGE_SIZE,
}


@dataclass(frozen=True, slots=True)
class TlsFiles:
    """PEM files of the TLS link (see the module docstring). ``ca``: the certificate authority
    a client verifies the router's certificate against; ``cert`` / ``key``: the certificate and
    private key a router listening on ``tls/`` presents."""

    ca: Path | None = None
    cert: Path | None = None
    key: Path | None = None

    def settings(self, mode: str, listen: Sequence[str], connect: Sequence[str]) -> dict[str, Any]:
        """The ``transport/link/tls`` settings for a session of ``mode`` with these (canonical)
        endpoints; ValueError for files missing for a ``tls/`` endpoint, or given without one."""
        tls_listen = any(e.startswith("tls/") for e in listen)
        tls_connect = any(e.startswith("tls/") for e in connect)
        if not (tls_listen or tls_connect):
            raise ValueError("TLS files given, but no endpoint is tls/<host>:<port>")
        out: dict[str, Any] = {}
        if tls_listen:
            if self.cert is None or self.key is None:
                raise ValueError("a router listening on tls/ needs a certificate and its key")
            out["transport/link/tls/listen_certificate"] = os.fspath(self.cert)
            out["transport/link/tls/listen_private_key"] = os.fspath(self.key)
        elif mode == "client" and (self.cert is not None or self.key is not None):
            raise ValueError("a client presents no certificate (only routers listen on tls/)")
        if tls_connect:
            if self.ca is None:
                raise ValueError("connecting to tls/ needs the CA certificate to verify against")
            out["transport/link/tls/root_ca_certificate"] = os.fspath(self.ca)
            out["transport/link/tls/verify_name_on_connect"] = True
        return out


def _check_port(endpoint: str, text: str) -> int:
    port = int(text)
    if not 1 <= port <= 65535:
        raise ValueError(f"endpoint {endpoint!r}: port must be in [1, 65535], got {port}")
    return port


def validate_endpoint(endpoint: str, *, allow_remote: bool = False) -> str:
    """Return ``endpoint`` in canonical form, or raise ValueError.

    Without ``allow_remote`` only ``tcp/127.0.0.1:<port>`` and ``tcp/localhost:<port>`` (or the
    same with ``tls/``) are accepted, and ``localhost`` is rewritten to ``127.0.0.1``. With ``allow_remote``,
    ``<tcp|tls|quic>/<host>:<port>`` with any host name, IPv4 or ``[IPv6]`` address is accepted,
    except multicast addresses. Endpoint metadata (``?...``/``#...``) is never accepted.
    """
    if not isinstance(endpoint, str):
        raise ValueError(f"endpoint must be a string, got {endpoint!r}")
    m = _LOOPBACK_RE.fullmatch(endpoint)
    if m is not None:
        port = _check_port(endpoint, m.group(3))
        return f"{m.group(1)}/{_LOOPBACK_HOSTS[m.group(2)]}:{port}"
    if not allow_remote:
        raise ValueError(
            f"endpoint {endpoint!r} is not tcp/127.0.0.1:<port> or tls/127.0.0.1:<port> (pass "
            "allow_remote=True for a multi-machine fleet)"
        )
    m = _REMOTE_RE.fullmatch(endpoint)
    if m is None:
        raise ValueError(f"endpoint {endpoint!r} is not <tcp|tls|quic>/<host>:<port>")
    proto, host, port_text = m.groups()
    port = _check_port(endpoint, port_text)
    try:
        addr = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        addr = None  # a host name
    if addr is not None and addr.is_multicast:
        raise ValueError(f"endpoint {endpoint!r}: multicast addresses are not allowed")
    return f"{proto}/{host}:{port}"


def _endpoints(what: str, endpoints: Sequence[str], allow_remote: bool) -> list[str]:
    if isinstance(endpoints, str):
        raise ValueError(f"{what} endpoints must be a sequence of strings, not one string")
    return [validate_endpoint(e, allow_remote=allow_remote) for e in endpoints]


def config_dict(
    mode: str,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    allow_remote: bool = False,
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT,
    auth: Credentials | None = None,
    dictionary_file: str | os.PathLike[str] | None = None,
    access_control: Mapping[str, Any] | None = None,
    tls: TlsFiles | None = None,
) -> dict[str, Any]:
    """The settings (``insert_json5`` path -> JSON value) a config of ``mode`` gets.

    ``mode`` is ``"router"`` (needs at least one ``listen`` endpoint; ``connect`` may name other
    routers of a multi-machine fleet) or ``"client"`` (needs at least one ``connect`` endpoint
    and listens on nothing). Pure: no Zenoh object is created. Raises ValueError for an invalid
    mode or endpoint (see :func:`validate_endpoint`).

    Security (see the module docstring): ``auth`` is the session's own user/password
    (``transport/auth/usrpwd``); a router may also get ``dictionary_file`` (the credentials it
    accepts; then it refuses any session without valid ones) and ``access_control`` (the
    ``access_control`` block, e.g. from :func:`bus.credentials.fleet_access_control`). A
    client takes only ``auth``. ``tls``: the PEM files of ``tls/`` endpoints (required with
    one, refused without). None of them is set by default.
    """
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
    listen_eps = _endpoints("listen", listen, allow_remote)
    connect_eps = _endpoints("connect", connect, allow_remote)
    if not (isinstance(connect_timeout, int | float) and 0 < connect_timeout < 1e6):
        raise ValueError(f"connect_timeout must be > 0 seconds, got {connect_timeout!r}")
    settings: dict[str, Any] = {"mode": mode, **_BASE_SETTINGS}
    if mode == "router":
        if not listen_eps:
            raise ValueError("a router needs at least one listen endpoint")
        settings["listen/endpoints"] = listen_eps
        settings["listen/exit_on_failure"] = True  # a port already taken fails zenoh.open
        settings["connect/endpoints"] = connect_eps
    else:
        if listen_eps:
            raise ValueError("a client does not listen")
        if not connect_eps:
            raise ValueError("a client needs at least one connect endpoint")
        settings["listen/endpoints"] = []
        settings["connect/endpoints"] = connect_eps
        # Retry quickly until the router is up (vehicles may start before it accepts), then
        # fail zenoh.open instead of running disconnected.
        settings["connect/timeout_ms"] = round(connect_timeout * 1000)
        settings["connect/exit_on_failure"] = True
        settings["connect/retry"] = {
            "period_init_ms": 50,
            "period_max_ms": 500,
            "period_increase_factor": 2,
        }
        if dictionary_file is not None or access_control is not None:
            raise ValueError("dictionary_file and access_control are router settings")
    if auth is not None:
        if not isinstance(auth, Credentials):
            raise ValueError(f"auth must be Credentials, got {type(auth).__name__}")
        settings["transport/auth/usrpwd/user"] = auth.user
        settings["transport/auth/usrpwd/password"] = auth.password
    if dictionary_file is not None:
        settings["transport/auth/usrpwd/dictionary_file"] = os.fspath(dictionary_file)
    if access_control is not None:
        settings["access_control"] = dict(access_control)
    if tls is not None:
        settings.update(tls.settings(mode, listen_eps, connect_eps))
    elif any(e.startswith("tls/") for e in [*listen_eps, *connect_eps]):
        raise ValueError("tls/ endpoints need TLS files (a CA, or a certificate and its key)")
    return settings


def _build_config(settings: Mapping[str, Any]) -> zenoh.Config:
    """A ``zenoh.Config``: Zenoh's defaults with each of ``settings`` inserted on top."""
    config = zenoh.Config()
    for path, value in settings.items():
        config.insert_json5(path, json.dumps(value))
    return config


def router_config(
    listen: Sequence[str],
    *,
    connect: Sequence[str] = (),
    allow_remote: bool = False,
    auth: Credentials | None = None,
    dictionary_file: str | os.PathLike[str] | None = None,
    access_control: Mapping[str, Any] | None = None,
    tls: TlsFiles | None = None,
) -> zenoh.Config:
    """Config of the fleet's router: listens on ``listen`` (``connect``: other routers, for a
    multi-machine fleet), no scouting, no shared memory; optionally authentication, an ACL and
    TLS (see :func:`config_dict`)."""
    return _build_config(
        config_dict(
            "router",
            listen=listen,
            connect=connect,
            allow_remote=allow_remote,
            auth=auth,
            dictionary_file=dictionary_file,
            access_control=access_control,
            tls=tls,
        )
    )


def client_config(
    connect: Sequence[str],
    *,
    allow_remote: bool = False,
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT,
    auth: Credentials | None = None,
    tls: TlsFiles | None = None,
) -> zenoh.Config:
    """Config of a vehicle (or any other participant): a client connected to the router at
    ``connect``, listening on nothing, no scouting, no shared memory. ``zenoh.open`` retries for
    up to ``connect_timeout`` seconds, then fails. ``auth``: the client's credentials, for a
    router that requires them; ``tls``: the CA to verify a ``tls/`` router against."""
    return _build_config(
        config_dict(
            "client",
            connect=connect,
            allow_remote=allow_remote,
            connect_timeout=connect_timeout,
            auth=auth,
            tls=tls,
        )
    )


def effective_settings(config: zenoh.Config) -> dict[str, Any]:
    """The security-relevant settings of a built config, read back from it: ``mode``,
    ``listen/endpoints``, ``connect/endpoints``, ``scouting/multicast/enabled``,
    ``scouting/gossip/enabled``, ``transport/shared_memory/enabled``."""
    keys = (
        "mode",
        "listen/endpoints",
        "connect/endpoints",
        "scouting/multicast/enabled",
        "scouting/gossip/enabled",
        "transport/shared_memory/enabled",
    )
    return {key: json.loads(config.get_json(key)) for key in keys}


def free_port(host: str = "127.0.0.1", *, attempts: int = 200) -> int:
    """A TCP port in :data:`PORT_RANGE` that nothing is bound to on ``host`` right now.

    Only a hint (someone may take it before it is used): callers should retry with another port
    if binding fails. Raises RuntimeError if no free port is found in ``attempts`` tries.
    """
    low, high = PORT_RANGE
    rng = random.Random()
    for _ in range(attempts):
        port = rng.randint(low, high)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            try:
                sock.bind((host, port))
            except OSError:
                continue
        return port
    raise RuntimeError(f"no free TCP port found on {host} in {PORT_RANGE}")


def tcp_answers(endpoint: str, timeout: float = 2.0) -> bool:
    """Whether something accepts TCP connections at ``endpoint``'s host and port (a
    ``tcp``/``tls`` endpoint; the connection is closed at once). Tells a router that refused a
    session (wrong credentials, a certificate that does not verify) from no router at all."""
    m = _REMOTE_RE.fullmatch(endpoint)
    if m is None or m.group(1) == "quic":
        return False
    try:
        with socket.create_connection((m.group(2).strip("[]"), int(m.group(3))), timeout):
            return True
    except (OSError, ValueError):
        return False


def loopback_endpoint(port: int) -> str:
    """``tcp/127.0.0.1:<port>``."""
    if isinstance(port, bool) or not isinstance(port, int):
        raise ValueError(f"port must be an int, got {port!r}")
    return validate_endpoint(f"tcp/127.0.0.1:{port}")


def security_settings(config: zenoh.Config) -> dict[str, Any]:
    """The authentication, access-control and TLS settings of a built config, read back from it
    (never the password): ``user``, ``password_set``, ``dictionary_file``, ``acl_enabled``,
    ``acl_default``, ``tls_ca``, ``tls_certificate``."""
    usrpwd = json.loads(config.get_json("transport/auth/usrpwd"))
    acl = json.loads(config.get_json("access_control"))
    tls = json.loads(config.get_json("transport/link/tls"))
    return {
        "user": usrpwd.get("user"),
        "password_set": usrpwd.get("password") is not None,
        "dictionary_file": usrpwd.get("dictionary_file"),
        "acl_enabled": bool(acl.get("enabled")),
        "acl_default": acl.get("default_permission"),
        "tls_ca": tls.get("root_ca_certificate"),
        "tls_certificate": tls.get("listen_certificate"),
    }
