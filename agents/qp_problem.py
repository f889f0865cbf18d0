"""One QP of the controller as typed data, in PIQP's form::

    minimize    0.5 z'Pz + c'z
    subject to  A z = b,   h_l <= G z <= h_u,   x_l <= z <= x_u

What :meth:`agents.qp.DrhcQp.problem` returns after an update (copies, ``P`` the full symmetric
matrix), and what the benchmarks and tests hand to other solvers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class QpProblem:
    """The arrays of one QP; ``G`` is None when there are no inequality rows."""

    P: sp.csc_matrix  # (n, n) symmetric
    c: FloatArray  # (n,)
    A: sp.csc_matrix  # (m_eq, n)
    b: FloatArray  # (m_eq,)
    G: sp.csc_matrix | None  # (m_in, n)
    h_l: FloatArray  # (m_in,)
    h_u: FloatArray  # (m_in,)
    x_l: FloatArray  # (n,)
    x_u: FloatArray  # (n,)

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return int(self.c.shape[0])

    def objective(self, z: FloatArray) -> float:
        """``0.5 z'Pz + c'z`` at ``z``."""
        return float(0.5 * z @ (self.P @ z) + self.c @ z)
