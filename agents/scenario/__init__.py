"""The scenario: the one description of a run that the vehicles, the simulator, the live
orchestrator and the result files all read (``scenarios/README.md`` documents every key).

Everything a user needs is imported from here: the schema (:mod:`agents.scenario.schema`) and
its loader, :func:`load_scenario` / :func:`parse_scenario`, which raise :class:`ScenarioError`.
"""

from agents.scenario.schema import (
    SPACING_TOL,
    TIME_EPS,
    Algorithm,
    Campaign,
    Channel,
    Channels,
    FaultAction,
    FaultEvent,
    Formation,
    Link,
    ProcessAction,
    ProcessFault,
    Reconfiguration,
    Safety,
    Scenario,
    ScenarioError,
    Target,
    Timing,
    Vec2,
    VehicleInit,
    VehicleParams,
    Weights,
    load_scenario,
    parse_scenario,
)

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
