"""Which control commands a vehicle obeys: its own run's only, and only a plausible start.

The orchestrator names its run with a random ``run_id``, gives it to every vehicle on the
command line (``--run-id``) and puts it in every control message (start, stop, fault, hang).
A vehicle obeys a command only when the ids are equal; any other command is counted
(``ctl_foreign``) and ignored, so a stray or forged command from another session (or another
fleet on the same router) cannot stop, fault, hang or start it.

A start must also be *plausible* (:func:`start_plausible`): its epoch no more than one step in
the past (the orchestrator sends it :data:`orchestrator.live_loop.START_LEAD_S` ahead) and no more
than :data:`MAX_START_AHEAD_S` ahead. Another start is counted (``ctl_implausible_start``) and
refused; the vehicle keeps waiting for a plausible one. So a start an hour ahead cannot park
the fleet, deaf to the real start and stop.

Limits, stated: the run id is not a secret against whoever can read the bus or the process
table. In insecure mode an attacker who reads it (from a control message on the bus, or from a
vehicle's command line) can forge a command the vehicles obey; the defence against that is
transport security (``fleet live --secure``: only the orchestrator may publish on the control
keys). The run id keeps out commands of other runs and blind forgeries, nothing more.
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
