"""The fault script as a player: the scenario's ``[[faults]]`` events (``Scenario.faults`` and
``Scenario.process_faults``) become typed actions, each handed out once, when it is due at the
step or time the caller passes in (nothing here reads a clock). ``fleet sim`` plays it step by
step (:func:`orchestrator.sim.run_sim`), ``fleet live`` by the shared time axis
(:mod:`orchestrator.live_faults`); both turn a channel action into its bus command here.

Due: at step ``k`` an action scripted at ``at`` (s) is due when ``k`` is its first step
(``Scenario.first_step_at(at) <= k``); at time ``t`` (s) when ``at <= t`` within
:data:`agents.scenario.TIME_EPS`. One call hands out the channel actions due, then the
process actions due, each kind in script order (by ``at``, stable: the file's order at equal
times).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from agents.scenario import TIME_EPS, FaultEvent, ProcessAction, Scenario
from bus.messages import Channel, FaultAction, FaultCmd, HangCmd


@dataclass(frozen=True, slots=True)
class ChannelChange:
    """From ``at`` (s) on: fail, restore or degrade ``channel`` of ``vehicle``. The degrade
    parameters (None: left as they are) come only with :attr:`FaultAction.DEGRADE`."""

    at: float
    vehicle: int
    channel: Channel
    action: FaultAction
    latency: float | None = None  # s
    loss: float | None = None  # probability in [0, 1)
    duplicate: float | None = None  # probability in [0, 1]
    reorder: float | None = None  # probability in [0, 1]

    @property
    def kind(self) -> str:
        """Its event kind in the result files, e.g. ``fail_fast``."""
        return f"{self.action.value}_{self.channel.value}"


@dataclass(frozen=True, slots=True)
class ProcessChange:
    """From ``at`` (s) on: do ``action`` (kill, stop, cont, hang, restart) to ``vehicle``."""

    at: float
    vehicle: int
    action: ProcessAction

    @property
    def kind(self) -> str:
        """Its event kind in the result files, e.g. ``kill``."""
        return self.action.value


FaultStep = ChannelChange | ProcessChange


class FaultPlayer:
    """Hands out each action of a fault script once, when due (see the module docstring).
    ``first_step`` maps a script time (s) to the first step on which it takes effect."""

    def __init__(
        self,
        channel: Sequence[ChannelChange],
        process: Sequence[ProcessChange],
        first_step: Callable[[float], int],
    ) -> None:
        self.channel: tuple[ChannelChange, ...] = tuple(sorted(channel, key=lambda a: a.at))
        self.process: tuple[ProcessChange, ...] = tuple(sorted(process, key=lambda a: a.at))
        self._first_step = first_step
        self._next_channel = 0  # index of the first channel action not handed out
        self._next_process = 0

    @classmethod
    def of(cls, scenario: Scenario) -> FaultPlayer:
        """The player of ``scenario``'s fault script."""
        channel = [_channel_change(ev) for ev in scenario.faults]
        process = [ProcessChange(ev.at, ev.vehicle, ev.action) for ev in scenario.process_faults]
        return cls(channel, process, scenario.first_step_at)

    @property
    def pending(self) -> int:
        """Actions not handed out yet."""
        return len(self.channel) - self._next_channel + len(self.process) - self._next_process

    def at_step(self, k: int) -> list[FaultStep]:
        """The actions not handed out yet that are due at step ``k``."""
        return self._play(lambda at: self._first_step(at) <= k)

    def at_time(self, t: float) -> list[FaultStep]:
        """The actions not handed out yet that are due at time ``t`` (s)."""
        return self._play(lambda at: at <= t + TIME_EPS)

    def _play(self, due: Callable[[float], bool]) -> list[FaultStep]:
        c = self._next_channel
        while c < len(self.channel) and due(self.channel[c].at):
            c += 1
        p = self._next_process
        while p < len(self.process) and due(self.process[p].at):
            p += 1
        out: list[FaultStep] = [*self.channel[self._next_channel : c]]
        out += self.process[self._next_process : p]
        self._next_channel, self._next_process = c, p
        return out


def _channel_change(ev: FaultEvent) -> ChannelChange:
    return ChannelChange(
        at=ev.at,
        vehicle=ev.vehicle,
        channel=ev.channel,
        action=ev.action,
        latency=ev.latency,
        loss=ev.loss,
        duplicate=ev.duplicate,
        reorder=ev.reorder,
    )


def channel_command(change: ChannelChange, run_id: str = "") -> FaultCmd:
    """The bus message that carries ``change`` to its vehicle (``run_id``: the live run's)."""
    return FaultCmd(
        vehicle=change.vehicle,
        channel=change.channel,
        action=change.action,
        latency=change.latency,
        loss=change.loss,
        duplicate=change.duplicate,
        reorder=change.reorder,
        run_id=run_id,
    )


def hang_command(vehicle: int, run_id: str = "") -> HangCmd:
    """The bus message that blocks ``vehicle``'s control loop (process action ``hang``)."""
    return HangCmd(vehicle, run_id)
