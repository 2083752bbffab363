"""The t-interval of a mean, the one formula behind the training report's cells and the study's exports."""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["mean_t_interval"]


def mean_t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean, sample standard deviation and half-width ``t((1 + level) / 2, n − 1) · sd / √n`` of
    at least two values (the interval is mean ± half-width)."""
    n = len(values)
    if n < 2:
        raise ValueError(f"a t-interval needs at least two values, got {n}")
    from scipy import stats

    mean = math.fsum(values) / n
    sd = float(stats.tstd(values))
    return mean, sd, float(stats.t.ppf((1 + level) / 2, n - 1)) * (sd / math.sqrt(n))
