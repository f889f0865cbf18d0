"""Every Zenoh config the project builds stays on loopback and never scouts by multicast, and a
live session really binds nothing but 127.0.0.1 (checked against the kernel's socket tables)."""

from __future__ import annotations

import inspect
import ipaddress
import os
import re
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import bus.zenoh_config as zc
from bus.zenoh_transport import ZenohTransport
from tests.helpers import wait_until
from tests.integration.sockets import Sock, sockets_of

LOOPBACK_EP = re.compile(r"(tcp|tls)/127\.0\.0\.1:[0-9]+")
TLS = zc.TlsFiles(ca=Path("ca.pem"), cert=Path("router.pem"), key=Path("router.key"))

# Every public function of bus.zenoh_config that returns a zenoh.Config, with the calls that
# exercise it. test_every_config_builder_is_covered fails when a builder is added here
# without cases.
P1, P2 = 21001, 21002
BUILDER_CASES: dict[str, list[Callable[[], Any]]] = {
    "router_config": [
        lambda: zc.router_config([zc.loopback_endpoint(P1)]),
        lambda: zc.router_config([f"tcp/127.0.0.1:{P1}", f"tcp/localhost:{P2}"]),
        lambda: zc.router_config([zc.loopback_endpoint(P1)], connect=[zc.loopback_endpoint(P2)]),
        lambda: zc.router_config([f"tls/localhost:{P1}"], tls=TLS),
    ],
    "client_config": [
        lambda: zc.client_config([zc.loopback_endpoint(P1)]),
        lambda: zc.client_config([f"tcp/localhost:{P1}"], connect_timeout=1.0),
        lambda: zc.client_config([zc.loopback_endpoint(P1), zc.loopback_endpoint(P2)]),
        lambda: zc.client_config([f"tls/127.0.0.1:{P1}"], tls=zc.TlsFiles(ca=TLS.ca)),
    ],
}
ALL_CASES = [
    pytest.param(case, id=f"{name}-{i}")
    for name, cases in BUILDER_CASES.items()
    for i, case in enumerate(cases)
]

ANY_IPV4 = "0.0.0.0"  # every interface: what the project must never listen on
ANY_IPV6 = "[::]"
ZENOH_MULTICAST_GROUP = "224.0.0.224"  # the scouting group every config must keep off

BAD_ENDPOINTS = [
    f"tcp/{ANY_IPV4}:7447",
    f"tcp/{ANY_IPV6}:7447",
    "tcp/[::1]:7447",
    "tcp/192.168.1.10:7447",
    "tcp/example.com:7447",
    "udp/127.0.0.1:7447",
    f"udp/{ZENOH_MULTICAST_GROUP}:7446",
    "tls/192.168.1.10:7447",
    "tls/[::1]:7447",
    "tcp/127.0.0.1:0",
    "tcp/127.0.0.1:70000",
    "tcp/127.0.0.1",
    "tcp/127.0.0.1:7447#iface=eth0",
    "tcp/127.0.0.1:7447?prio=1",
    "127.0.0.1:7447",
    "",
]


def test_every_config_builder_is_covered() -> None:
    builders = {
        name
        for name, fn in inspect.getmembers(zc, inspect.isfunction)
        if not name.startswith("_")
        and fn.__module__ == zc.__name__
        and "Config" in str(inspect.signature(fn).return_annotation)
    }
    assert builders == set(BUILDER_CASES)


@pytest.mark.parametrize("build", ALL_CASES)
def test_built_config_is_loopback_only_without_multicast(build: Callable[[], Any]) -> None:
    settings = zc.effective_settings(build())
    assert settings["scouting/multicast/enabled"] is False
    assert settings["scouting/gossip/enabled"] is False
    assert settings["transport/shared_memory/enabled"] is False
    assert settings["mode"] in ("router", "client")
    for ep in settings["listen/endpoints"] + settings["connect/endpoints"]:
        assert LOOPBACK_EP.fullmatch(ep), ep
    if settings["mode"] == "router":
        assert settings["listen/endpoints"]
    else:
        assert settings["listen/endpoints"] == []
        assert settings["connect/endpoints"]


@pytest.mark.parametrize(
    ("mode", "kwargs"),
    [
        ("router", {"listen": ["tcp/127.0.0.1:21001"]}),
        ("router", {"listen": ["tcp/localhost:21001"], "connect": ["tcp/127.0.0.1:21002"]}),
        ("client", {"connect": ["tcp/localhost:21001"]}),
        ("router", {"listen": [f"tcp/{ANY_IPV4}:21001"], "allow_remote": True}),
        ("client", {"connect": ["tcp/10.1.2.3:7447"], "allow_remote": True}),
    ],
)
def test_config_dict_is_what_the_config_holds(mode: str, kwargs: dict[str, Any]) -> None:
    settings = zc.config_dict(mode, **kwargs)
    assert settings["scouting/multicast/enabled"] is False  # also with allow_remote
    assert settings["scouting/gossip/enabled"] is False
    assert settings["transport/shared_memory/enabled"] is False
    build = zc.router_config if mode == "router" else zc.client_config
    args = dict(kwargs)
    config = build(args.pop("listen" if mode == "router" else "connect"), **args)
    effective = zc.effective_settings(config)
    for key, value in effective.items():
        assert settings[key] == value, key
    for ep in settings["listen/endpoints"]:
        assert "localhost" not in ep  # normalised to 127.0.0.1


@pytest.mark.parametrize("endpoint", BAD_ENDPOINTS)
def test_non_loopback_endpoints_rejected(endpoint: str) -> None:
    with pytest.raises(ValueError):
        zc.validate_endpoint(endpoint)
    with pytest.raises(ValueError):
        zc.router_config([endpoint])
    with pytest.raises(ValueError):
        zc.client_config([endpoint])
    with pytest.raises(ValueError):
        zc.router_config([zc.loopback_endpoint(P1)], connect=[endpoint])


def test_allow_remote_permits_other_hosts_but_never_multicast() -> None:
    endpoint = f"tcp/{ANY_IPV4}:7447"
    assert zc.validate_endpoint(endpoint, allow_remote=True) == endpoint
    v6 = f"tcp/{ANY_IPV6}:7447"
    assert zc.validate_endpoint(v6, allow_remote=True) == v6
    assert zc.validate_endpoint("tcp/fleet-host:7447", allow_remote=True) == "tcp/fleet-host:7447"
    zc.router_config([f"tcp/{ANY_IPV4}:7447"], allow_remote=True)
    for bad in (
        f"tcp/{ZENOH_MULTICAST_GROUP}:7446",
        f"udp/{ZENOH_MULTICAST_GROUP}:7446",
        "tcp/[ff02::1]:7447",
    ):
        with pytest.raises(ValueError):
            zc.validate_endpoint(bad, allow_remote=True)
    for bad in ("tcp/127.0.0.1:0", "tcp/host:7447#x", "ws/host:80"):
        with pytest.raises(ValueError):
            zc.validate_endpoint(bad, allow_remote=True)


def test_mode_and_endpoint_requirements() -> None:
    with pytest.raises(ValueError):
        zc.config_dict("peer", listen=["tcp/127.0.0.1:21001"])
    with pytest.raises(ValueError):
        zc.router_config([])
    with pytest.raises(ValueError):
        zc.client_config([])
    with pytest.raises(ValueError):
        zc.config_dict("client", listen=["tcp/127.0.0.1:21001"], connect=["tcp/127.0.0.1:21002"])
    with pytest.raises(ValueError):
        zc.router_config("tcp/127.0.0.1:21001")  # one string, not a sequence


def test_free_port_and_loopback_endpoint() -> None:
    for _ in range(20):
        port = zc.free_port()
        assert zc.PORT_RANGE[0] <= port <= zc.PORT_RANGE[1] < 32768
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", port))  # it was free
    assert zc.loopback_endpoint(21001) == "tcp/127.0.0.1:21001"
    with pytest.raises(ValueError):
        zc.loopback_endpoint(0)


# -- the live check ----------------------------------------------------------------------------


def own_sockets() -> list[Sock]:
    """The TCP and UDP sockets (IPv4 and IPv6) of this process."""
    return sockets_of(os.getpid())


@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc/net")
def test_live_sessions_bind_only_loopback() -> None:
    before = {s.inode for s in own_sockets()}
    router = ZenohTransport.router()
    try:
        client = ZenohTransport.client(router.listen_endpoints)
        try:
            got: list[bytes] = []
            router.subscribe("loopback/check", lambda key, payload: got.append(payload))
            assert client.wait_for_subscribers("loopback/check", timeout=10.0)
            client.publish("loopback/check", b"ping")
            wait_until(lambda: got == [b"ping"], timeout=10.0)

            port = int(router.listen_endpoints[0].rsplit(":", 1)[1])
            socks = own_sockets()
            new = [s for s in socks if s.inode not in before]
            loopback = ipaddress.ip_address("127.0.0.1")
            # Every listening TCP socket of this process is on 127.0.0.1; Zenoh added exactly
            # the router's (the client listens on nothing).
            assert [s for s in socks if s.listening and s.local != loopback] == []
            assert [(s.local, s.local_port) for s in new if s.listening] == [(loopback, port)]
            # Every TCP connection of this process is loopback on both ends.
            for s in socks:
                if s.table.startswith("tcp") and not s.listening:
                    assert s.local.is_loopback and s.remote.is_loopback, s
            assert any(s.table.startswith("tcp") and not s.listening for s in new)
            # No UDP socket at all from Zenoh (no scouting), and none of this process on a
            # wildcard or multicast address.
            assert [s for s in new if s.table.startswith("udp")] == []
            for s in socks:
                if s.table.startswith("udp"):
                    assert s.local.is_loopback and not s.local.is_multicast, s
        finally:
            client.close()
    finally:
        router.close()

    def released() -> bool:
        return not any(s.listening and s.local_port == port for s in own_sockets())

    wait_until(released, timeout=10.0, message="the router still listens after close")
