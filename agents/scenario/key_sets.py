"""The keys of every table of a scenario file, in one place (:mod:`agents.scenario.keys`): the
loader's tables (:class:`agents.scenario.readers.Table`) take their known keys, defaults and fixed
bounds from here, and so do ``fleet schema`` (:mod:`agents.scenario.json_schema`) and the "did
you mean" hints of unknown keys. ``scenarios/README.md`` documents every key for people. Units:
s, m, m/s, m/s^2, degrees.
"""

from __future__ import annotations

from typing import Any

from agents.algorithm import Algorithm
from agents.scenario.keys import Key, KeySet, number, optional
from agents.scenario.limits import (
    MAX_ACCEL,
    MAX_COORD,
    MAX_D_MIN,
    MAX_DAMPING,
    MAX_DT,
    MAX_NAME_LENGTH,
    MAX_SEED,
    MAX_STEPS,
    MAX_TIME,
    MAX_VEHICLE_ID,
    MAX_VELOCITY,
    MAX_WEIGHT,
    MIN_ACCEL,
    MIN_D_MIN,
    MIN_DT,
    MIN_INPUT_WEIGHT,
    MIN_VELOCITY,
)
from agents.scenario.tables import ProcessAction
from bus.messages import Channel, FaultAction

__all__ = ["RUN_KEY_SETS", "all_key_sets", "key_set"]

_WEIGHT: dict[str, Any] = {"ge": 0.0, "le": MAX_WEIGHT}
_PROBABILITY: dict[str, Any] = {"ge": 0.0, "lt": 1.0}
_TIME: dict[str, Any] = {"ge": 0.0, "le": MAX_TIME}
_COORD: dict[str, Any] = {"ge": -MAX_COORD, "le": MAX_COORD}
_VELOCITY: dict[str, Any] = {"ge": -MAX_VELOCITY, "le": MAX_VELOCITY}
_FAULT_ACTIONS = tuple(a.value for a in (*FaultAction, *ProcessAction))

RUN_KEY_SETS: tuple[KeySet, ...] = (
    KeySet(
        "",
        "A scenario: one run of the fleet (scenarios/README.md).",
        (
            Key(
                "name",
                "name",
                "",
                f"Scenario name, 1 to {MAX_NAME_LENGTH} of A-Z a-z 0-9 _ - . (not starting"
                " with . or -): one path component of the result folders.",
            ),
            optional("description", "string", "", "Free text for people.", ""),
            optional(
                "seed", "integer", "", "Seed of the run's random choices.", 0, ge=0, le=MAX_SEED
            ),
            optional(
                "algorithm",
                "choice",
                "",
                "naive: the paper's Algorithm 1; reconfigurable: Algorithm 2; paper: the"
                " paper-literal Algorithm 2.",
                Algorithm.RECONFIGURABLE.value,
                choices=tuple(a.value for a in Algorithm),
            ),
            Key("timing", "table", "", "Discretisation and length of the run.", table="timing"),
            Key("vehicle", "table", "", "The fleet's common vehicle model.", table="vehicle"),
            Key("weights", "table", "", "MPC cost weights.", table="weights"),
            Key("safety", "table", "", "The minimum distance.", table="safety"),
            Key(
                "reconfiguration",
                "table",
                "",
                "Fault handling of Algorithm 2.",
                table="reconfiguration",
            ),
            Key("channels", "table", "", "Nominal behaviour of the channels.", table="channels"),
            Key("target", "table", "", "The fleet's reference point.", table="target"),
            Key("vehicles", "tables", "", "The vehicles, 1 to 64.", table="vehicles[]"),
            Key("links", "tables", "", "The interaction graph.", table="links[]"),
            Key("formations", "tables", "", "The formation schedule.", table="formations[]"),
            optional("faults", "tables", "", "The fault script.", [], table="faults[]"),
            optional(
                "campaign",
                "table",
                "",
                "Ranges of a Monte Carlo campaign (fleet campaign only).",
                None,
                table="campaign",
            ),
        ),
    ),
    KeySet(
        "timing",
        "Discretisation and length of the run.",
        (
            number("dt", "s", "Sampling period: one control step.", ge=MIN_DT, le=MAX_DT),
            Key("horizon", "integer", "steps", "MPC prediction horizon H.", ge=2, le=200),
            number(
                "duration",
                "s",
                f">= dt, at most {MAX_STEPS} steps: length of the run.",
                le=MAX_TIME,
            ),
        ),
    ),
    KeySet(
        "vehicle",
        "Per axis p' = v, v' = -damping v + u.",
        (
            number("damping", "1/s", "Velocity damping.", ge=0.0, le=MAX_DAMPING),
            number("u_max", "m/s^2", "Input bound per axis.", ge=MIN_ACCEL, le=MAX_ACCEL),
            number("v_max", "m/s", "Velocity bound per axis.", ge=MIN_VELOCITY, le=MAX_VELOCITY),
        ),
    ),
    KeySet(
        "weights",
        "MPC cost weights (dimensionless, on squared errors in SI units).",
        (
            number("q_position", "", "Tracking weight on the position error.", **_WEIGHT),
            number("q_velocity", "", "Tracking weight on the velocity error.", **_WEIGHT),
            number("r", "", "Input weight.", ge=MIN_INPUT_WEIGHT, le=MAX_WEIGHT),
            number("s_position", "", "Formation weight on relative positions.", **_WEIGHT),
            number("s_velocity", "", "Formation weight on relative velocities.", **_WEIGHT),
            number("slack_linear", "per m", "Linear collision-slack penalty.", **_WEIGHT),
            number("slack_quadratic", "per m^2", "Quadratic collision-slack penalty.", **_WEIGHT),
        ),
    ),
    KeySet(
        "safety",
        "The minimum distance.",
        (
            number(
                "d_min",
                "m",
                "Minimum distance between any two vehicles (and linked slots).",
                ge=MIN_D_MIN,
                le=MAX_D_MIN,
            ),
        ),
    ),
    KeySet(
        "reconfiguration",
        "Fault handling of Algorithm 2.",
        (
            number(
                "mu",
                "m/s^2 per replan per axis",
                "Input-rate bound (paper eq. 19f).",
                ge=MIN_ACCEL,
                le=MAX_ACCEL,
            ),
            number("recovery_hold", "s", "Heard this long without gap: recovered.", **_TIME),
            number("lost_after", "s", "> channels.t_c: silent this long: lost.", le=MAX_TIME),
            Key("max_age", "integer", "steps", "Older plans are never used.", ge=1, le=MAX_STEPS),
            optional("tube", "boolean", "", "false drops the tube margin (ablation).", True),
            optional("planes", "boolean", "", "Agreed separating planes (Alg. 2).", False),
        ),
    ),
    KeySet(
        "channels",
        "Nominal behaviour of the fast and slow channels.",
        (
            number("t_c", "s", ">= timing.dt: fast-channel fault timeout.", le=MAX_TIME),
            number("fast_latency", "s", "< timing.dt: fast-channel delay.", ge=0.0),
            optional("fast_jitter", "number", "s", "Fast-channel extra delay.", 0.0, **_TIME),
            optional(
                "fast_loss", "number", "", "Fast-channel loss probability.", 0.0, **_PROBABILITY
            ),
            number("slow_latency", "s", "Slow-channel delay.", **_TIME),
            optional("slow_jitter", "number", "s", "Slow-channel extra delay.", 0.0, **_TIME),
            optional(
                "slow_loss", "number", "", "Slow-channel loss probability.", 0.0, **_PROBABILITY
            ),
        ),
    ),
    KeySet(
        "target",
        "Vehicle i's target: position + velocity t + slot_i(t).",
        (
            Key("position", "pair", "m", "Reference point at t = 0.", **_COORD),
            optional(
                "velocity", "pair", "m/s", "Within vehicle.v_max per axis.", [0.0, 0.0], **_VELOCITY
            ),
        ),
    ),
    KeySet(
        "vehicles[]",
        "One vehicle and its initial state.",
        (
            Key("id", "integer", "", "Unique vehicle id.", ge=1, le=MAX_VEHICLE_ID),
            Key("position", "pair", "m", "Initial position, >= d_min from the others.", **_COORD),
            optional(
                "velocity",
                "pair",
                "m/s",
                "Initial velocity, within v_max.",
                [0.0, 0.0],
                **_VELOCITY,
            ),
        ),
    ),
    KeySet(
        "links[]",
        "One undirected link of the interaction graph.",
        (Key("between", "id_pair", "", "Two different defined vehicle ids."),),
    ),
    KeySet(
        "formations[]",
        "A formation in force from at until the next one: slots, or a formation relative to an"
        " earlier one (from, then rotate, scale, translate, permute).",
        (
            number("at", "s", "First 0, then strictly increasing."),
            optional(
                "slots",
                "slots",
                "m",
                "Offset of each vehicle from the reference point: id = [x, y].",
                None,
                **_COORD,
            ),
            optional(
                "from", "integer", "", "Index of an earlier formation to start from.", None, ge=0
            ),
            optional(
                "rotate",
                "number",
                "degrees",
                "Counter-clockwise about the centroid of the slots.",
                0.0,
                ge=-360.0,
                le=360.0,
                needs="from",
            ),
            optional(
                "scale",
                "number",
                "",
                "Factor about the centroid of the slots.",
                1.0,
                gt=0.0,
                le=1e3,
                needs="from",
            ),
            optional(
                "translate", "pair", "m", "Shift of every slot.", [0.0, 0.0], **_COORD, needs="from"
            ),
            optional(
                "permute",
                "id_map",
                "",
                "i = j: vehicle i takes vehicle j's slot (a permutation).",
                {},
                needs="from",
            ),
        ),
        one_of=("slots", "from"),
    ),
    KeySet(
        "faults[]",
        "One event of the fault script: a channel action (with channel) or a process action.",
        (
            number("at", "s", "Within [0, timing.duration]."),
            Key("vehicle", "integer", "", "A defined vehicle id."),
            optional(
                "channel",
                "choice",
                "",
                "Required for a channel action, not allowed for a process one.",
                None,
                choices=tuple(c.value for c in Channel),
            ),
            Key("action", "choice", "", "What happens.", choices=_FAULT_ACTIONS),
            optional("latency", "number", "s", "degrade only: new latency.", None, **_TIME),
            optional("loss", "number", "", "degrade only: new loss.", None, **_PROBABILITY),
            optional("duplicate", "number", "", "degrade only.", None, ge=0.0, le=1.0),
            optional("reorder", "number", "", "degrade only.", None, ge=0.0, le=1.0),
        ),
    ),
)
"""The keys of every table a run reads, the top level (``""``) first; an entry of an array of
tables is ``name[]``. ``[campaign]`` and its families are in :mod:`agents.scenario.campaign_keys`,
imported on demand (:func:`all_key_sets`): only ``fleet campaign`` reads them, and the vehicles
import this module at start-up."""

_BY_NAME = {keys.name: keys for keys in RUN_KEY_SETS}


def all_key_sets() -> tuple[KeySet, ...]:
    """The keys of every table: :data:`RUN_KEY_SETS`, then ``[campaign]`` and
    ``[campaign.families]``."""
    from agents.scenario.campaign_keys import CAMPAIGN_KEY_SETS

    return (*RUN_KEY_SETS, *CAMPAIGN_KEY_SETS)


def key_set(name: str) -> KeySet:
    """The keys of table ``name`` (``""``, ``"timing"``, ``"vehicles[]"``, ``"campaign.families"``)."""
    if name not in _BY_NAME:
        _BY_NAME.update((keys.name, keys) for keys in all_key_sets())
    return _BY_NAME[name]
