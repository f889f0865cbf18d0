"""Vehicle model: a 2-D double integrator with velocity damping, exactly discretized.

Continuous time, per axis: ``p' = v``, ``v' = -c v + u`` with damping ``c`` (1/s) and the input
``u`` an acceleration (m/s^2). State ``x = [px, py, vx, vy]`` (m, m/s, world frame), input
``u = [ax, ay]``. The zero-order-hold discretization at period ``dt`` is exact, so the plant of a
vehicle and the predictions of its neighbours' controllers agree to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

NX = 4  # state size: px, py, vx, vy
NU = 2  # input size: ax, ay
POS = slice(0, 2)
VEL = slice(2, 4)


@dataclass(frozen=True, slots=True)
class DiscreteModel:
    """``x_{k+1} = A x_k + B u_k`` at period ``dt`` (s), with box limits per axis."""

    A: FloatArray  # (4, 4)
    B: FloatArray  # (4, 2)
    dt: float  # s
    damping: float  # 1/s
    u_max: float  # m/s^2, |u_axis| <= u_max
    v_max: float  # m/s, |v_axis| <= v_max

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """The state one period after ``x`` with ``u`` held constant."""
        return self.A @ x + self.B @ u

    def rollout(self, x0: FloatArray, inputs: FloatArray) -> FloatArray:
        """States ``(len(inputs) + 1, 4)`` from ``x0`` under the input sequence ``(n, 2)``."""
        states = np.empty((inputs.shape[0] + 1, NX))
        states[0] = x0
        for t in range(inputs.shape[0]):
            states[t + 1] = self.A @ states[t] + self.B @ inputs[t]
        return states


@dataclass(frozen=True, slots=True)
class Prediction:
    """A model's states over ``n`` steps as one product: ``x_1..x_n = phi x_0 + gamma u``
    with ``u = (u_0..u_{n-1})`` stacked. For the controller's per-step rollouts of a shifted
    plan, where a loop of ``n`` small matrix products costs tens of microseconds."""

    phi: FloatArray  # (4n, 4): A^1 .. A^n stacked
    gamma: FloatArray  # (4n, 2n): block lower triangular, block (t, s) = A^(t-s) B

    @classmethod
    def of(cls, model: DiscreteModel, n: int) -> Prediction:
        phi = np.empty((NX * n, NX))
        gamma = np.zeros((NX * n, NU * n))
        power = np.eye(NX)
        responses = []  # A^i B, i = 0..n-1
        for t in range(n):
            responses.append(power @ model.B)
            power = model.A @ power
            phi[NX * t : NX * (t + 1)] = power
        for t in range(n):
            for s in range(t + 1):
                gamma[NX * t : NX * (t + 1), NU * s : NU * (s + 1)] = responses[t - s]
        phi.setflags(write=False)
        gamma.setflags(write=False)
        return cls(phi, gamma)

    def states(self, x0: FloatArray, inputs: FloatArray) -> FloatArray:
        """States ``(m, 4)`` at steps 1..m from ``x0`` under ``inputs`` ``(m, 2)``, m <= n."""
        m = inputs.shape[0]
        out = self.phi[: NX * m] @ x0 + self.gamma[: NX * m, : NU * m] @ inputs.ravel()
        return np.asarray(out.reshape(m, NX))


def zoh_axis(damping: float, dt: float) -> tuple[float, float, float, float]:
    """Per-axis exact discretization: ``(a_pv, a_vv, b_p, b_v)`` with
    ``p+ = p + a_pv v + b_p u`` and ``v+ = a_vv v + b_v u``. ``damping = 0`` is the plain
    double integrator (the limit of the damped formulas)."""
    if dt <= 0:
        raise ValueError(f"dt must be > 0 (got {dt})")
    if damping < 0:
        raise ValueError(f"damping must be >= 0 (got {damping})")
    # exp([[Ac, Bc], [0, 0]] dt) of the axis (p, v | u): robust for every damping, where the
    # closed form (dt/c - (1 - e^{-c dt})/c^2) cancels catastrophically for small c dt
    import scipy.linalg  # here: the import costs a vehicle 0.1 s (agents/model_setup.py)

    M = np.array([[0.0, 1.0, 0.0], [0.0, -damping, 1.0], [0.0, 0.0, 0.0]]) * dt
    E = scipy.linalg.expm(M)
    return float(E[0, 1]), float(E[1, 1]), float(E[0, 2]), float(E[1, 2])


def discretize(damping: float, dt: float, u_max: float, v_max: float) -> DiscreteModel:
    """The exact zero-order-hold model of the damped double integrator in 2-D."""
    return model_of_axis(zoh_axis(damping, dt), damping, dt, u_max, v_max)


def model_of_axis(
    axis: tuple[float, float, float, float], damping: float, dt: float, u_max: float, v_max: float
) -> DiscreteModel:
    """The 2-D model of the per-axis discretization ``axis = zoh_axis(damping, dt)``."""
    a_pv, a_vv, b_p, b_v = axis
    A = np.array(
        [
            [1.0, 0.0, a_pv, 0.0],
            [0.0, 1.0, 0.0, a_pv],
            [0.0, 0.0, a_vv, 0.0],
            [0.0, 0.0, 0.0, a_vv],
        ]
    )
    B = np.array([[b_p, 0.0], [0.0, b_p], [b_v, 0.0], [0.0, b_v]])
    return DiscreteModel(A=A, B=B, dt=dt, damping=damping, u_max=u_max, v_max=v_max)


def terminal_weight(model: DiscreteModel, Q: FloatArray, R: FloatArray) -> FloatArray:
    """The terminal cost matrix ``P`` (4x4): the stabilizing solution of the discrete algebraic
    Riccati equation for ``(A, B, Q, R)``, i.e. the infinite-horizon LQR cost-to-go.

    A position weight of zero leaves position undetectable; a tiny floor keeps the DARE
    well-posed without changing the cost noticeably."""
    import scipy.linalg  # here: the import costs a vehicle 0.1 s (agents/model_setup.py)

    Qr = Q + 1e-6 * np.eye(NX)
    P = scipy.linalg.solve_discrete_are(model.A, model.B, Qr, R)
    return np.asarray(0.5 * (P + P.T), dtype=np.float64)


def braking_input(model: DiscreteModel, v: FloatArray) -> FloatArray:
    """The input that brings velocity ``v`` (2,) to rest fastest within the input box: full
    deceleration per axis, but no more than stops it within one period."""
    a_vv = model.A[2, 2]
    b_v = model.B[2, 0]
    stop = -(a_vv * v) / b_v  # input that gives v+ = 0
    u_max = model.u_max
    return np.asarray(np.minimum(np.maximum(stop, -u_max), u_max))  # (np.clip's wrapper costs)
