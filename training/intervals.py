"""The two intervals behind the training report, the fresh-observer test and the study's exports:
the t-interval of a mean and the Wilson score interval of a proportion."""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["mean_t_interval", "wilson_interval"]


def mean_t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean, sample standard deviation and half-width ``t((1 + level) / 2, n − 1) · sd / √n`` of
    at least two values (the interval is mean ± half-width)."""
    n = len(values)
    if n < 2:
        raise ValueError(f"a t-interval needs at least two values, got {n}")
    from scipy import stats

    mean = math.fsum(values) / n
    # Two passes, as scipy's tstd, without its precision-loss warning on equal values (sd 0 there).
    sd = math.sqrt(math.fsum((float(v) - mean) ** 2 for v in values) / (n - 1))
    return mean, sd, float(stats.t.ppf((1 + level) / 2, n - 1)) * (sd / math.sqrt(n))


def wilson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of the proportion ``k / n`` (scipy's ``binomtest``), exactly 0 at
    ``k = 0`` and 1 at ``k = n``."""
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"a Wilson interval needs 0 <= k <= n and n >= 1, got k={k}, n={n}")
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="wilson")
    low = 0.0 if k == 0 else max(0.0, float(ci.low))
    high = 1.0 if k == n else min(1.0, float(ci.high))
    return low, high
