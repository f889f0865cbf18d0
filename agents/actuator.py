"""The actuator of one vehicle and its watchdog: what reaches the motors at each step boundary.

Over ``[t_k, t_k+1)`` it applies the command made at step ``k``, else the last command's input
for that step (``hold``) while it is younger than ``brake_after`` (2) steps, else
:func:`agents.dynamics.braking_input`. Pure (no clock, no thread). :func:`watchdog_row` is the
telemetry row of a step run without a command. See ``docs/vehicle_process.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from agents.dynamics import DiscreteModel, braking_input
from bus.messages import TelemetryMsg, VehicleMode

FloatArray = npt.NDArray[np.float64]

__all__ = ["BRAKE_AFTER", "Actuator", "Source", "watchdog_row"]

BRAKE_AFTER = 2
"""Steps without a fresh command after which the actuator brakes."""

Source = Literal["command", "hold", "brake"]


@dataclass
class Actuator:
    """The watchdog rule of one vehicle's actuator (see the module docstring)."""

    model: DiscreteModel
    brake_after: int = BRAKE_AFTER
    command_step: int | None = field(default=None, init=False)  # m of the last command
    _inputs: FloatArray | None = field(default=None, init=False)
    brake_from: int | None = field(default=None, init=False)  # first step of the last braking
    braking: bool = field(default=False, init=False)
    watchdog_steps: int = field(default=0, init=False)  # steps run without a fresh command
    brake_steps: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if self.brake_after < 1:
            raise ValueError(f"brake_after must be >= 1, got {self.brake_after}")

    def command(self, step: int, inputs: FloatArray) -> None:
        """A command made at ``step``: the plan's inputs ``(H, 2)`` from that step on."""
        if self.command_step is not None and step < self.command_step:
            return  # never go back to an older plan
        self.command_step = step
        self._inputs = np.asarray(inputs, dtype=np.float64)

    def input_for(self, k: int, x: FloatArray) -> tuple[FloatArray, Source]:
        """The input applied over step ``k`` from the state ``x`` (4,), and where it came from."""
        age = None if self.command_step is None else k - self.command_step
        if age == 0 and self._inputs is not None:
            self.braking = False
            return self._inputs[0].copy(), "command"
        self.watchdog_steps += 1
        if (
            age is not None
            and 0 < age < self.brake_after
            and self._inputs is not None
            and age < self._inputs.shape[0]
        ):
            return self._inputs[age].copy(), "hold"
        if not self.braking:
            self.braking = True
            self.brake_from = k
        self.brake_steps += 1
        return braking_input(self.model, np.asarray(x[2:], dtype=np.float64)), "brake"


def watchdog_row(
    last: TelemetryMsg | None,
    *,
    vid: int,
    boot: int,
    k: int,
    t: float,
    x: FloatArray,
    u: FloatArray,
    source: Source,
    actuator: Actuator,
    deadline_misses: int,
) -> TelemetryMsg:
    """The telemetry row of step ``k`` run by the actuator alone (``source`` hold or brake),
    based on the control loop's last row ``last`` (what the vehicle last believed)."""
    counters = dict(last.counters) if last is not None else {}
    counters["watchdog_steps"] = actuator.watchdog_steps
    if actuator.brake_from is not None:
        counters["watchdog_brake_from"] = actuator.brake_from
    mode = (
        VehicleMode.FAILSAFE
        if source == "brake"
        else (last.mode if last is not None else VehicleMode.NORMAL)
    )
    base = last or TelemetryMsg(
        sender=vid,
        boot=boot,
        step=k,
        t=t,
        state=x,
        applied=u,
        mode=mode,
        faulty_neighbours=(),
        lost_neighbours=(),
        info_age={},
        solve_ms=0.0,
        qp_status="",
        fast_ok=True,
        slow_ok=True,
        deadline_misses=0,
        qp_failures=0,
    )
    return replace(
        base,
        step=k,
        t=t,
        state=np.asarray(x, dtype=np.float64).copy(),
        applied=np.asarray(u, dtype=np.float64).copy(),
        mode=mode,
        info_age={},
        solve_ms=0.0,
        qp_status=f"watchdog:{source}",
        deadline_misses=deadline_misses,
        step_late_ms=0.0,
        problem="watchdog",
        fast_latency_ms=(),
        counters=counters,
    )
