"""The TCP/UDP sockets of another process, from /proc/<pid>/fd and the kernel's socket tables
(/proc/<pid>/net/{tcp,tcp6,udp,udp6}: the tables of that process's network namespace)."""

from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass

IPAddress = ipaddress.IPv4Address | ipaddress.IPv6Address

TCP_LISTEN = 0x0A
TCP_ESTABLISHED = 0x01
LOOPBACK = ipaddress.ip_address("127.0.0.1")


@dataclass(frozen=True)
class Sock:
    table: str  # tcp, tcp6, udp, udp6
    local: IPAddress
    local_port: int
    remote: IPAddress
    remote_port: int
    state: int
    inode: int

    @property
    def tcp(self) -> bool:
        return self.table.startswith("tcp")

    @property
    def udp(self) -> bool:
        return self.table.startswith("udp")

    @property
    def listening(self) -> bool:
        return self.tcp and self.state == TCP_LISTEN

    @property
    def established(self) -> bool:
        return self.tcp and self.state == TCP_ESTABLISHED


def _addr(text: str) -> tuple[IPAddress, int]:
    host, port = text.split(":")
    raw = bytes.fromhex(host)
    # /proc/net prints the address as 32-bit words in host (little-endian) byte order
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    addr = ipaddress.ip_address(words)
    if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
        addr = addr.ipv4_mapped
    return addr, int(port, 16)


def socket_inodes(pid: int) -> set[int]:
    """Inodes of the sockets ``pid`` holds open (fds that vanish while reading are skipped)."""
    inodes: set[int] = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[len("socket:[") : -1]))
    return inodes


def sockets_of(pid: int) -> list[Sock]:
    """The TCP and UDP sockets (IPv4 and IPv6) of process ``pid``."""
    inodes = socket_inodes(pid)
    found: list[Sock] = []
    for table in ("tcp", "tcp6", "udp", "udp6"):
        try:
            with open(f"/proc/{pid}/net/{table}") as f:
                lines = f.read().splitlines()[1:]
        except FileNotFoundError:  # e.g. IPv6 disabled
            continue
        for line in lines:
            fields = line.split()
            inode = int(fields[9])
            if inode == 0 or inode not in inodes:
                continue
            local, local_port = _addr(fields[1])
            remote, remote_port = _addr(fields[2])
            found.append(
                Sock(table, local, local_port, remote, remote_port, int(fields[3], 16), inode)
            )
    return found
