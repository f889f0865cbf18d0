"""TLS links (``tls/<host>:<port>``): the installed zenoh build has them, and the fleet's configs
use them as documented in ``bus/zenoh_config.py``. Certificates are made with ``openssl`` for
each test run (skipped without it); every session is on 127.0.0.1."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

import bus.zenoh_config as zc
from bus.zenoh_transport import ZenohError, ZenohTransport
from tests.helpers import make_tls_files, wait_until

DEADLINE = 10.0


@pytest.fixture(scope="module")
def tls(tmp_path_factory: pytest.TempPathFactory) -> zc.TlsFiles:
    files = make_tls_files(tmp_path_factory.mktemp("tls"))
    if files is None:
        pytest.skip("needs the openssl command to make test certificates")
    return files


@pytest.fixture
def router(tls: zc.TlsFiles) -> Iterator[ZenohTransport]:
    port = zc.free_port()
    t = ZenohTransport.router([f"tls/127.0.0.1:{port}"], tls=replace(tls, ca=None))
    try:
        yield t
    finally:
        t.close()


def test_tls_settings_are_checked_against_the_endpoints(tls: zc.TlsFiles) -> None:
    router = zc.config_dict("router", listen=["tls/localhost:21001"], tls=tls)
    assert router["listen/endpoints"] == ["tls/127.0.0.1:21001"]
    assert router["transport/link/tls/listen_certificate"] == str(tls.cert)
    assert router["transport/link/tls/listen_private_key"] == str(tls.key)
    client = zc.config_dict(
        "client", connect=["tls/127.0.0.1:21001"], tls=replace(tls, cert=None, key=None)
    )
    assert client["transport/link/tls/root_ca_certificate"] == str(tls.ca)
    assert client["transport/link/tls/verify_name_on_connect"] is True
    settings = zc.security_settings(
        zc.client_config(["tls/127.0.0.1:21001"], tls=zc.TlsFiles(ca=tls.ca))
    )
    assert (settings["tls_ca"], settings["tls_certificate"]) == (str(tls.ca), None)
    for mode, endpoints, files, message in [
        ("router", {"listen": ["tls/127.0.0.1:1"]}, None, "need TLS files"),
        ("client", {"connect": ["tls/127.0.0.1:1"]}, None, "need TLS files"),
        ("router", {"listen": ["tcp/127.0.0.1:1"]}, tls, "no endpoint is tls"),
        ("router", {"listen": ["tls/127.0.0.1:1"]}, zc.TlsFiles(ca=tls.ca), "certificate"),
        ("client", {"connect": ["tls/127.0.0.1:1"]}, zc.TlsFiles(cert=tls.cert), "presents"),
        ("client", {"connect": ["tls/127.0.0.1:1"]}, zc.TlsFiles(), "CA"),
    ]:
        with pytest.raises(ValueError, match=message):
            zc.config_dict(mode, tls=files, **endpoints)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="is not tcp/"):
        zc.validate_endpoint("tls/192.0.2.1:7447")


def test_a_client_with_the_ca_talks_over_tls(router: ZenohTransport, tls: zc.TlsFiles) -> None:
    got: list[bytes] = []
    lock = threading.Lock()

    def on(_key: str, payload: bytes) -> None:
        with lock:
            got.append(payload)

    router.subscribe("tls/check", on)
    client = ZenohTransport.client(router.listen_endpoints, tls=zc.TlsFiles(ca=tls.ca))
    try:
        assert client.wait_for_subscribers("tls/check", DEADLINE)
        client.publish("tls/check", b"over tls")
        wait_until(lambda: got == [b"over tls"], DEADLINE, message="delivered over TLS")
    finally:
        client.close()


def test_a_client_that_cannot_verify_the_router_is_refused(
    router: ZenohTransport, tls: zc.TlsFiles
) -> None:
    (endpoint,) = router.listen_endpoints
    assert zc.tcp_answers(endpoint)  # the router is there ...
    assert tls.ca is not None
    wrong_ca = zc.TlsFiles(ca=tls.ca.parent / "other-ca.pem")
    with pytest.raises(ZenohError):  # ... but its certificate is not signed by this CA
        ZenohTransport.client([endpoint], tls=wrong_ca, connect_timeout=1.0).close()
    with pytest.raises(ZenohError):  # plain TCP to a TLS listener
        ZenohTransport.client([endpoint.replace("tls/", "tcp/")], connect_timeout=1.0).close()


def test_a_certificate_names_its_host(tmp_path: Path) -> None:
    """``verify_name_on_connect``: a certificate made for another address does not do."""
    other = make_tls_files(tmp_path / "other", hosts=("192.0.2.1",))
    assert other is not None
    port = zc.free_port()
    router = ZenohTransport.router([f"tls/127.0.0.1:{port}"], tls=replace(other, ca=None))
    try:
        with pytest.raises(ZenohError):
            ZenohTransport.client(
                router.listen_endpoints, tls=zc.TlsFiles(ca=other.ca), connect_timeout=1.0
            ).close()
    finally:
        router.close()
