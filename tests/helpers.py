"""Small helpers shared by the test suites."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

from bus.zenoh_config import TlsFiles


def wait_until(
    predicate: Callable[[], bool],
    timeout: float = 5.0,
    interval: float = 0.002,
    message: str = "",
) -> None:
    """Poll ``predicate`` every ``interval`` seconds until it is true; fail the test with an
    AssertionError if it is still false after ``timeout`` seconds (wall clock).

    Use it wherever a transport may deliver asynchronously instead of assuming that a publish
    has been delivered when it returns.
    """
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= deadline:
            detail = f": {message}" if message else ""
            raise AssertionError(f"condition not met within {timeout} s{detail}")
        time.sleep(interval)


def make_tls_files(
    folder: Path, hosts: tuple[str, ...] = ("127.0.0.1",), usage: str = "serverAuth"
) -> TlsFiles | None:
    """A fresh certificate authority and a router certificate for ``hosts`` (IP addresses,
    in its subjectAltName) signed by it, made with the ``openssl`` command in ``folder``:
    ``ca.pem``, ``router.pem``, ``router.key`` (and ``other-ca.pem``, a second authority that
    signed nothing). ``usage``: the certificate's extendedKeyUsage (``serverAuth,clientAuth``
    for a peer that is both, as in mutual TLS). None when ``openssl`` is missing or fails
    (callers skip)."""
    if shutil.which("openssl") is None:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    ext = folder / "router.ext"
    ext.write_text(
        "subjectAltName=" + ",".join(f"IP:{h}" for h in hosts) + "\n"
        f"basicConstraints=CA:FALSE\nextendedKeyUsage={usage}\n"
    )
    steps = [
        ["req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
         "-subj", "/CN=fleet test CA"],
        ["req", "-x509", *ec, "-keyout", "other-ca.key", "-out", "other-ca.pem", "-days", "2",
         "-subj", "/CN=another CA"],
        ["req", *ec, "-keyout", "router.key", "-out", "router.csr", "-subj", "/CN=fleet router"],
        ["x509", "-req", "-in", "router.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
         "-CAcreateserial", "-out", "router.pem", "-days", "2", "-extfile", "router.ext"],
    ]  # fmt: skip
    for args in steps:
        done = subprocess.run(
            ["openssl", *args], cwd=folder, capture_output=True, text=True, check=False
        )
        if done.returncode != 0:
            return None
    for name in ("ca.key", "other-ca.key", "router.key"):
        os.chmod(folder / name, 0o600)
    return TlsFiles(ca=folder / "ca.pem", cert=folder / "router.pem", key=folder / "router.key")
