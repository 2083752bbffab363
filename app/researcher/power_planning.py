"""Power planning for the researcher's monitor: participants per condition to detect a difference.

The plan is the number of participants per condition needed to detect an accuracy difference
between two conditions at 80 % power and alpha = 0.05.

The unit is the participant. The design is between-subjects and each participant answers many
videos, so a person's answers are not independent of each other: a two-proportion test on pooled
answers would count every answer as a unit and promise far too much power. Each completed
participant gives one number instead, their accuracy (correct / scored answers), and the plan is
for a two-sided two-sample t-test on those numbers (statsmodels' ``TTestIndPower``) with the
standardised effect size d = difference / pooled SD of the per-participant accuracies (Cohen's d,
SD with ddof = 1). Assumptions, also stated on the page and in the README:

- participants are independent, the two groups equally large, their accuracies about equally
  spread (pooled SD) and near enough normal for a t-test at the planned size;
- future participants answer as many scored videos as now (the SD holds the per-video noise of
  that many videos);
- the SD (and, for the observed difference, the difference itself) is an estimate from the data so
  far; from a small pilot it is noisy, and "the observed difference" is optimistic more often than
  not. The study's own test (``condition-tests.csv``) is Mann-Whitney U, whose efficiency relative
  to the t-test is 0.955 for normal data: plan about 5 % more participants for it.

Exclusions. In a study with an exclusion rule (catch trials, ``exclude_if_catch_failed``) the
plan is made from the participants the rule keeps (``participants.csv`` excluded = 0), as the
analysis will be; the plan from all completed participants is given beside it
(``PowerView.plan_all``, the page's second table, ``plan_all_participants`` in the JSON).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from app.researcher.results import StudyExport
from app.storage.models import ParticipantStatus

__all__ = ["ALPHA", "POWER", "NotEnoughData", "PowerInputError", "PowerPlan", "PowerRequest",
           "PowerView", "Target", "accuracies_by_condition", "monitor_power", "parse_request", "plan", "power_of",
           "integrated_power",
           "plan_for_export"]

ALPHA = 0.05
POWER = 0.80
MIN_PER_GROUP = 2           # a two-sample t-test has no degrees of freedom below this
MAX_PER_GROUP = 10_000_000  # beyond this a "plan" says only: not detectable in practice
METHOD = ("two-sided two-sample t-test on per-participant accuracy (statsmodels TTestIndPower), "
          "effect size d = difference / pooled SD of the completed participants' accuracies")


class PowerInputError(ValueError):
    """The researcher's choice of conditions or difference is not valid; says why and what to do."""


class NotEnoughData(ValueError):
    """The data so far cannot give a plan yet (too few participants, no spread); says why."""


class Msg:
    UNKNOWN = ("{which} condition {name!r} is not a condition of this study; choose one of: "
               "{choices}.")
    SAME = "Choose two different conditions to compare (both are {name!r})."
    FEW_CONDITIONS = "This study has one condition only; power planning compares two."
    WITHIN = ("This study is within subjects: every participant sees every condition, so the "
              "plan for independent groups (a two-sample t-test) does not apply; the conditions "
              "are compared by the GEE model of repeated-measures.csv.")
    NOT_NUMBER = ("The difference {value!r} is not a number; type the accuracy difference in "
                  "percentage points, e.g. 10 for 10 %.")
    OUT_OF_RANGE = ("The difference must be more than 0 and less than 100 percentage points "
                    "(got {value!r}); type e.g. 10 for 10 %.")
    FEW_PARTICIPANTS = ("Not enough data yet: {name} has {n} completed participant(s) with scored "
                        "answers; the spread of accuracy needs at least 2 in each condition.")
    NO_SPREAD = ("Every completed participant of {a} and {b} has the same accuracy, so their spread "
                 "(pooled SD) is 0 and no effect size can be formed; wait for more participants.")
    ZERO_DIFFERENCE = ("The observed accuracies are equal, so there is no observed difference to "
                       "detect; type a difference instead.")
    TOO_SMALL = "more than {max:,} per condition: too small a difference to detect in practice"


@dataclass(frozen=True)
class PowerRequest:
    a: str
    b: str
    difference: float | None   # proportion 0-1 (the form takes percentage points)


@dataclass(frozen=True)
class Target:
    """One difference to detect and what it needs."""

    difference: float          # proportion 0-1, absolute
    effect_size: float         # Cohen's d
    n_per_condition: int | None  # None: more than MAX_PER_GROUP
    power_now: float | None    # power of the current sample sizes for this difference
    note: str = ""


@dataclass(frozen=True)
class PowerPlan:
    a: str
    b: str
    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    sd_a: float
    sd_b: float
    pooled_sd: float
    observed: Target | None    # None when the observed difference is 0
    typed: Target | None
    alpha: float = ALPHA
    power: float = POWER
    method: str = METHOD
    note: str = ""             # why the observed difference has no target


def parse_request(conditions: Sequence[str], a: str | None, b: str | None,
                  difference: str | None) -> PowerRequest:
    """Check the form's fields. By default the first condition against the first other one; an
    empty difference asks for the observed difference only."""
    if len(conditions) < 2:
        raise PowerInputError(Msg.FEW_CONDITIONS)
    choices = ", ".join(conditions)
    a = (a or "").strip() or conditions[0]
    b = (b or "").strip() or next(c for c in conditions if c != a)
    for which, name in (("The first", a), ("The second", b)):
        if name not in conditions:
            raise PowerInputError(Msg.UNKNOWN.format(which=which, name=name[:64], choices=choices))
    if a == b:
        raise PowerInputError(Msg.SAME.format(name=a))
    text = (difference or "").strip().rstrip("%").strip()
    if not text:
        return PowerRequest(a, b, None)
    try:
        points = float(text)
    except ValueError:
        raise PowerInputError(Msg.NOT_NUMBER.format(value=(difference or "")[:32])) from None
    if not math.isfinite(points) or not 0 < points < 100:
        raise PowerInputError(Msg.OUT_OF_RANGE.format(value=(difference or "")[:32]))
    return PowerRequest(a, b, points / 100.0)


def accuracies_by_condition(export: StudyExport, exclusions: bool = False) -> dict[str, list[float]]:
    """Per condition, the accuracy of each completed participant with scored answers (with
    ``exclusions``: of those the study's exclusion rule keeps)."""
    found: dict[str, list[float]] = {name: [] for _, name in export.study.conditions}
    for row in export.participants.dicts():
        if exclusions and row["excluded"]:
            continue
        if (row["stored_status"] == ParticipantStatus.COMPLETED and row["scored_answers"]
                and row["condition"] in found):
            found[row["condition"]].append(float(row["accuracy"]))
    return found


def _sd(values: Sequence[float]) -> float:
    mean = math.fsum(values) / len(values)
    return math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (len(values) - 1))


def power_of(d: float, n_a: int, n_b: int) -> float:
    """Power of the two-sided two-sample t-test (alpha = ALPHA) for effect size ``d`` with
    ``n_a`` and ``n_b`` participants: statsmodels' ``TTestIndPower().power``.

    Far above the root (a noncentrality of about 8 and more) scipy's noncentral t returns nan
    where the power is all but 1; then the same probability is integrated directly
    (``integrated_power``).
    """
    from statsmodels.stats.power import TTestIndPower

    value = float(TTestIndPower().power(effect_size=d, nobs1=n_a, alpha=ALPHA, ratio=n_b / n_a))
    return value if math.isfinite(value) else integrated_power(d, n_a, n_b)


def integrated_power(d: float, n_a: int, n_b: int) -> float:
    """The same power by numerical integration over the chi-square of the pooled variance:
    E over V ~ chi2(df) of Phi(nc - c sqrt(V / df)) + Phi(-nc - c sqrt(V / df))."""
    from scipy import integrate, stats

    df = n_a + n_b - 2
    nc = d * math.sqrt(n_a * n_b / (n_a + n_b))
    c = float(stats.t.ppf(1 - ALPHA / 2, df))

    def rejects(u: float) -> float:  # over the quantiles u of V, so quad sees the whole mass
        shift = c * math.sqrt(float(stats.chi2.ppf(u, df)) / df)
        return float(stats.norm.cdf(nc - shift) + stats.norm.cdf(-nc - shift))

    return min(1.0, float(integrate.quad(rejects, 0.0, 1.0, limit=200)[0]))


def _n_needed(d: float) -> int | None:
    """Smallest whole number of participants per condition whose power reaches POWER."""

    def power(n: int) -> float:
        return power_of(d, n, n)

    # Power rises with n: double n until it reaches POWER, then bisect on whole numbers.
    # (statsmodels' solve_power finds the same root as a real number, but returns nan for some
    # effect sizes.)
    if power(MIN_PER_GROUP) >= POWER:
        return MIN_PER_GROUP
    low, high = MIN_PER_GROUP, 2 * MIN_PER_GROUP   # power(low) < POWER
    while not power(high) >= POWER:
        if high >= MAX_PER_GROUP:
            return None
        low, high = high, min(2 * high, MAX_PER_GROUP)
    while high - low > 1:
        middle = (low + high) // 2
        if power(middle) >= POWER:
            high = middle
        else:
            low = middle
    return high


def _target(difference: float, pooled_sd: float, n_a: int, n_b: int) -> Target:
    d = difference / pooled_sd
    n = _n_needed(d)
    now = power_of(d, n_a, n_b)
    note = "" if n is not None else Msg.TOO_SMALL.format(max=MAX_PER_GROUP)
    return Target(difference=difference, effect_size=d, n_per_condition=n, power_now=now, note=note)


def plan(a: str, values_a: Sequence[float], b: str, values_b: Sequence[float],
         difference: float | None = None) -> PowerPlan:
    """The plan for conditions ``a`` and ``b`` from their per-participant accuracies (0-1)."""
    for name, values in ((a, values_a), (b, values_b)):
        if len(values) < MIN_PER_GROUP:
            raise NotEnoughData(Msg.FEW_PARTICIPANTS.format(name=name, n=len(values)))
    n_a, n_b = len(values_a), len(values_b)
    mean_a, mean_b = math.fsum(values_a) / n_a, math.fsum(values_b) / n_b
    sd_a, sd_b = _sd(values_a), _sd(values_b)
    pooled = math.sqrt(((n_a - 1) * sd_a ** 2 + (n_b - 1) * sd_b ** 2) / (n_a + n_b - 2))
    if pooled <= 0:
        raise NotEnoughData(Msg.NO_SPREAD.format(a=a, b=b))
    observed_diff = abs(mean_a - mean_b)
    observed = _target(observed_diff, pooled, n_a, n_b) if observed_diff > 1e-12 else None
    typed = _target(difference, pooled, n_a, n_b) if difference is not None else None
    return PowerPlan(a=a, b=b, n_a=n_a, n_b=n_b, mean_a=mean_a, mean_b=mean_b, sd_a=sd_a,
                     sd_b=sd_b, pooled_sd=pooled, observed=observed, typed=typed,
                     note="" if observed is not None else Msg.ZERO_DIFFERENCE)


def applies_exclusions(export: StudyExport) -> bool:
    """Whether the study has an exclusion rule the plan follows."""
    return export.study.definition.catch_rule > 0


def plan_for_export(export: StudyExport, request: PowerRequest,
                    exclusions: bool | None = None) -> PowerPlan:
    """The plan from the completed participants, without those the exclusion rule excludes
    (``exclusions``: default, whenever the study has a rule)."""
    if exclusions is None:
        exclusions = applies_exclusions(export)
    # The monitor's snapshot carries the accuracies (its worker computed them from the export).
    given = getattr(export, "participant_accuracies", None)
    values = given(exclusions) if given is not None else accuracies_by_condition(export, exclusions)
    return plan(request.a, values[request.a], request.b, values[request.b], request.difference)


@dataclass(frozen=True)
class PowerView:
    """What the monitor shows: the plan, or the message that says why there is none."""

    conditions: tuple[str, ...]
    request: PowerRequest | None
    plan: PowerPlan | None
    message: str = ""
    bad_input: bool = False    # the message is about the researcher's input (HTTP 422)
    form: tuple[str, str, str] = ("", "", "")  # what the form shows again: a, b, difference
    # "catch": ``plan`` leaves out the participants the exclusion rule excludes, and ``plan_all``
    # is the plan from every completed participant; "none": the study has no exclusion rule.
    exclusions: str = "none"
    plan_all: PowerPlan | None = None

    def as_json(self) -> dict:
        return {
            "conditions": list(self.conditions),
            "a": self.request.a if self.request else None,
            "b": self.request.b if self.request else None,
            "alpha": ALPHA, "power": POWER, "method": METHOD, "unit": "participant",
            "exclusions": self.exclusions,
            "plan": _plan_json(self.plan),
            "plan_all_participants": _plan_json(self.plan_all) if self.exclusions != "none" else None,
            "message": self.message,
        }


def _plan_json(plan: PowerPlan | None) -> dict | None:
    if plan is None:
        return None
    return {"n_a": plan.n_a, "n_b": plan.n_b, "mean_accuracy_a": plan.mean_a,
            "mean_accuracy_b": plan.mean_b, "sd_a": plan.sd_a, "sd_b": plan.sd_b,
            "pooled_sd": plan.pooled_sd, "note": plan.note,
            "observed": _target_json(plan.observed), "typed": _target_json(plan.typed)}


def _target_json(target: Target | None) -> dict | None:
    if target is None:
        return None
    return {"difference": target.difference, "effect_size": target.effect_size,
            "n_per_condition": target.n_per_condition, "power_now": target.power_now,
            "note": target.note}


def monitor_power(export: StudyExport, a: str | None, b: str | None,
                  difference: str | None) -> PowerView:
    """The monitor's power section for the form's raw fields (never raises on their content)."""
    conditions = tuple(name for _, name in export.study.conditions)
    if export.study.within:
        return PowerView(conditions, None, None, Msg.WITHIN)
    try:
        request = parse_request(conditions, a, b, difference)
    except PowerInputError as exc:
        return PowerView(conditions, None, None, str(exc), bad_input=True,
                         form=(a or "", b or "", difference or ""))
    form = (request.a, request.b, (difference or "").strip())
    exclusions = "catch" if applies_exclusions(export) else "none"
    plan_all = None
    if exclusions != "none":
        try:
            plan_all = plan_for_export(export, request, exclusions=False)
        except NotEnoughData:
            plan_all = None
    try:
        return PowerView(conditions, request, plan_for_export(export, request), form=form,
                         exclusions=exclusions, plan_all=plan_all)
    except NotEnoughData as exc:
        return PowerView(conditions, request, None, str(exc), form=form, exclusions=exclusions,
                         plan_all=plan_all)
