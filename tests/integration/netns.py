"""Two hosts on one machine: two network namespaces joined by a veth pair (no tests here).

Host A is ``192.0.2.1/24``, host B ``192.0.2.2/24``: TEST-NET-1 (RFC 5737), addresses that
exist only inside these two namespaces. The pair is created inside host A with its peer moved
straight into host B, so nothing is added to the machine's own network namespace; IPv6 is off
in both (no link-local addresses, no neighbour discovery), each has its loopback up and no
route but its /24. Deleting the namespaces deletes the pair with them.

Needs root and iproute2's ``ip``; :func:`unavailable` says why not, for a skip.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

HOST_A = "192.0.2.1"
HOST_B = "192.0.2.2"
PREFIX = 24


class NamespaceError(RuntimeError):
    """An ``ip`` command failed (its stderr in the message)."""


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=False)
    if done.returncode != 0:
        raise NamespaceError(f"ip {' '.join(args)}: {done.stderr.strip() or done.returncode}")


def unavailable() -> str | None:
    """Why two namespaces cannot be made here, or None."""
    if not sys.platform.startswith("linux"):
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "needs root to make network namespaces (ip netns)"
    if shutil.which("ip") is None:
        return "needs iproute2's ip command"
    return None


@dataclass(frozen=True)
class TwoHosts:
    a: str  # the namespace of host A (192.0.2.1)
    b: str  # the namespace of host B (192.0.2.2)

    @property
    def on_a(self) -> list[str]:
        """The command prefix that runs a program on host A."""
        return ["ip", "netns", "exec", self.a]

    @property
    def on_b(self) -> list[str]:
        return ["ip", "netns", "exec", self.b]

    def exists(self) -> bool:
        names = subprocess.run(
            ["ip", "netns", "list"], capture_output=True, text=True, timeout=30, check=False
        ).stdout.split()
        return self.a in names or self.b in names


def _make(hosts: TwoHosts, tag: str) -> None:
    end_a, end_b = f"fa{tag}", f"fb{tag}"
    _ip("netns", "add", hosts.a)
    _ip("netns", "add", hosts.b)
    for ns in (hosts.a, hosts.b):
        for key in ("all", "default"):
            _ip("netns", "exec", ns, "sysctl", "-q", "-w", f"net.ipv6.conf.{key}.disable_ipv6=1")
    _ip("-n", hosts.a, "link", "add", end_a, "type", "veth", "peer", "name", end_b,
        "netns", hosts.b)  # fmt: skip
    for ns, end, address in ((hosts.a, end_a, HOST_A), (hosts.b, end_b, HOST_B)):
        _ip("-n", ns, "addr", "add", f"{address}/{PREFIX}", "dev", end)
        _ip("-n", ns, "link", "set", "lo", "up")
        _ip("-n", ns, "link", "set", end, "up")


def remove(hosts: TwoHosts) -> None:
    """Delete both namespaces (and with them the veth pair); those already gone are skipped."""
    for ns in (hosts.a, hosts.b):
        subprocess.run(
            ["ip", "netns", "del", ns], capture_output=True, text=True, timeout=30, check=False
        )


@contextmanager
def two_hosts() -> Iterator[TwoHosts]:
    """Make the two hosts; delete them afterwards (also when making them failed halfway).
    Raises :class:`NamespaceError` if they cannot be made."""
    tag = uuid.uuid4().hex[:8]
    hosts = TwoHosts(a=f"fleet-a-{tag}", b=f"fleet-b-{tag}")
    try:
        _make(hosts, tag)
        yield hosts
    finally:
        remove(hosts)
