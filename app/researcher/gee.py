"""The repeated-measures model of a within-subjects study: GEE logistic regression.

Within subjects every participant answers in every condition, so a participant's answers are
neither independent of each other nor of the other conditions' answers: the between-subjects
tests (``app.researcher.stats``) do not apply. ``gee_contrasts`` fits, on the completed participants'
scored answers, a logistic model of correctness on condition (treatment coding, the study's first
condition as the reference) by generalised estimating equations with participants as clusters
and an exchangeable working correlation (statsmodels ``GEE``, ``Binomial`` family, robust
"sandwich" standard errors), and reports every pair of conditions as one row: the log odds ratio,
the odds ratio with its 95 % Wald interval and the two-sided p-value (statsmodels' ``t_test`` of
the contrast; for a pair with the reference these are the fit's own coefficient, interval and p).
The per-condition Wilson intervals of ``summary.csv`` stay beside it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["GEE_MODEL", "GeeContrast", "gee_contrasts"]

GEE_MODEL = ("GEE logistic: correct ~ condition, participants as clusters, exchangeable working "
             "correlation, robust standard errors (statsmodels)")



@dataclass(frozen=True)
class GeeContrast:
    comparison: str
    condition: str
    reference: str
    estimate: float | None
    std_error: float | None
    odds_ratio: float | None
    or_low: float | None
    or_high: float | None
    p_value: float | None
    n_answers: int
    n_participants: int
    working_correlation: float | None
    note: str = ""
    exclusions: str = "none"  # "catch": fitted without the participants the catch rule excludes

    def row(self) -> list[object]:
        return ["completed", self.exclusions, GEE_MODEL, self.comparison, self.condition, self.reference,
                self.estimate, self.std_error, self.odds_ratio, self.or_low, self.or_high,
                self.p_value, self.n_answers, self.n_participants, self.working_correlation,
                self.note]


def _pairs(names: Sequence[str]) -> list[tuple[str, str]]:
    """(condition, reference) for every pair, in the study's order of conditions."""
    return [(b, a) for i, a in enumerate(names) for b in names[i + 1:]]


def _empty(names: Sequence[str], n: int, clusters: int, note: str) -> list[GeeContrast]:
    return [GeeContrast(f"{b} vs {a}", b, a, None, None, None, None, None, None, n, clusters,
                        None, note) for b, a in _pairs(names)]


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _exp(x: float) -> float | None:
    try:
        return _finite(math.exp(x))
    except OverflowError:
        return None


def gee_contrasts(rows: Sequence[tuple[str, str, bool]],
                  conditions: Sequence[str]) -> list[GeeContrast]:
    """Fit the GEE on ``(participant, condition, correct)`` rows; one contrast per pair of
    ``conditions`` (the first is the model's reference). Conditions without answers are left
    out of the model; a model that cannot be fitted gives rows with a note."""
    import numpy as np
    import statsmodels.api as sm

    used = [name for name in conditions if any(r[1] == name for r in rows)]
    clusters = len({r[0] for r in rows})
    if len(used) < 2:
        return _empty(conditions, len(rows), clusters,
                      "needs completed participants' answers in at least two conditions")
    if clusters < 2:
        return _empty(used, len(rows), clusters, "needs at least two completed participants")
    endog = np.array([1.0 if r[2] else 0.0 for r in rows])
    if endog.min() == endog.max():
        return _empty(used, len(rows), clusters,
                      "not computable: every answer is correct (or every answer wrong)")
    column = {name: i for i, name in enumerate(used[1:], start=1)}
    exog = np.zeros((len(rows), len(used)))
    exog[:, 0] = 1.0
    for i, r in enumerate(rows):
        if r[1] in column:
            exog[i, column[r[1]]] = 1.0
    groups = np.array([r[0] for r in rows])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            fit = sm.GEE(endog, exog, groups=groups, family=sm.families.Binomial(),
                         cov_struct=sm.cov_struct.Exchangeable()).fit()
        except (ValueError, np.linalg.LinAlgError) as exc:
            return _empty(used, len(rows), clusters, f"not computable: {exc}")
        tests = []
        for b, a in _pairs(used):
            contrast = np.zeros(len(used))
            if b in column:
                contrast[column[b]] += 1.0
            if a in column:
                contrast[column[a]] -= 1.0
            tests.append((b, a, fit.t_test(contrast[None, :])))
    # A warning of the fit (no convergence, a singular covariance) goes with every row.
    note = "; ".join(sorted({str(w.message).splitlines()[0] for w in caught}))
    dependence = _finite(float(fit.cov_struct.dep_params))
    out = []
    for b, a, test in tests:
        estimate = float(np.squeeze(test.effect))
        low, high = (float(v) for v in np.squeeze(test.conf_int(alpha=0.05)))
        out.append(GeeContrast(
            f"{b} vs {a}", b, a, _finite(estimate), _finite(float(np.squeeze(test.sd))),
            _exp(estimate), _exp(low), _exp(high), _finite(float(np.squeeze(test.pvalue))),
            len(rows), clusters, dependence, note))
    return out
