"""Option types of the ``fleet`` command line: argparse ``type=`` callables that turn one option's
text into its value or raise :class:`argparse.ArgumentTypeError`, so that a bad value ends in
argparse's one-line ``fleet <command>: error: argument --x: <reason>`` and exit code 2.

Endpoints are ``tcp/<host>:<port>`` or ``tls/<host>:<port>`` with an explicit host (an IPv4
address, an ``[IPv6]`` address or a host name), never a wildcard (``0.0.0.0``, ``[::]``) or
multicast address; a Dask scheduler's address (``fleet campaign --scheduler``) is the same
written the Dask way, ``tcp://<host>:<port>`` or ``tls://<host>:<port>``.
Whether a host other than this machine is allowed depends on ``--allow-remote``, which a type
cannot see: :func:`endpoint_problem` checks that once all options are parsed.
"""

from __future__ import annotations

import argparse
import ipaddress
import re
from pathlib import Path

from agents.scenario.limits import MAX_SEED, MAX_VEHICLES
from bus.keys import MAX_VEHICLE_ID, KeyBuilder

__all__ = [
    "MAX_JOBS",
    "MAX_NAMESPACE_LENGTH",
    "MAX_RUNS",
    "MAX_SPEED",
    "MIN_SPEED",
    "endpoint",
    "endpoint_list",
    "endpoint_problem",
    "existing_file",
    "index",
    "jobs",
    "namespace",
    "runs",
    "scheduler_address",
    "seed",
    "speed",
    "vehicle_ids",
]

MIN_SPEED = 0.01
"""Slowest ``fleet live --speed``: simulated seconds per wall-clock second."""

MAX_SPEED = 100.0
"""Fastest ``fleet live --speed``."""

MAX_RUNS = 1_000_000
"""Most ``fleet campaign --runs`` (and the bound of ``--index``)."""

MAX_JOBS = 256
"""Most ``fleet campaign --jobs`` worker processes."""

MAX_NAMESPACE_LENGTH = 64
"""Longest ``fleet live --namespace``."""

_ENDPOINT = re.compile(r"([A-Za-z0-9]+)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})")
_SCHEDULER = re.compile(r"([A-Za-z0-9]+)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})")
_LABEL = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?")


def _shown(text: str) -> str:
    """``repr(text)``, cut to 40 characters."""
    shown = repr(text)
    return shown if len(shown) <= 40 else shown[:37] + "..."


def _integer(text: str, low: int, high: int) -> int:
    try:
        value = int(text)
    except ValueError:  # not an integer, or more than 4300 digits
        value = None
    if value is None or not low <= value <= high:
        raise argparse.ArgumentTypeError(
            f"must be an integer in [{low}, {high}] (got {_shown(text)})"
        )
    return value


def seed(text: str) -> int:
    """A random seed: an integer in ``[0, 2^63 - 1]``."""
    return _integer(text, 0, MAX_SEED)


def index(text: str) -> int:
    """``--index``: a run of a campaign, an integer in ``[0, MAX_RUNS - 1]``."""
    return _integer(text, 0, MAX_RUNS - 1)


def runs(text: str) -> int:
    """``--runs``: an integer in ``[1, MAX_RUNS]``."""
    return _integer(text, 1, MAX_RUNS)


def jobs(text: str) -> int:
    """``--jobs``: an integer in ``[1, MAX_JOBS]``."""
    return _integer(text, 1, MAX_JOBS)


def speed(text: str) -> float:
    """``--speed``: simulated seconds per wall-clock second, in ``[MIN_SPEED, MAX_SPEED]``."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not MIN_SPEED <= value <= MAX_SPEED:  # also nan and inf
        raise argparse.ArgumentTypeError(
            f"must be a number in [{MIN_SPEED:g}, {MAX_SPEED:g}] (simulated s per wall s;"
            f" got {_shown(text)})"
        )
    return value


def namespace(text: str) -> str:
    """``--namespace``: 1 to 64 of ``A-Z a-z 0-9 _ -`` (one chunk of every bus key)."""
    try:
        KeyBuilder(text)
    except ValueError:
        ok = False
    else:
        ok = len(text) <= MAX_NAMESPACE_LENGTH
    if not ok:
        raise argparse.ArgumentTypeError(
            f"must be 1 to {MAX_NAMESPACE_LENGTH} of A-Z a-z 0-9 _ - (got {_shown(text)})"
        )
    return text


def _host_problem(host: str) -> str | None:
    """Why ``host`` (of an endpoint) is not an explicit address or host name, or None."""
    try:
        address = ipaddress.ip_address(host[1:-1] if host.startswith("[") else host)
    except ValueError:
        address = None
    if address is not None:
        if address.is_unspecified:
            return "a wildcard address (every interface); give an explicit one, e.g. 127.0.0.1"
        if address.is_multicast:
            return "a multicast address"
        return None
    labels = host.split(".")
    if host.startswith("[") or not all(_LABEL.fullmatch(label) for label in labels):
        return "not an IP address or host name"
    if not labels[-1][0].isalpha():  # e.g. "0" or "127.1", which resolvers read as addresses
        return "not an IP address or host name"
    return None


def _address(text: str, match: re.Match[str] | None, what: str, form: str) -> str:
    """``text`` if ``match`` (of :data:`_ENDPOINT` or :data:`_SCHEDULER`) found a tcp or tls
    address on a valid port and an explicit host; else why not."""
    if match is None:
        raise argparse.ArgumentTypeError(f"{what} {_shown(text)} is not {form}")
    protocol, host, port = match.groups()
    if protocol not in ("tcp", "tls"):
        raise argparse.ArgumentTypeError(
            f"{what} {_shown(text)}: only tcp and tls are supported (got {protocol})"
        )
    if not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(
            f"{what} {_shown(text)}: port must be in [1, 65535] (got {int(port)})"
        )
    problem = _host_problem(host)
    if problem is not None:
        raise argparse.ArgumentTypeError(f"{what} {_shown(text)}: {host} is {problem}")
    return text


def endpoint(text: str) -> str:
    """One endpoint ``tcp/<host>:<port>`` or ``tls/<host>:<port>`` (returned as given)."""
    return _address(text, _ENDPOINT.fullmatch(text), "endpoint", "tcp/<host>:<port>")


def scheduler_address(text: str) -> str:
    """A Dask scheduler's address ``tcp://<host>:<port>`` or ``tls://<host>:<port>``
    (returned as given)."""
    match = _SCHEDULER.fullmatch(text)
    return _address(text, match, "scheduler address", "tcp://<host>:<port>")


def endpoint_list(text: str) -> list[str]:
    """Comma-separated endpoints (at least one), each as :func:`endpoint`."""
    parts = [part.strip() for part in text.split(",") if part.strip()]
    if not parts:
        raise argparse.ArgumentTypeError("needs at least one endpoint tcp/<host>:<port>")
    return [endpoint(part) for part in parts]


_ID = r"(0|[1-9][0-9]{0,15})"
_ID_PART = re.compile(rf"{_ID}(?:-{_ID})?")


def vehicle_ids(text: str) -> tuple[int, ...]:
    """Vehicle ids: comma-separated ids and ranges (``1-3``, ``2,3``, ``1-3,7``), each in
    ``[0, MAX_VEHICLE_ID]``, at most ``MAX_VEHICLES`` of them; sorted, without repeats."""
    found: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        match = _ID_PART.fullmatch(part)
        low = int(match.group(1)) if match else -1
        high = int(match.group(2) or low) if match else -1
        if match is None or not 0 <= low <= high <= MAX_VEHICLE_ID:
            raise argparse.ArgumentTypeError(
                f"must be vehicle ids and ranges such as 1-3 or 2,3 (got {_shown(text)})"
            )
        if high - low + 1 + len(found) > MAX_VEHICLES:
            raise argparse.ArgumentTypeError(f"at most {MAX_VEHICLES} vehicles")
        found.update(range(low, high + 1))
    if len(found) > MAX_VEHICLES:
        raise argparse.ArgumentTypeError(f"at most {MAX_VEHICLES} vehicles")
    return tuple(sorted(found))


def existing_file(text: str) -> Path:
    """A path to a file that exists (a PEM certificate or key)."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no such file: {_shown(text)}")
    return path


def endpoint_problem(args: argparse.Namespace) -> str | None:
    """Why the parsed ``--listen`` / ``--connect`` endpoints are not allowed, or None: without
    ``--allow-remote`` every endpoint must be on this machine (``tcp/127.0.0.1:<port>`` or
    ``tls/127.0.0.1:<port>``, the bus's rule, :func:`bus.zenoh_config.validate_endpoint`)."""
    given = [
        (option, value)
        for option in ("listen", "connect")
        for value in getattr(args, option, None) or ()
    ]
    if not given or getattr(args, "allow_remote", False):
        return None
    from bus.zenoh_config import validate_endpoint

    for option, value in given:
        try:
            validate_endpoint(value)
        except ValueError:
            return (
                f"argument --{option}: endpoint {_shown(value)} is not on this machine"
                " (tcp/127.0.0.1:<port>); pass --allow-remote for a fleet across machines"
            )
    return None
