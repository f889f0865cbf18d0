"""A :class:`orchestrator.run_result.RunResult` as tidy pandas frames (the ``api`` extra).

One row per observation, one column per variable, units in the column names' docs below:

* ``vehicles``: ``t`` (s), ``step``, ``vehicle``, ``x``, ``y`` (m), ``vx``, ``vy`` (m/s),
  ``ux``, ``uy`` (m/s^2 applied), ``mode``, ``problem`` -- per recorded time and vehicle;
* ``pairs``: ``t``, ``step``, ``i``, ``j``, ``linked``, ``distance`` (m) -- per time and pair;
* ``neighbours``: ``t``, ``step``, ``vehicle``, ``neighbour``, ``info_age`` (steps, NaN: no
  plan used), ``faulty`` (in ``V_F``), ``lost`` -- per time, vehicle and graph neighbour;
* ``events``: the injected faults, ``t``, ``kind``, ``vehicle`` and what else they carry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

    from orchestrator.run_result import RunResult

__all__ = ["RunFrames", "run_frames"]


@dataclass(frozen=True)
class RunFrames:
    """The tidy frames of one run (see the module docstring)."""

    vehicles: pd.DataFrame
    pairs: pd.DataFrame
    neighbours: pd.DataFrame
    events: pd.DataFrame


def run_frames(result: RunResult) -> RunFrames:
    """The frames of ``result``; ImportError (with the install hint) without pandas."""
    try:
        import pandas as pd
    except ImportError as exc:
        raise ImportError("to_pandas needs pandas: pip install -e '.[api]'") from exc
    n_t, n_v = result.times.shape[0], len(result.ids)
    steps = np.arange(n_t)
    vehicles = pd.DataFrame(
        {
            "t": np.repeat(result.times, n_v),
            "step": np.repeat(steps, n_v),
            "vehicle": np.tile(np.array(result.ids), n_t),
            "x": result.positions[:, :, 0].ravel(),
            "y": result.positions[:, :, 1].ravel(),
            "vx": result.velocities[:, :, 0].ravel(),
            "vy": result.velocities[:, :, 1].ravel(),
            "ux": result.inputs[:, :, 0].ravel(),
            "uy": result.inputs[:, :, 1].ravel(),
            "mode": result.modes.ravel(),
            "problem": result.problems.ravel(),
        }
    )
    n_p = len(result.pairs)
    pair_i = np.array([i for i, _ in result.pairs], dtype=np.int64)
    pair_j = np.array([j for _, j in result.pairs], dtype=np.int64)
    pairs = pd.DataFrame(
        {
            "t": np.repeat(result.times, n_p),
            "step": np.repeat(steps, n_p),
            "i": np.tile(pair_i, n_t),
            "j": np.tile(pair_j, n_t),
            "linked": np.tile(result.linked, n_t),
            "distance": result.distances.ravel(),
        }
    )
    edges = [
        (result.index(a), result.index(b))
        for i, j in result.scenario.edges
        for a, b in ((i, j), (j, i))
    ]
    rows = np.array(edges, dtype=np.int64).reshape(-1, 2)
    n_e = rows.shape[0]
    ids = np.array(result.ids)
    neighbours = pd.DataFrame(
        {
            "t": np.repeat(result.times, n_e),
            "step": np.repeat(steps, n_e),
            "vehicle": np.tile(ids[rows[:, 0]], n_t),
            "neighbour": np.tile(ids[rows[:, 1]], n_t),
            "info_age": result.info_ages[:, rows[:, 0], rows[:, 1]].ravel(),
            "faulty": result.faulty[:, rows[:, 0], rows[:, 1]].ravel(),
            "lost": result.lost[:, rows[:, 0], rows[:, 1]].ravel(),
        }
    )
    events = pd.DataFrame(
        list(result.events), columns=None if result.events else ["t", "kind", "vehicle"]
    )
    return RunFrames(vehicles, pairs, neighbours, events)
