"""Colours and names shared by the pictures: a run's (:mod:`orchestrator.plot_paths`,
:mod:`orchestrator.plot_timeline`, :mod:`orchestrator.animate`) and a campaign's
(:mod:`orchestrator.plot_campaign`); no matplotlib import here."""

from __future__ import annotations

from orchestrator.run_marks import FaultSpan

__all__ = [
    "MODE_COLOURS",
    "case_colour",
    "case_marker",
    "span_colour",
    "span_label",
    "vehicle_colour",
]

_VEHICLE_COLOURS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
    "tab:red",
)

MODE_COLOURS = {
    "normal": "#b7dfb0",
    "neighbour_faulty": "#f6c28b",
    "faulty": "#e8685f",
    "lost_neighbour": "#b79ad6",
    "failsafe": "#404040",
}
"""Fill colour per :class:`bus.messages.VehicleMode` value; other modes are light grey."""


def vehicle_colour(n: int) -> str:
    """Line colour of the ``n``-th vehicle (0-based, id order)."""
    return _VEHICLE_COLOURS[n % len(_VEHICLE_COLOURS)]


def span_colour(span: FaultSpan) -> str:
    """Shade of a fault span: fast channel red, slow channel orange, a process fault grey."""
    if span.channel == "fast":
        return "tab:red"
    if span.channel == "slow":
        return "tab:orange"
    return "0.35"


def span_label(span: FaultSpan) -> str:
    """Legend text of a fault span, e.g. ``"2: fail fast"`` or ``"3: kill (key)"``."""
    source = " (key)" if span.source == "key" else ""
    return f"{span.vehicle}: {span.what}{source}"


_CASE_STYLES = {
    "fault-free": ("tab:green", "s"),
    "algorithm 1": ("tab:orange", "v"),
    "paper": ("tab:purple", "D"),
    "algorithm 2": ("tab:blue", "o"),
}


def case_colour(label: str) -> str:
    """Colour of a campaign's algorithm label (``fault-free``, ``algorithm 1``, ``paper``,
    ``algorithm 2``); grey for another."""
    return _CASE_STYLES.get(label, ("0.5", "x"))[0]


def case_marker(label: str) -> str:
    """Marker of a campaign's algorithm label, distinct per label (:func:`case_colour`)."""
    return _CASE_STYLES.get(label, ("0.5", "x"))[1]
