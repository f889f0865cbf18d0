"""Small statistics helpers: every timing is reported as a median and a p99 over many samples."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def median(samples: Sequence[float] | FloatArray) -> float:
    """Median of the samples; NaN for none."""
    a = np.asarray(samples, dtype=np.float64)
    return float(np.median(a)) if a.size else float("nan")


def p99(samples: Sequence[float] | FloatArray) -> float:
    """99th percentile (linear interpolation) of the samples; NaN for none. Over ~200 samples it
    sits between the two largest, so it is a tail indicator, not a precise quantile."""
    a = np.asarray(samples, dtype=np.float64)
    return float(np.percentile(a, 99.0)) if a.size else float("nan")


def ms(seconds: float) -> str:
    """A duration in seconds formatted as milliseconds."""
    return "n/a" if not np.isfinite(seconds) else f"{seconds * 1e3:.3f}"
