"""The scenario's parameter tables: ``[timing]``, ``[vehicle]``, ``[weights]``, ``[safety]``,
``[channels]`` and ``[reconfiguration]`` (``scenarios/README.md`` documents each key). Each
parser takes the raw table and its dotted path and returns its dataclass, or raises
:class:`~agents.scenario.readers.Invalid` with every error of the table, each naming its dotted
key; a check against another table is skipped when that table is invalid (passed as None). Units: s, m, m/s, m/s^2.
"""

from __future__ import annotations

from typing import Any

from agents.scenario.key_sets import key_set
from agents.scenario.limits import MAX_STEPS
from agents.scenario.readers import fail, fmt
from agents.scenario.table import Table, known
from agents.scenario.tables import Channels, Reconfiguration, Safety, Timing, VehicleParams, Weights

__all__ = [
    "parse_channels",
    "parse_reconfiguration",
    "parse_safety",
    "parse_timing",
    "parse_vehicle_params",
    "parse_weights",
]


def parse_timing(raw: Any, path: str) -> Timing:
    """``[timing]``: the step ``dt`` (s), the horizon (steps) and the duration (s, at most
    :data:`~agents.scenario.limits.MAX_STEPS` steps)."""
    t = Table(raw, path, key_set("timing"))
    dt = t.number("dt")
    horizon = t.integer("horizon")
    duration = t.number("duration")
    if dt is not None and duration is not None:
        t.check(_check_steps, dt, duration, t)
    t.close()
    return Timing(dt=known(dt), horizon=known(horizon), duration=known(duration))


def _check_steps(dt: float, duration: float, t: Table) -> None:
    if duration < dt:
        fail(t.p("duration"), f"must be >= timing.dt = {fmt(dt)} (got {t['duration']!r})")
    steps = round(duration / dt)
    if steps > MAX_STEPS:
        fail(
            t.p("duration"),
            f"gives {steps} steps of timing.dt = {fmt(dt)} s, more than the limit of {MAX_STEPS}"
            f" steps (got {t['duration']!r})",
        )


def parse_vehicle_params(raw: Any, path: str) -> VehicleParams:
    """``[vehicle]``: damping (1/s) and the input and velocity bounds (m/s^2, m/s)."""
    t = Table(raw, path, key_set("vehicle"))
    damping, u_max, v_max = (t.number(key) for key in ("damping", "u_max", "v_max"))
    t.close()
    return VehicleParams(damping=known(damping), u_max=known(u_max), v_max=known(v_max))


def parse_weights(raw: Any, path: str) -> Weights:
    """``[weights]``: the MPC cost weights (``r`` > 0, the others >= 0)."""
    t = Table(raw, path, key_set("weights"))
    values = {key: t.number(key) for key in t.keys.names}
    t.close()
    return Weights(**{key: known(value) for key, value in values.items()})


def parse_safety(raw: Any, path: str) -> Safety:
    """``[safety]``: the minimum distance ``d_min`` (m)."""
    t = Table(raw, path, key_set("safety"))
    d_min = t.number("d_min")
    t.close()
    return Safety(d_min=known(d_min))


def parse_channels(raw: Any, path: str, timing: Timing | None) -> Channels:
    """``[channels]``: the fast-channel timeout ``t_c`` (s, >= ``dt``) and each channel's
    latency, jitter (s) and loss (the fast latency below one step); the checks against
    ``timing.dt`` are skipped when ``[timing]`` is invalid."""
    t = Table(raw, path, key_set("channels"))
    values = {key: t.number(key) for key in t.keys.names}
    t_c, fast_latency = values["t_c"], values["fast_latency"]
    if timing is not None and t_c is not None and t_c < timing.dt:
        t.errors.add(
            t.p("t_c"),
            f"must be >= timing.dt = {fmt(timing.dt)}: a fast channel is heard at most once a"
            f" step, so a shorter timeout fires between two messages (got {t['t_c']!r})",
        )
    if timing is not None and fast_latency is not None and fast_latency >= timing.dt:
        t.errors.add(
            t.p("fast_latency"),
            f"must be < timing.dt = {fmt(timing.dt)}: the fast channel's delay must be below"
            f" one step (got {t['fast_latency']!r})",
        )
    t.close()
    return Channels(**{key: known(value) for key, value in values.items()})


def parse_reconfiguration(raw: Any, path: str, channels: Channels | None) -> Reconfiguration:
    """``[reconfiguration]``: the rate bound ``mu`` (m/s^2, eq. 19f), the recovery and lost
    times (s, ``lost_after`` > ``t_c``, unchecked when ``[channels]`` is invalid), ``max_age``
    (steps), the ``tube`` switch and the ``planes`` option."""
    t = Table(raw, path, key_set("reconfiguration"))
    mu = t.number("mu")
    recovery_hold = t.number("recovery_hold")
    lost_after = t.number("lost_after")
    if channels is not None and lost_after is not None and lost_after <= channels.t_c:
        t.errors.add(
            t.p("lost_after"),
            f"must be > channels.t_c = {fmt(channels.t_c)} (got {t['lost_after']!r})",
        )
    max_age = t.integer("max_age")
    tube = t.flag("tube")
    planes = t.flag("planes")
    t.close()
    return Reconfiguration(
        mu=known(mu),
        recovery_hold=known(recovery_hold),
        lost_after=known(lost_after),
        max_age=known(max_age),
        tube=known(tube),
        planes=known(planes),
    )
