"""The actuator of one vehicle and its watchdog: what reaches the motors at each step boundary.

The control loop *posts* commands (the input sequence of the plan it made at step ``m``); the
actuator applies, over ``[t_k, t_k+1)``:

- ``command``: the input ``inputs[0]`` of a command made at step ``k`` (the normal case);
- ``hold``: ``inputs[k - m]`` of the last command, while it is younger than ``brake_after``
  steps (a late control loop costs nothing: the plan its neighbours hold is followed);
- ``brake``: :func:`agents.dynamics.braking_input` once no fresh command has arrived for
  ``brake_after`` (2) steps, or when there never was one.

So a control loop that hangs after its command of step ``h - 1`` gets ``hold`` at step ``h`` and
``brake`` from step ``h + 1`` on: it brakes within two steps. Braking ends with the first fresh
command. Pure (no clock, no thread): the live runtime calls it from its actuator thread, the
simulated runner once per step, with the same result.

:func:`watchdog_row` is the telemetry row of a step the actuator ran without a command (the
control loop was late, hung or stalled): ground truth (state, applied input), ``problem``
``"watchdog"``, ``qp_status`` ``"watchdog:hold"`` / ``"watchdog:brake"``, mode FAILSAFE while
braking, no information age (no neighbour plan was used), and the counters
``watchdog_steps`` (cumulative) and ``watchdog_brake_from`` (first step of the latest braking).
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
