"""The scenario's parameter tables: ``[timing]``, ``[vehicle]``, ``[weights]``, ``[safety]``,
``[channels]`` and ``[reconfiguration]`` (``scenarios/README.md`` documents each key). Each
parser takes the raw table and returns its dataclass or raises
:class:`~agents.scenario.readers.Invalid` naming the dotted key. Units: s, m, m/s, m/s^2.
"""

from __future__ import annotations

from typing import Any

from agents.scenario.limits import (
    MAX_ACCEL,
    MAX_D_MIN,
    MAX_DAMPING,
    MAX_DT,
    MAX_STEPS,
    MAX_TIME,
    MAX_VELOCITY,
    MAX_WEIGHT,
    MIN_ACCEL,
    MIN_D_MIN,
    MIN_DT,
    MIN_INPUT_WEIGHT,
    MIN_VELOCITY,
)
from agents.scenario.readers import Table, describe, fail, fmt, read_float, read_int
from agents.scenario.tables import Channels, Reconfiguration, Safety, Timing, VehicleParams, Weights

__all__ = [
    "parse_channels",
    "parse_reconfiguration",
    "parse_safety",
    "parse_timing",
    "parse_vehicle_params",
    "parse_weights",
]


def parse_timing(raw: Any) -> Timing:
    """``[timing]``: the step ``dt`` (s), the horizon (steps) and the duration (s, at most
    :data:`~agents.scenario.limits.MAX_STEPS` steps)."""
    t = Table(raw, "timing", ("dt", "horizon", "duration"))
    dt = read_float(t["dt"], t.p("dt"), ge=MIN_DT, le=MAX_DT)
    horizon = read_int(t["horizon"], t.p("horizon"), ge=2, le=200)
    duration = read_float(t["duration"], t.p("duration"), le=MAX_TIME)
    if duration < dt:
        fail(t.p("duration"), f"must be >= timing.dt = {fmt(dt)} (got {t['duration']!r})")
    steps = round(duration / dt)
    if steps > MAX_STEPS:
        fail(
            t.p("duration"),
            f"gives {steps} steps of timing.dt = {fmt(dt)} s, more than the limit of {MAX_STEPS}"
            f" steps (got {t['duration']!r})",
        )
    return Timing(dt=dt, horizon=horizon, duration=duration)


def parse_vehicle_params(raw: Any) -> VehicleParams:
    """``[vehicle]``: damping (1/s) and the input and velocity bounds (m/s^2, m/s)."""
    t = Table(raw, "vehicle", ("damping", "u_max", "v_max"))
    return VehicleParams(
        damping=read_float(t["damping"], t.p("damping"), ge=0, le=MAX_DAMPING),
        u_max=read_float(t["u_max"], t.p("u_max"), ge=MIN_ACCEL, le=MAX_ACCEL),
        v_max=read_float(t["v_max"], t.p("v_max"), ge=MIN_VELOCITY, le=MAX_VELOCITY),
    )


def parse_weights(raw: Any) -> Weights:
    """``[weights]``: the MPC cost weights (``r`` > 0, the others >= 0)."""
    keys = (
        "q_position",
        "q_velocity",
        "r",
        "s_position",
        "s_velocity",
        "slack_linear",
        "slack_quadratic",
    )
    t = Table(raw, "weights", keys)
    values = {
        key: read_float(t[key], t.p(key), ge=MIN_INPUT_WEIGHT if key == "r" else 0, le=MAX_WEIGHT)
        for key in keys
    }
    return Weights(**values)


def parse_safety(raw: Any) -> Safety:
    """``[safety]``: the minimum distance ``d_min`` (m)."""
    t = Table(raw, "safety", ("d_min",))
    return Safety(d_min=read_float(t["d_min"], t.p("d_min"), ge=MIN_D_MIN, le=MAX_D_MIN))


def parse_channels(raw: Any, timing: Timing) -> Channels:
    """``[channels]``: the fast-channel timeout ``t_c`` (s, >= ``dt``) and each channel's
    latency, jitter (s) and loss (the fast latency below one step)."""
    t = Table(
        raw,
        "channels",
        ("t_c", "fast_latency", "slow_latency"),
        ("fast_jitter", "fast_loss", "slow_jitter", "slow_loss"),
    )

    def zero_default(key: str, probability: bool = False) -> float:
        if not t.has(key):
            return 0.0
        if probability:
            return read_float(t[key], t.p(key), ge=0, lt=1)
        return read_float(t[key], t.p(key), ge=0, le=MAX_TIME)

    t_c = read_float(t["t_c"], t.p("t_c"), le=MAX_TIME)
    if t_c < timing.dt:
        fail(
            t.p("t_c"),
            f"must be >= timing.dt = {fmt(timing.dt)}: a fast channel is heard at most once a"
            f" step, so a shorter timeout fires between two messages (got {t['t_c']!r})",
        )
    fast_latency = read_float(t["fast_latency"], t.p("fast_latency"), ge=0)
    if fast_latency >= timing.dt:
        fail(
            t.p("fast_latency"),
            f"must be < timing.dt = {fmt(timing.dt)}: the fast channel's delay must be below"
            f" one step (got {t['fast_latency']!r})",
        )
    return Channels(
        t_c=t_c,
        fast_latency=fast_latency,
        fast_jitter=zero_default("fast_jitter"),
        fast_loss=zero_default("fast_loss", probability=True),
        slow_latency=read_float(t["slow_latency"], t.p("slow_latency"), ge=0, le=MAX_TIME),
        slow_jitter=zero_default("slow_jitter"),
        slow_loss=zero_default("slow_loss", probability=True),
    )


def parse_reconfiguration(raw: Any, channels: Channels) -> Reconfiguration:
    """``[reconfiguration]``: the rate bound ``mu`` (m/s^2, eq. 19f), the recovery and lost
    times (s, ``lost_after`` > ``t_c``), ``max_age`` (steps) and the ``tube`` switch."""
    t = Table(raw, "reconfiguration", ("mu", "recovery_hold", "lost_after", "max_age"), ("tube",))
    mu = read_float(t["mu"], t.p("mu"), ge=MIN_ACCEL, le=MAX_ACCEL)
    recovery_hold = read_float(t["recovery_hold"], t.p("recovery_hold"), ge=0, le=MAX_TIME)
    lost_after = read_float(t["lost_after"], t.p("lost_after"), le=MAX_TIME)
    if lost_after <= channels.t_c:
        fail(
            t.p("lost_after"),
            f"must be > channels.t_c = {fmt(channels.t_c)} (got {t['lost_after']!r})",
        )
    max_age = read_int(t["max_age"], t.p("max_age"), ge=1, le=MAX_STEPS)
    tube = True
    if t.has("tube"):
        if not isinstance(t["tube"], bool):
            fail(t.p("tube"), f"must be true or false (got {describe(t['tube'])})")
        tube = t["tube"]
    return Reconfiguration(
        mu=mu, recovery_hold=recovery_hold, lost_after=lost_after, max_age=max_age, tube=tube
    )
