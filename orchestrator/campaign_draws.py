"""Draws of the triangle-style campaign: the ranges of ``[campaign]`` -> one run's conditions.

Run ``i`` draws which vehicles' fast channels fail and when, the slow channel's delay in steps,
the loss rates and a formation command (scale and rotation of the first formation, and the time
it is given) with a generator seeded by ``(seed, i)`` only (:func:`draw_run`), and
:func:`draw_scenario` turns a draw into the scenario it flies. Pure: no I/O. Units as in the
scenario file (s, m, degrees, steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from agents.scenario import (
    Campaign,
    Channel,
    FaultAction,
    FaultEvent,
    Formation,
    Scenario,
    ScenarioError,
    parse_scenario,
)

__all__ = ["DRAW_DECIMALS", "Draw", "campaign_of", "draw_run", "draw_scenario"]

DRAW_DECIMALS = 6
"""Drawn real values are rounded to this many decimals (and kept inside their range), so that a
draw printed in ``campaign.json`` is exactly the one that was flown."""


def campaign_of(scenario: Scenario, source: str = "<scenario>") -> Campaign:
    """The scenario's ``[campaign]`` table; :class:`ScenarioError` when it has none."""
    if scenario.campaign is None:
        raise ScenarioError(
            source, "campaign", "missing: `fleet campaign` needs a [campaign] table of ranges"
        )
    return scenario.campaign


@dataclass(frozen=True, slots=True)
class Draw:
    """The conditions of one campaign run (units as in the scenario file).

    ``faults`` lists ``(vehicle, at)`` fast-channel failures sorted by vehicle id; ``seed`` is the
    run's scenario seed (channel loss and jitter streams). Values whose range is not set in the
    ``[campaign]`` table hold the scenario's own value (``delay_steps``, the losses) or ``None``
    (the formation command).
    """

    index: int
    seed: int
    faults: tuple[tuple[int, float], ...]
    delay_steps: int
    fast_loss: float
    slow_loss: float
    formation_scale: float | None
    formation_rotation: float | None  # degrees, counter-clockwise
    command_time: float | None  # s

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "seed": self.seed,
            "faults": [{"vehicle": v, "at": at} for v, at in self.faults],
            "delay_steps": self.delay_steps,
            "fast_loss": self.fast_loss,
            "slow_loss": self.slow_loss,
            "formation_scale": self.formation_scale,
            "formation_rotation_deg": self.formation_rotation,
            "command_time": self.command_time,
        }


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    low, high = bounds
    value = round(float(rng.uniform(low, high)), DRAW_DECIMALS)
    return min(max(value, low), high)


def _integer(rng: np.random.Generator, bounds: tuple[int, int]) -> int:
    return int(rng.integers(bounds[0], bounds[1], endpoint=True))


def draw_run(scenario: Scenario, seed: int, index: int) -> Draw:
    """The conditions of run ``index`` of the campaign with ``seed``: a pure function of
    ``(scenario's [campaign] ranges, seed, index)``. Every quantity is drawn in a fixed order
    whether or not its range is set, so one range never shifts the draws of another."""
    if seed < 0 or index < 0:
        raise ValueError(f"seed and index must be >= 0 (got {seed}, {index})")
    c = campaign_of(scenario)
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    run_seed = int(rng.integers(0, 2**31 - 1))
    count = _integer(rng, c.faulty_count)
    chosen = sorted(int(c.faulty[n]) for n in rng.permutation(len(c.faulty))[:count])
    times = [_uniform(rng, c.fault_time) for _ in chosen]
    delay = _integer(rng, c.delay_steps or (1, 1))
    fast_loss = _uniform(rng, c.fast_loss or (0.0, 0.0))
    slow_loss = _uniform(rng, c.slow_loss or (0.0, 0.0))
    scale = _uniform(rng, c.formation_scale or (1.0, 1.0))
    rotation = _uniform(rng, c.formation_rotation or (0.0, 0.0))
    command = _uniform(rng, c.command_time or (1.0, 1.0))
    manoeuvre = c.command_time is not None
    return Draw(
        index=index,
        seed=run_seed,
        faults=tuple(zip(chosen, times, strict=True)),
        delay_steps=delay if c.delay_steps is not None else scenario.slow_delay_steps,
        fast_loss=fast_loss if c.fast_loss is not None else scenario.channels.fast_loss,
        slow_loss=slow_loss if c.slow_loss is not None else scenario.channels.slow_loss,
        formation_scale=(scale if c.formation_scale is not None else 1.0) if manoeuvre else None,
        formation_rotation=(
            (rotation if c.formation_rotation is not None else 0.0) if manoeuvre else None
        ),
        command_time=command if manoeuvre else None,
    )


def _commanded(first: Formation, at: float, scale: float, rotation_deg: float) -> Formation:
    """``first`` scaled by ``scale`` and rotated by ``rotation_deg`` about its slots' centroid."""
    cx = sum(p[0] for _, p in first.slots) / len(first.slots)
    cy = sum(p[1] for _, p in first.slots) / len(first.slots)
    angle = math.radians(rotation_deg)
    cos, sin = math.cos(angle), math.sin(angle)
    slots = []
    for vid, (x, y) in first.slots:
        dx, dy = (x - cx) * scale, (y - cy) * scale
        slots.append((vid, (cx + cos * dx - sin * dy, cy + sin * dx + cos * dy)))
    return Formation(at=at, slots=tuple(slots))


def draw_scenario(scenario: Scenario, draw: Draw) -> Scenario:
    """The scenario one run flies: ``scenario`` with the draw's fault script, channels and
    formation command (and no ``[campaign]`` table), validated like a scenario file.

    The slow channel's latency for a delay of ``d`` steps is ``(d - 0.5) * dt``, which the
    scenario's rule ``ceil(latency / dt)`` turns into exactly ``d`` steps without depending on
    float rounding (the paper's 5 steps are 0.45 s at dt = 0.1 s, as in paper_triangle.toml).
    """
    c = campaign_of(scenario)
    channels = scenario.channels
    if c.delay_steps is not None:
        channels = replace(channels, slow_latency=(draw.delay_steps - 0.5) * scenario.timing.dt)
    channels = replace(channels, fast_loss=draw.fast_loss, slow_loss=draw.slow_loss)
    formations = scenario.formations
    if draw.command_time is not None:
        first = formations[0]
        formations = (
            first,
            _commanded(
                first,
                draw.command_time,
                draw.formation_scale or 1.0,
                draw.formation_rotation or 0.0,
            ),
        )
    faults = tuple(
        sorted(
            (
                FaultEvent(at=at, vehicle=vid, channel=Channel.FAST, action=FaultAction.FAIL)
                for vid, at in draw.faults
            ),
            key=lambda e: e.at,
        )
    )
    variant = replace(
        scenario,
        seed=draw.seed,
        channels=channels,
        formations=formations,
        faults=faults,
        campaign=None,
    )
    return parse_scenario(variant.to_dict(), f"<campaign run {draw.index}>")
