"""Intervals and tests for the study's exports and monitor (95 % throughout).

- ``wilson(k, n)``: Wilson score interval of a proportion (accuracy). Unlike the normal
  approximation it stays inside [0, 1] and behaves at 0 % and 100 %, which small live samples hit.
- ``t_interval(values)``: mean ± t(0.975, n − 1) · sd / √n (mean score, mean confidence).
- ``compare_conditions(groups)``: Kruskal–Wallis across conditions, then two-sided Mann–Whitney U
  between every pair with Holm's correction. The unit is the participant (between-subjects design:
  a person's answers are not independent of each other), and per-participant accuracy, mean score
  and mean confidence are bounded, often skewed and tied, so a rank test is used rather than ANOVA.
- ``chi_square(table)``: chi-square test of independence of condition and correctness over all
  answers, reported as a secondary test (it treats every answer as independent).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Estimate", "TestResult", "chi_square", "compare_conditions", "holm", "t_interval",
           "wilson"]

LEVEL = 0.95


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its 95 % interval (``None`` where there is too little data)."""

    value: float | None
    low: float | None
    high: float | None
    n: int
    sd: float | None = None


@dataclass(frozen=True)
class TestResult:
    test: str
    comparison: str
    statistic: float | None
    df: float | None
    p_value: float | None
    n_units: int
    note: str = ""
    p_holm: float | None = None


def wilson(k: int, n: int) -> Estimate:
    """Proportion ``k / n`` with its Wilson score interval (scipy's ``binomtest``)."""
    if n <= 0:
        return Estimate(None, None, None, 0)
    if not 0 <= k <= n:
        raise ValueError(f"wilson: need 0 <= k <= n, got k={k}, n={n}")
    from training.intervals import wilson_interval

    low, high = wilson_interval(k, n, LEVEL)
    return Estimate(k / n, low, high, n)


def t_interval(values: Sequence[float]) -> Estimate:
    """Mean with its t interval (``training.intervals.mean_t_interval``); the bounds need at least
    two values."""
    n = len(values)
    if n == 0:
        return Estimate(None, None, None, 0)
    if n == 1:
        return Estimate(math.fsum(values), None, None, 1)
    from training.intervals import mean_t_interval

    mean, sd, half = mean_t_interval(values, LEVEL)
    return Estimate(mean, mean - half, mean + half, n, sd)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values, in the input order (equal to statsmodels'
    ``multipletests(method="holm")``, which runs a full garbage collection on every call)."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(p_values[i])))
        adjusted[i] = running
    return adjusted


def compare_conditions(groups: dict[str, Sequence[float]]) -> list[TestResult]:
    """Kruskal–Wallis over the groups with data, then pairwise Mann–Whitney U (Holm)."""
    from scipy.stats import kruskal, mannwhitneyu

    used = {name: list(v) for name, v in groups.items() if len(v) > 0}
    n_units = sum(len(v) for v in used.values())
    names = list(used)
    left_out = [name for name in groups if name not in used]
    note = f"left out (no participants): {', '.join(left_out)}" if left_out else ""
    if len(used) < 2:
        return [TestResult("kruskal-wallis", "all conditions", None, None, None, n_units,
                           "needs participants in at least two conditions")]
    results = []
    try:
        h, p = kruskal(*used.values())
        h, p = float(h), float(p)
        results.append(TestResult("kruskal-wallis", " vs ".join(names), h, len(used) - 1,
                                  None if math.isnan(p) else p, n_units, note))
    except ValueError as exc:  # every value identical
        results.append(TestResult("kruskal-wallis", " vs ".join(names), None, len(used) - 1, None,
                                  n_units, f"not computable: {exc}"))
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    raw: list[TestResult] = []
    for a, b in pairs:
        try:
            u, p = mannwhitneyu(used[a], used[b], alternative="two-sided")
            raw.append(TestResult("mann-whitney-u", f"{a} vs {b}", float(u), None,
                                  None if math.isnan(float(p)) else float(p),
                                  len(used[a]) + len(used[b])))
        except ValueError as exc:
            raw.append(TestResult("mann-whitney-u", f"{a} vs {b}", None, None, None,
                                  len(used[a]) + len(used[b]), f"not computable: {exc}"))
    valid = [r for r in raw if r.p_value is not None]
    adjusted = dict(zip((id(r) for r in valid), holm([r.p_value for r in valid]), strict=True))
    for r in raw:
        results.append(TestResult(r.test, r.comparison, r.statistic, r.df, r.p_value, r.n_units,
                                  r.note, adjusted.get(id(r))))
    return results


def chi_square(counts: dict[str, tuple[int, int]]) -> TestResult:
    """Condition × (correct, wrong) over all answers; conditions without answers are left out."""
    from scipy.stats import chi2_contingency

    used = {name: c for name, c in counts.items() if sum(c) > 0}
    n = sum(sum(c) for c in used.values())
    comparison = " vs ".join(used) or "all conditions"
    if len(used) < 2:
        return TestResult("chi-square", comparison, None, None, None, n,
                          "needs answers in at least two conditions")
    table = [list(c) for c in used.values()]
    if any(sum(col) == 0 for col in zip(*table, strict=True)):
        return TestResult("chi-square", comparison, None, len(used) - 1, None, n,
                          "not computable: every answer is correct (or every answer wrong)")
    stat, p, dof, _ = chi2_contingency(table, correction=False)
    return TestResult("chi-square", comparison, float(stat), float(dof), float(p), n)
