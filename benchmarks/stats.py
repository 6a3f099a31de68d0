"""Order statistics for the benchmark tables."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np


def percentile(values: Sequence[float], q: float) -> float:
    """Return the q-th percentile, q in 0–100, by linear interpolation; NaN for no values."""
    if len(values) == 0:
        return math.nan
    return float(np.percentile(np.asarray(values, dtype=float), q))


def median(values: Sequence[float]) -> float:
    return percentile(values, 50.0)


def summary(values: Sequence[float]) -> dict[str, float]:
    """n, p50, p99, mean and max of one sample."""
    array = np.asarray(values, dtype=float)
    if array.size == 0:
        return {'n': 0, 'p50': math.nan, 'p99': math.nan, 'mean': math.nan, 'max': math.nan}
    return {'n': int(array.size), 'p50': float(np.percentile(array, 50.0)),
            'p99': float(np.percentile(array, 99.0)), 'mean': float(array.mean()),
            'max': float(array.max())}
