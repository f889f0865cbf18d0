"""What a vehicle knows a priori: its model, weights, neighbours and the formation schedule.

Built from the scenario (the one schema both the vehicles and the orchestrator read). Every
vehicle knows the fleet's reference trajectory and the slot schedule, so it can predict its own
and its neighbours' targets (paper section II: targets are assigned a priori).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.controller import ControllerConfig
from agents.dynamics import NX, DiscreteModel, discretize, terminal_weight
from agents.fault_detector import DetectorParams
from agents.qp import QpWeights
from bus.channel import ChannelParams
from orchestrator.scenario import Scenario

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Mission:
    """The scenario seen from one vehicle."""

    scenario: Scenario
    vid: int
    model: DiscreteModel
    controller: ControllerConfig
    detector: DetectorParams

    @property
    def dt(self) -> float:
        return self.scenario.timing.dt

    @property
    def neighbours(self) -> tuple[int, ...]:
        return self.controller.neighbours

    def initial_state(self) -> FloatArray:
        v = self.scenario.vehicle_init(self.vid)
        return np.array([*v.position, *v.velocity], dtype=np.float64)

    def targets(self, vid: int, k: int, count: int) -> FloatArray:
        """Target states (m, m/s) of vehicle ``vid`` at steps ``k+1..k+count``, with the slot of
        the formation commanded at step ``k`` (a command is not known before it is given)."""
        sc = self.scenario
        slot = np.asarray(sc.slot(vid, k * self.dt))
        p0 = np.asarray(sc.target.position)
        vel = np.asarray(sc.target.velocity)
        t = (k + np.arange(1, count + 1))[:, None] * self.dt
        out = np.empty((count, NX))
        out[:, :2] = p0 + vel * t + slot
        out[:, 2:] = vel
        return out

    def offsets(self, k: int) -> dict[int, FloatArray]:
        """Desired ``x_me - x_j`` (4,) per neighbour at step ``k``."""
        out = {}
        for j in self.neighbours:
            r = self.scenario.desired_offset(self.vid, j, k * self.dt)
            out[j] = np.array([r[0], r[1], 0.0, 0.0])
        return out


def mission_for(scenario: Scenario, vid: int) -> Mission:
    """The mission of vehicle ``vid`` in ``scenario``."""
    t, v, w = scenario.timing, scenario.vehicle, scenario.weights
    model = discretize(v.damping, t.dt, v.u_max, v.v_max)
    Q = np.diag([w.q_position, w.q_position, w.q_velocity, w.q_velocity])
    R = np.diag([w.r, w.r])
    S = np.diag([w.s_position, w.s_position, w.s_velocity, w.s_velocity])
    weights = QpWeights(Q, R, terminal_weight(model, Q, R), S, w.slack_linear, w.slack_quadratic)
    rc = scenario.reconfiguration
    controller = ControllerConfig(
        model=model,
        weights=weights,
        horizon=t.horizon,
        neighbours=scenario.neighbours(vid),
        d_min=scenario.safety.d_min,
        mu=rc.mu,
        tail_length=min(rc.max_age, t.horizon),
        algorithm=scenario.algorithm,
        use_tube=rc.tube,
        lost_after=rc.lost_after,
    )
    detector = DetectorParams(
        t_c=scenario.channels.t_c, recovery_hold=rc.recovery_hold, lost_after=rc.lost_after
    )
    return Mission(scenario, vid, model, controller, detector)


def channel_params(scenario: Scenario) -> tuple[ChannelParams, ChannelParams]:
    """The nominal (fast, slow) channel behaviour of the scenario."""
    ch = scenario.channels
    return (
        ChannelParams(ch.fast_latency, ch.fast_jitter, ch.fast_loss),
        ChannelParams(ch.slow_latency, ch.slow_jitter, ch.slow_loss),
    )
