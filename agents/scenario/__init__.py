"""The scenario: the one description of a run that the vehicles, the simulator, the live
orchestrator and the result files all read (``scenarios/README.md`` documents every key).

Everything a user needs is imported from here: the schema (:mod:`agents.scenario.schema`, its
tables in :mod:`agents.scenario.tables`) and its loader (:mod:`agents.scenario.loader`),
:func:`load_scenario` / :func:`parse_scenario`, which raise :class:`ScenarioError` with every
error of a file. The keys of every table are in :mod:`agents.scenario.key_sets`, from which
:mod:`agents.scenario.json_schema` builds ``fleet schema`` (not imported here). The words the
schema shares with the bus (:class:`Channel`, :class:`FaultAction`) and the vehicles
(:class:`Algorithm`) are re-exported from where they live.
"""

from agents.algorithm import Algorithm
from agents.scenario.limits import SPACING_TOL
from agents.scenario.loader import ScenarioError, load_scenario, parse_scenario
from agents.scenario.schema import TIME_EPS, Scenario
from agents.scenario.tables import (
    Campaign,
    Channels,
    FaultEvent,
    Formation,
    Link,
    ProcessAction,
    ProcessFault,
    Reconfiguration,
    Safety,
    Target,
    Timing,
    Vec2,
    VehicleInit,
    VehicleParams,
    Weights,
)
from bus.messages import Channel, FaultAction

__all__ = [
    "SPACING_TOL",
    "TIME_EPS",
    "Algorithm",
    "Campaign",
    "Channel",
    "Channels",
    "FaultAction",
    "FaultEvent",
    "Formation",
    "Link",
    "ProcessAction",
    "ProcessFault",
    "Reconfiguration",
    "Safety",
    "Scenario",
    "ScenarioError",
    "Target",
    "Timing",
    "Vec2",
    "VehicleInit",
    "VehicleParams",
    "Weights",
    "load_scenario",
    "parse_scenario",
]
