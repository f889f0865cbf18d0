"""The one place that knows the bus's key layout.

Every key lives under ``fleet/<namespace>/``::

    fleet/<ns>/v/<id>/fast          plans of vehicle <id> on its fast channel
    fleet/<ns>/v/<id>/slow          plans of vehicle <id> on its slow (backup) channel
    fleet/<ns>/telemetry/<id>       telemetry of vehicle <id>
    fleet/<ns>/ctl/<name>           orchestrator control: start, stop
    fleet/<ns>/ctl/fault/<id>       fault commands for vehicle <id>
    fleet/<ns>/alive/v/<id>         liveliness token of vehicle <id>'s process
    fleet/<ns>/alive/orchestrator   liveliness token of the orchestrator

Ids in canonical decimal; Zenoh key expressions (``*``, ``**``): ``docs/transport.md``.
"""

from __future__ import annotations

import operator
import re
from collections.abc import Callable, Sequence

from bus.messages import Channel

__all__ = [
    "MAX_VEHICLE_ID",
    "KeyBuilder",
    "is_valid_key",
    "is_valid_key_expr",
    "key_expr_matcher",
    "key_expr_matches",
]

MAX_VEHICLE_ID = 2**53
"""Largest vehicle id a key may carry (ids are integers in ``[0, MAX_VEHICLE_ID]``)."""

_NAME_RE = re.compile(r"[A-Za-z0-9_-]+")
_ID_RE = re.compile(r"0|[1-9][0-9]{0,15}")  # canonical decimal, at most 16 digits
_FORBIDDEN_KEY_CHARS = frozenset("*$?#")


def _check_name(what: str, value: str) -> None:
    if not isinstance(value, str) or _NAME_RE.fullmatch(value) is None:
        raise ValueError(f"{what} must be a non-empty string of [A-Za-z0-9_-], got {value!r}")


def _check_vehicle(vehicle: int) -> int:
    """The id as a plain int (numpy integers are accepted); ValueError if it is not one."""
    if isinstance(vehicle, bool):
        raise ValueError(f"vehicle id must be an int, got {vehicle!r}")
    try:
        value = operator.index(vehicle)
    except TypeError:
        raise ValueError(f"vehicle id must be an int, got {vehicle!r}") from None
    if not 0 <= value <= MAX_VEHICLE_ID:
        raise ValueError(f"vehicle id must be in [0, {MAX_VEHICLE_ID}], got {value}")
    return value


def _parse_id(chunk: str) -> int | None:
    if _ID_RE.fullmatch(chunk) is None:
        return None
    value = int(chunk)
    return value if value <= MAX_VEHICLE_ID else None


class KeyBuilder:
    """Builds and parses the keys of one fleet namespace.

    ``namespace`` separates concurrent runs on the same network; it must be non-empty and contain
    only ``[A-Za-z0-9_-]`` (so it is always exactly one key chunk).
    """

    __slots__ = ("_namespace", "_prefix")

    def __init__(self, namespace: str) -> None:
        _check_name("namespace", namespace)
        self._namespace = namespace
        self._prefix = f"fleet/{namespace}"

    @property
    def namespace(self) -> str:
        return self._namespace

    def __repr__(self) -> str:
        return f"KeyBuilder({self._namespace!r})"

    # -- plans ---------------------------------------------------------------------------------

    def plan(self, vehicle: int, channel: Channel) -> str:
        """``fleet/<ns>/v/<id>/<fast|slow>``: where ``vehicle`` publishes its plans on ``channel``."""
        return f"{self._prefix}/v/{_check_vehicle(vehicle)}/{Channel(channel).value}"

    def plans(self, channel: Channel) -> str:
        """``fleet/<ns>/v/*/<channel>``: every vehicle's plans on ``channel``."""
        return f"{self._prefix}/v/*/{Channel(channel).value}"

    def parse_plan_key(self, key: str) -> tuple[int, Channel] | None:
        """``(vehicle, channel)`` if ``key`` is exactly a plan key of this namespace, else None."""
        parts = key.split("/") if isinstance(key, str) else []
        if len(parts) != 5 or parts[0] != "fleet" or parts[1] != self._namespace:
            return None
        if parts[2] != "v":
            return None
        vehicle = _parse_id(parts[3])
        if vehicle is None:
            return None
        try:
            channel = Channel(parts[4])
        except ValueError:
            return None
        return vehicle, channel

    # -- telemetry -----------------------------------------------------------------------------

    def telemetry(self, vehicle: int) -> str:
        """``fleet/<ns>/telemetry/<id>``."""
        return f"{self._prefix}/telemetry/{_check_vehicle(vehicle)}"

    def telemetry_all(self) -> str:
        """``fleet/<ns>/telemetry/*``."""
        return f"{self._prefix}/telemetry/*"

    def parse_telemetry_key(self, key: str) -> int | None:
        """The vehicle id if ``key`` is exactly a telemetry key of this namespace, else None."""
        parts = key.split("/") if isinstance(key, str) else []
        if len(parts) != 4 or parts[0] != "fleet" or parts[1] != self._namespace:
            return None
        if parts[2] != "telemetry":
            return None
        return _parse_id(parts[3])

    # -- control -------------------------------------------------------------------------------

    def ctl(self, name: str) -> str:
        """``fleet/<ns>/ctl/<name>`` (``name`` is ``start`` or ``stop``; one chunk of
        ``[A-Za-z0-9_-]``)."""
        _check_name("ctl name", name)
        return f"{self._prefix}/ctl/{name}"

    def fault(self, vehicle: int) -> str:
        """``fleet/<ns>/ctl/fault/<id>``: fault commands addressed to ``vehicle``."""
        return f"{self._prefix}/ctl/fault/{_check_vehicle(vehicle)}"

    # -- liveliness ----------------------------------------------------------------------------

    def alive(self, vehicle: int) -> str:
        """``fleet/<ns>/alive/v/<id>``: liveliness token of a vehicle process that is ready."""
        return f"{self._prefix}/alive/v/{_check_vehicle(vehicle)}"

    def alive_vehicles(self) -> str:
        """``fleet/<ns>/alive/v/*``."""
        return f"{self._prefix}/alive/v/*"

    def parse_alive_key(self, key: str) -> int | None:
        """The vehicle id if ``key`` is exactly a vehicle liveliness key, else None."""
        parts = key.split("/") if isinstance(key, str) else []
        if len(parts) != 5 or parts[0] != "fleet" or parts[1] != self._namespace:
            return None
        if parts[2] != "alive" or parts[3] != "v":
            return None
        return _parse_id(parts[4])

    def alive_orchestrator(self) -> str:
        """``fleet/<ns>/alive/orchestrator``: held by the orchestrator while it runs."""
        return f"{self._prefix}/alive/orchestrator"

    def ctl_all(self) -> str:
        """``fleet/<ns>/ctl/**``: every control key (start, stop and all fault keys)."""
        return f"{self._prefix}/ctl/**"

    def everything(self) -> str:
        """``fleet/<ns>/**``: every key of the namespace."""
        return f"{self._prefix}/**"


def _chunks(text: str) -> list[str] | None:
    if not isinstance(text, str) or text == "":
        return None
    chunks = text.split("/")
    return None if "" in chunks else chunks


def is_valid_key(key: str) -> bool:
    """True if ``key`` is a concrete key: non-empty ``/``-separated non-empty chunks, without
    wildcards or the characters ``*$?#``."""
    chunks = _chunks(key)
    return chunks is not None and not any(_FORBIDDEN_KEY_CHARS.intersection(c) for c in chunks)


def is_valid_key_expr(expr: str) -> bool:
    """True if ``expr`` is a key expression: like a key, but a chunk may also be exactly ``*``
    or ``**``."""
    chunks = _chunks(expr)
    if chunks is None:
        return False
    return all(c in ("*", "**") or not _FORBIDDEN_KEY_CHARS.intersection(c) for c in chunks)


def _match_chunks(expr: Sequence[str], key: Sequence[str]) -> bool:
    n = len(key)
    # reach[j]: the expression chunks consumed so far can match exactly key[:j].
    reach = [True] + [False] * n
    for chunk in expr:
        nxt = [False] * (n + 1)
        if chunk == "**":
            seen = False
            for j in range(n + 1):
                seen = seen or reach[j]
                nxt[j] = seen
        else:
            for j in range(1, n + 1):
                nxt[j] = reach[j - 1] and (chunk == "*" or chunk == key[j - 1])
        reach = nxt
        if not any(reach):
            return False
    return reach[n]


def key_expr_matches(expr: str, key: str) -> bool:
    """Whether the concrete ``key`` is matched by the key expression ``expr`` (Zenoh semantics).

    ``*`` matches exactly one (non-empty) chunk, ``**`` matches zero or more chunks, any other
    chunk matches only itself. Raises ValueError if ``expr`` is not a valid key expression or
    ``key`` is not a valid concrete key (see :func:`is_valid_key_expr`, :func:`is_valid_key`).

    Runs in ``O(len(expr chunks) * len(key chunks))``.
    """
    if not is_valid_key_expr(expr):
        raise ValueError(f"invalid key expression {expr!r}")
    if not is_valid_key(key):
        raise ValueError(f"invalid key {key!r}")
    return _match_chunks(expr.split("/"), key.split("/"))


def key_expr_matcher(expr: str) -> Callable[[str], bool]:
    """A fast predicate equivalent to ``lambda key: key_expr_matches(expr, key)`` for keys that
    are already known to be valid (the key is not validated again). Raises ValueError if
    ``expr`` is not a valid key expression."""
    if not is_valid_key_expr(expr):
        raise ValueError(f"invalid key expression {expr!r}")
    chunks = tuple(expr.split("/"))
    if "*" not in expr:
        return expr.__eq__
    if "**" not in chunks:
        width = len(chunks)

        def one_per_chunk(key: str) -> bool:
            parts = key.split("/")
            return len(parts) == width and all(
                c == "*" or c == p for c, p in zip(chunks, parts, strict=True)
            )

        return one_per_chunk
    return lambda key: _match_chunks(chunks, key.split("/"))
