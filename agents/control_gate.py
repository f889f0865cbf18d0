"""Which control commands a vehicle obeys: its own run's only, and only a plausible start.

A command is obeyed when its ``run_id`` is the vehicle's (else ``ctl_foreign``); a start only
when its epoch (wall s) lies at most one step past and :data:`MAX_START_AHEAD_S` ahead (else
``ctl_implausible_start``). Why, and its limits: ``docs/protocol.md``, "Control commands".
"""

from __future__ import annotations

from dataclasses import dataclass

from bus.messages import FaultCmd, HangCmd, StartMsg, StopMsg

__all__ = ["MAX_START_AHEAD_S", "ControlGate", "start_plausible"]

MAX_START_AHEAD_S = 5.0
"""Wall seconds: a start epoch further ahead than this is refused."""

ControlMsg = StartMsg | StopMsg | FaultCmd | HangCmd


def start_plausible(epoch: float, now: float, period: float) -> bool:
    """True when a start at wall-clock ``epoch`` (s) is plausible at wall-clock ``now`` (s): at
    most one step (``period`` wall s) in the past and at most :data:`MAX_START_AHEAD_S` ahead."""
    return now - period <= epoch <= now + MAX_START_AHEAD_S


@dataclass
class ControlGate:
    """The vehicle's filter of control commands for run ``run_id``; ``period`` is the wall
    time of one step (s). Counts what it refused."""

    run_id: str
    period: float
    foreign: int = 0  # commands of another run id, ignored
    implausible_start: int = 0  # starts of this run refused for their epoch

    def admit(self, msg: ControlMsg) -> bool:
        """True when ``msg`` comes from this vehicle's run (else counted)."""
        if msg.run_id == self.run_id:
            return True
        self.foreign += 1
        return False

    def admit_start(self, msg: StartMsg, now: float) -> bool:
        """True when ``msg`` is this run's start with a plausible epoch at wall time ``now``."""
        if not self.admit(msg):
            return False
        if start_plausible(msg.epoch, now, self.period):
            return True
        self.implausible_start += 1
        return False

    def counters(self) -> dict[str, int]:
        """The non-zero refusal counts, named as in the telemetry counters."""
        out: dict[str, int] = {}
        if self.foreign:
            out["ctl_foreign"] = self.foreign
        if self.implausible_start:
            out["ctl_implausible_start"] = self.implausible_start
        return out
