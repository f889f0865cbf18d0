"""The set-up matrices of a scenario's vehicle model, computed once and handed to each vehicle.

The zero-order-hold axis (:func:`agents.dynamics.zoh_axis`, a matrix exponential) and the
terminal weight (:func:`agents.dynamics.terminal_weight`, a Riccati solve) are the only uses of
``scipy.linalg`` on a vehicle, and importing it costs each vehicle process about 0.1 s of CPU.
The orchestrator computes both once (``fleet live`` writes them into the run folder) and each
vehicle reads them (``python -m agents --setup FILE``). The file is JSON; a float's ``repr``
reads back to the same bits, so a vehicle gets exactly what it would have computed. A vehicle
uses the file only when its inputs (damping, ``dt``, ``Q``, ``R``) equal its own scenario's;
without a usable file it computes the matrices itself. See docs/vehicle_process.md.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from agents.dynamics import NU, NX, discretize, terminal_weight, zoh_axis
from agents.scenario import Scenario

FloatArray = npt.NDArray[np.float64]

SETUP_FILE = "model_setup.json"
FORMAT = "drhc-model-setup/1"


def cost_weights(scenario: Scenario) -> tuple[FloatArray, FloatArray]:
    """The stage weights ``(Q (4x4), R (2x2))`` of the scenario: position/velocity and input."""
    w = scenario.weights
    Q = np.diag([w.q_position, w.q_position, w.q_velocity, w.q_velocity])
    R = np.diag([w.r, w.r])
    return Q, R


@dataclass(frozen=True, slots=True)
class ModelSetup:
    """The outputs ``axis`` (``zoh_axis(damping, dt)``) and ``P`` (the terminal weight of that
    model under ``Q``, ``R``), with the inputs they were computed from."""

    damping: float  # 1/s
    dt: float  # s
    Q: FloatArray  # (4, 4)
    R: FloatArray  # (2, 2)
    axis: tuple[float, float, float, float]  # (a_pv, a_vv, b_p, b_v)
    P: FloatArray  # (4, 4)

    @classmethod
    def of(cls, scenario: Scenario) -> ModelSetup:
        """Compute the set-up of ``scenario`` (needs ``scipy.linalg``)."""
        v, dt = scenario.vehicle, scenario.timing.dt
        Q, R = cost_weights(scenario)
        model = discretize(v.damping, dt, v.u_max, v.v_max)
        return cls(v.damping, dt, Q, R, zoh_axis(v.damping, dt), terminal_weight(model, Q, R))

    def fits(self, damping: float, dt: float, Q: FloatArray, R: FloatArray) -> bool:
        """Whether these are the set-up's inputs, bit for bit (0.0 is not -0.0)."""
        return _bits(self.damping, self.dt, self.Q, self.R) == _bits(damping, dt, Q, R)

    def write(self, path: Path) -> None:
        """Write the set-up into ``path`` (:meth:`to_json`)."""
        path.write_text(self.to_json())

    def to_json(self) -> str:
        """The set-up as one JSON line (floats as ``repr``: they read back to the same bits)."""
        doc = {
            "format": FORMAT,
            "damping": self.damping,
            "dt": self.dt,
            "Q": self.Q.tolist(),
            "R": self.R.tolist(),
            "axis": list(self.axis),
            "P": self.P.tolist(),
        }
        return json.dumps(doc) + "\n"

    @classmethod
    def read(cls, path: Path) -> ModelSetup:
        """The set-up in ``path``; ValueError when it is not one (OSError when unreadable)."""
        return cls.read_doc(json.loads(path.read_text()))

    @classmethod
    def read_doc(cls, doc: Any) -> ModelSetup:
        """The set-up of a parsed JSON document; ValueError when it is not one."""
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} document")
        axis = _floats(doc.get("axis"), (4,), "axis")
        return cls(
            damping=float(_floats(doc.get("damping"), (), "damping")),
            dt=float(_floats(doc.get("dt"), (), "dt")),
            Q=_floats(doc.get("Q"), (NX, NX), "Q"),
            R=_floats(doc.get("R"), (NU, NU), "R"),
            axis=(float(axis[0]), float(axis[1]), float(axis[2]), float(axis[3])),
            P=_floats(doc.get("P"), (NX, NX), "P"),
        )


def setup_from(path: Path | None) -> ModelSetup | None:
    """The set-up in ``path``, or None without a file or with an unusable one (reported on
    stderr): the mission then computes the matrices itself."""
    if path is None:
        return None
    try:
        return ModelSetup.read(path)
    except (OSError, ValueError) as exc:
        print(f"--setup {path}: {exc}; computing the model's matrices", file=sys.stderr)
        return None


def _floats(value: Any, shape: tuple[int, ...], name: str) -> FloatArray:
    """``value`` (nested lists) as a read-only array of ``shape`` of finite floats."""
    if not all(type(x) is float and math.isfinite(x) for x in _leaves(value)):
        raise ValueError(f"{name}: expected finite floats")
    out = np.array(value, dtype=np.float64)  # ValueError when ragged
    if out.shape != shape:
        raise ValueError(f"{name}: shape {out.shape}, expected {shape}")
    out.setflags(write=False)
    return out


def _bits(*values: float | FloatArray) -> bytes:
    return b"".join(np.asarray(v, dtype=np.float64).tobytes() for v in values)


def _leaves(value: Any) -> Iterator[Any]:
    if isinstance(value, list):
        for item in value:
            yield from _leaves(item)
    else:
        yield value
