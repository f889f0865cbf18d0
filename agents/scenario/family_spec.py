"""The ``[campaign.families]`` table: what a campaign over scenario families draws.

A family campaign does not vary one fleet: every draw builds a new fleet (3 to 8 vehicles), its
interaction graph, its formations and commands, and the fault script of one *family* (a named
kind of fault: fast channel only, lost and back, a killed process ...). This module holds the
parsed table (:class:`FamilySpec`) and its parser; :mod:`orchestrator.families` draws from it.
``scenarios/README.md`` documents every key. Units: m, s, m/s, degrees.

The parser raises :class:`FamilySpecError` (a dotted key path and a reason); the scenario loader
turns it into its :class:`~agents.scenario.ScenarioError`. This module imports nothing of
the scenario loader (only its "did you mean" hints, :mod:`agents.scenario.suggest`), so the
loader can import it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NoReturn

__all__ = [
    "FAMILIES",
    "TOPOLOGIES",
    "FamilySpec",
    "FamilySpecError",
    "grid_fits",
    "parse_family_spec",
]

FAMILIES = (
    "fault-free-manoeuvre",
    "fast",
    "slow",
    "lost-and-back",
    "recovery-mid-manoeuvre",
    "flapping",
    "two-faulty",
    "process-kill",
    "process-stop",
)
"""Every family label, in the order of tables and reports."""

TOPOLOGIES = ("ring-chords", "complete", "grid")
"""Interaction graphs a draw may take (each vehicle has >= 2 neighbours in all of them)."""

VEHICLES_LIMITS = (3, 12)
"""Fleet sizes a family campaign may draw (a ring needs 3; larger fleets are slow to fly)."""


def grid_fits(n: int) -> bool:
    """Whether ``n`` vehicles make a 2 x (n / 2) grid (even, at least 4: corners keep 2 links)."""
    return n >= 4 and n % 2 == 0


class FamilySpecError(Exception):
    """An invalid ``[campaign.families]`` table: ``path`` (dotted key) and ``reason``."""

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = path
        self.reason = reason


FloatRange = tuple[float, float]
IntRange = tuple[int, int]


@dataclass(frozen=True, slots=True)
class FamilySpec:
    """The parsed ``[campaign.families]`` table (every key has a default)."""

    weights: tuple[tuple[str, float], ...] = tuple((f, 1.0) for f in FAMILIES)  # label, >= 0
    vehicles: IntRange = (3, 8)  # fleet size
    topologies: tuple[str, ...] = TOPOLOGIES
    chords: IntRange = (0, 3)  # chords added to a ring (as many as there are at most)
    spacing: FloatRange = (6.0, 10.0)  # m, nearest slots of the initial formation
    speed: FloatRange = (0.0, 1.5)  # m/s, common cruise speed (course drawn in [0, 360))
    margin: FloatRange = (0.2, 2.0)  # m, linked slots stay >= d_min + margin apart
    commands: IntRange = (1, 3)  # formation commands per draw
    command_time: FloatRange = (1.5, 3.0)  # s, the first command
    command_gap: FloatRange = (0.5, 3.0)  # s, from one command to the next
    scale: FloatRange = (0.5, 1.5)  # factor per command (< 1 shrinks, > 1 expands)
    rotation: FloatRange = (-180.0, 180.0)  # degrees per command, counter-clockwise
    permute: float = 0.3  # probability that a command swaps two vehicles' slots
    fault_duration: FloatRange = (1.0, 3.0)  # s, lost-and-back, process-kill, process-stop
    restore_after_command: FloatRange = (0.2, 1.5)  # s, recovery-mid-manoeuvre
    flaps: IntRange = (2, 4)  # fail/restore cycles of flapping
    flap_down: FloatRange = (0.3, 1.0)  # s
    flap_up: FloatRange = (0.3, 1.0)  # s
    all_algorithms_first: int = 1000  # draws flown with Algorithm 1 and the paper variant too

    @property
    def drawn(self) -> tuple[str, ...]:
        """The families with a positive weight, in :data:`FAMILIES` order."""
        return tuple(f for f, w in self.weights if w > 0)

    def to_dict(self) -> dict[str, Any]:
        """The table in the file's layout; parsing it gives this spec back."""
        out: dict[str, Any] = {"weights": dict(self.weights)}
        for key in _KEYS:
            if key == "weights":
                continue
            value = getattr(self, key)
            out[key] = list(value) if isinstance(value, tuple) else value
        return out


_KEYS = tuple(FamilySpec.__dataclass_fields__)


def _fail(path: str, reason: str) -> NoReturn:
    raise FamilySpecError(path, reason)


def _shown(value: Any) -> str:
    """``repr(value)`` cut to 60 characters; never raises (huge integers, deep nesting)."""
    if isinstance(value, int) and abs(value).bit_length() > 200:
        return "an integer of more than 60 digits"
    try:
        text = repr(value)
    except (RecursionError, ValueError):
        return f"a deeply nested {type(value).__name__}"
    return text if len(text) <= 60 else text[:57] + "..."


def _key(key: Any) -> str:
    """A table key as a path element: a bare key as it is, any other quoted and cut."""
    text = str(key)
    return text if re.fullmatch(r"[A-Za-z0-9_-]{1,60}", text) else _shown(text)


def _hint(key: Any, known: Sequence[str]) -> str:
    """``", did you mean 'fast'?"`` for a misspelt key, else ``""``."""
    from agents.scenario.suggest import did_you_mean  # an unknown key only

    hint = did_you_mean(key, known)
    return f", {hint}" if hint else ""


def _describe(value: Any) -> str:
    return f"{type(value).__name__} {_shown(value)}"


def _number(raw: Any, path: str, low: float, high: float, *, open_low: bool = False) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        _fail(path, f"must be a number (got {_describe(raw)})")
    try:
        value = float(raw)
    except OverflowError:  # an int beyond the float range
        value = math.inf
    if not math.isfinite(value):
        _fail(path, f"must be finite (got {_shown(raw)})")
    if value < low or value > high or (open_low and value == low):
        _fail(path, f"must be in {'(' if open_low else '['}{low:g}, {high:g}] (got {_shown(raw)})")
    return value


def _integer(raw: Any, path: str, low: int, high: int) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int):
        _fail(path, f"must be an integer (got {_describe(raw)})")
    if not low <= raw <= high:
        _fail(path, f"must be in [{low}, {high}] (got {_shown(raw)})")
    return raw


def _pair(raw: Any, path: str) -> Sequence[Any]:
    if isinstance(raw, str) or not isinstance(raw, Sequence) or len(raw) != 2:
        _fail(path, f"must be a range [low, high] (got {_describe(raw)})")
    return raw


def _float_range(
    raw: Any, path: str, low: float, high: float, *, open_low: bool = False
) -> FloatRange:
    a, b = _pair(raw, path)
    lo = _number(a, f"{path}[0]", low, high, open_low=open_low)
    hi = _number(b, f"{path}[1]", low, high, open_low=open_low)
    if lo > hi:
        _fail(path, f"low must be <= high (got {_shown(list(raw))})")
    return (lo, hi)


def _int_range(raw: Any, path: str, low: int, high: int) -> IntRange:
    a, b = _pair(raw, path)
    lo, hi = _integer(a, f"{path}[0]", low, high), _integer(b, f"{path}[1]", low, high)
    if lo > hi:
        _fail(path, f"low must be <= high (got {_shown(list(raw))})")
    return (lo, hi)


def _weights(raw: Any, path: str) -> tuple[tuple[str, float], ...]:
    if not isinstance(raw, Mapping):
        _fail(path, f"must be a table of family = weight (got {_describe(raw)})")
    for key in raw:
        if key not in FAMILIES:
            hint = _hint(key, FAMILIES)
            _fail(
                f"{path}.{_key(key)}",
                f"unknown family{hint} (expected one of: {', '.join(FAMILIES)})",
            )
    weights = tuple(
        (f, _number(raw[f], f"{path}.{f}", 0.0, 1e6) if f in raw else 0.0) for f in FAMILIES
    )
    if not any(w > 0 for _, w in weights):
        _fail(path, "needs at least one family with a weight > 0")
    return weights


def _topologies(raw: Any, path: str) -> tuple[str, ...]:
    if isinstance(raw, str) or not isinstance(raw, Sequence) or not raw:
        _fail(path, f"must be a non-empty list of topologies (got {_describe(raw)})")
    for n, item in enumerate(raw):
        if item not in TOPOLOGIES:
            _fail(f"{path}[{n}]", f"must be one of: {', '.join(TOPOLOGIES)} (got {_shown(item)})")
        if item in raw[:n]:
            _fail(f"{path}[{n}]", f"duplicate topology {item!r}")
    return tuple(t for t in TOPOLOGIES if t in raw)


def parse_family_spec(
    raw: Any, path: str, *, duration: float, d_min: float, v_max: float
) -> FamilySpec:
    """Validate a ``[campaign.families]`` table. ``duration`` (s) bounds the times, ``d_min``
    (m) the initial spacing and ``v_max`` (m/s) the cruise speed of the base scenario."""
    if not isinstance(raw, Mapping):
        _fail(path, f"must be a table (got {_describe(raw)})")
    for key in raw:
        if key not in _KEYS:
            hint = _hint(key, _KEYS)
            _fail(
                f"{path}.{_key(key)}",
                f"unknown key{hint} (expected one of: {', '.join(sorted(_KEYS))})",
            )
    d = FamilySpec()

    def p(key: str) -> str:
        return f"{path}.{key}"

    def floats(key: str, low: float, high: float, *, open_low: bool = False) -> FloatRange:
        default: FloatRange = getattr(d, key)
        if key not in raw:
            return default
        return _float_range(raw[key], p(key), low, high, open_low=open_low)

    def ints(key: str, low: int, high: int) -> IntRange:
        default: IntRange = getattr(d, key)
        return _int_range(raw[key], p(key), low, high) if key in raw else default

    weights = _weights(raw["weights"], p("weights")) if "weights" in raw else d.weights
    vehicles = ints("vehicles", *VEHICLES_LIMITS)
    topologies = (
        _topologies(raw["topologies"], p("topologies")) if "topologies" in raw else TOPOLOGIES
    )
    if topologies == ("grid",):
        odd = [n for n in range(vehicles[0], vehicles[1] + 1) if not grid_fits(n)]
        if odd:
            _fail(
                p("topologies"),
                f"a grid needs an even fleet of at least 4, but vehicles = {list(vehicles)}"
                f" allows {odd[0]}: list another topology too",
            )
    spacing = floats("spacing", d_min, 1e3)
    if "speed" in raw:
        speed = _float_range(raw["speed"], p("speed"), 0.0, v_max)
    else:
        speed = (min(d.speed[0], v_max), min(d.speed[1], v_max))
    horizon = 1e6
    return FamilySpec(
        weights=weights,
        vehicles=vehicles,
        topologies=topologies,
        chords=ints("chords", 0, 100),
        spacing=spacing,
        speed=speed,
        margin=floats("margin", 0.0, 100.0, open_low=True),
        commands=ints("commands", 0, 20),
        command_time=floats("command_time", 0.0, duration, open_low=True),
        command_gap=floats("command_gap", 0.0, horizon, open_low=True),
        scale=floats("scale", 0.0, 100.0, open_low=True),
        rotation=floats("rotation", -180.0, 180.0),
        permute=_number(raw["permute"], p("permute"), 0.0, 1.0) if "permute" in raw else d.permute,
        fault_duration=floats("fault_duration", 0.0, horizon, open_low=True),
        restore_after_command=floats("restore_after_command", 0.0, horizon, open_low=True),
        flaps=ints("flaps", 1, 100),
        flap_down=floats("flap_down", 0.0, horizon, open_low=True),
        flap_up=floats("flap_up", 0.0, horizon, open_low=True),
        all_algorithms_first=(
            _integer(raw["all_algorithms_first"], p("all_algorithms_first"), 0, 10**9)
            if "all_algorithms_first" in raw
            else d.all_algorithms_first
        ),
    )
