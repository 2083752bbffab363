"""A study's results per condition, as the exports hold them, and ``StudyExport``, the whole export.

The results are the summaries (``summary.csv``), the tests between conditions
(``condition-tests.csv``), the repeated-measures model (``repeated-measures.csv``) and the catch
trials' results (``catch.csv``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import datetime
from typing import Any

from app.researcher.columns import (
    CATCH_COLUMNS,
    GEE_COLUMNS,
    SUMMARY_COLUMNS,
    TEST_COLUMNS,
    factor_values,
)
from app.researcher.gee import GeeContrast, gee_contrasts
from app.researcher.records import condition_of, in_sample, is_catch, is_scored
from app.researcher.stats import (
    Estimate,
    TestResult,
    chi_square,
    compare_conditions,
    t_interval,
    wilson,
)
from app.researcher.tables import Table
from app.storage.models import Participant, ParticipantStatus
from app.study.store import StudyContext

__all__ = ["ConditionSummary", "PerPerson", "StudyExport", "catch_table", "condition_summaries",
           "condition_tests", "repeated_measures", "summary_table"]

SAMPLES = ("completed", "all")
# The per-participant measures the tests compare (besides the pooled answers' "correct"), each
# with the answer column it is the participant's mean of.
MEASURES = (("accuracy", "correct"), ("mean_score", "score"), ("mean_confidence", "confidence"))
WITHIN_NOTE = ("not computed: a within-subjects study's conditions share their participants, so "
               "the between-subjects tests do not apply; see repeated-measures.csv (GEE)")
# Answer rows by participant pk; groups of participants by condition name.
PerPerson = dict[int, list[Any]]
Groups = dict[str, list[Participant]]


@dataclass(frozen=True)
class ConditionSummary:
    sample: str
    condition: str
    participants: int
    completed: int
    answers: int
    correct: int
    accuracy: Estimate
    score: Estimate
    confidence: Estimate
    total_score: Estimate
    exclusions: str = "none"   # "none": everyone; "catch": the study's catch-trial rule applied


@dataclass
class StudyExport:
    study: StudyContext
    created_at: datetime
    trials: Table
    participants: Table
    summary: Table
    tests: Table
    summaries: list[ConditionSummary]
    test_results: dict[str, list[TestResult]]
    # Within subjects: the GEE table and its rows (None between subjects).
    repeated: Table | None = None
    contrasts: list[GeeContrast] | None = None
    # Studies with catch trials: their results per condition (``catch.csv``).
    catch: Table | None = None

    def tables(self) -> list[Table]:
        tables = [self.trials, self.participants, self.summary, self.tests]
        tables += [self.repeated] if self.repeated is not None else []
        return tables + [self.catch] if self.catch is not None else tables

    def summary_for(self, sample: str, exclusions: str = "none") -> list[ConditionSummary]:
        return [s for s in self.summaries if s.sample == sample and s.exclusions == exclusions]

    @property
    def has_exclusions(self) -> bool:
        return any(s.exclusions != "none" for s in self.summaries)


def _answered(members: Sequence[Participant], per_person: PerPerson, keep: Callable[[Any], bool]
              ) -> tuple[list[Participant], dict[int, list[Any]]]:
    """The members with at least one answer that ``keep`` keeps, and every member's kept answers."""
    kept = {p.id: [a for a in per_person.get(p.id, []) if keep(a)] for p in members}
    return [p for p in members if kept[p.id]], kept


# ---------------------------------------------------------------------------------- summaries

def _summarise(sample: str, algorithm: str, members: list[Participant], per_person: PerPerson,
               exclusions: str) -> ConditionSummary:
    """``per_person``: each member's answers in this condition."""
    with_answers, scored_by = _answered(members, per_person, is_scored)
    answers = [a for p in with_answers for a in scored_by[p.id]]
    correct = sum(a.correct for a in answers)
    return ConditionSummary(
        sample=sample, condition=algorithm, participants=len(with_answers),
        completed=sum(p.status == ParticipantStatus.COMPLETED for p in with_answers),
        answers=len(answers), correct=correct, accuracy=wilson(correct, len(answers)),
        score=t_interval([float(a.score) for a in answers]),
        confidence=t_interval([float(a.confidence) for a in answers]),
        total_score=t_interval([float(sum(a.score for a in scored_by[p.id])) for p in with_answers]),
        exclusions=exclusions)


def condition_summaries(study: StudyContext, variants: dict[str, Groups],
                        answers_in: dict[str, PerPerson]) -> list[ConditionSummary]:
    """Every condition's summary in each sample, for each set of exclusions (``variants``: the
    participants of each condition they leave; ``answers_in``: per condition, its answers)."""
    return [_summarise(sample, algorithm, in_sample(groups.get(algorithm, []), sample),
                       answers_in[algorithm], exclusions)
            for exclusions, groups in variants.items() for sample in SAMPLES
            for _, algorithm in study.conditions]


def summary_table(study: StudyContext, summaries: Sequence[ConditionSummary]) -> Table:
    """``summary.csv``: a row per summary."""
    rows = [[s.sample, s.exclusions, s.condition, *factor_values(study, s.condition), s.participants,
             s.completed, s.answers, s.correct, s.accuracy.value, s.accuracy.low, s.accuracy.high,
             s.score.value, s.score.sd, s.score.low, s.score.high,
             s.confidence.value, s.confidence.sd, s.confidence.low, s.confidence.high,
             s.total_score.value, s.total_score.low, s.total_score.high] for s in summaries]
    return Table("summary.csv", list(SUMMARY_COLUMNS), rows)


# ---------------------------------------------------------------------------------- tests

def _between_tests(study: StudyContext, by_condition: Groups, per_person: PerPerson
                   ) -> dict[str, list[TestResult]]:
    values: dict[str, dict[str, list[float]]] = {m: {} for m, _ in MEASURES}
    pooled: dict[str, tuple[int, int]] = {}
    for _, algorithm in study.conditions:
        done = in_sample(by_condition.get(algorithm, []), "completed")
        with_answers, scored_by = _answered(done, per_person, is_scored)
        scored = [scored_by[p.id] for p in with_answers]
        for measure, column in MEASURES:
            values[measure][algorithm] = [sum(getattr(a, column) for a in s) / len(s) for s in scored]
        k = sum(a.correct for s in scored for a in s)
        pooled[algorithm] = (k, sum(len(s) for s in scored) - k)
    results = {measure: compare_conditions(values[measure]) for measure, _ in MEASURES}
    results["correct"] = [chi_square(pooled)]
    return results


def _within_tests() -> dict[str, list[TestResult]]:
    tests = [*((m, "kruskal-wallis") for m, _ in MEASURES), ("correct", "chi-square")]
    return {measure: [TestResult(test, "all conditions", None, None, None, 0, WITHIN_NOTE)]
            for measure, test in tests}


def _test_rows(results: dict[str, list[TestResult]], exclusions: str) -> list[list[Any]]:
    return [["completed", exclusions, measure, r.test, r.comparison, r.statistic, r.df, r.p_value,
             r.p_holm, r.n_units, "answer" if r.test == "chi-square" else "participant", r.note]
            for measure, found in results.items() for r in found]


def condition_tests(study: StudyContext, variants: dict[str, Groups], per_person: PerPerson
                    ) -> tuple[Table, dict[str, list[TestResult]]]:
    """``condition-tests.csv`` and the tests without exclusions. Between subjects, the tests for
    each set of exclusions; within subjects, rows that say they do not apply."""
    if study.within:
        results = _within_tests()
        return Table("condition-tests.csv", list(TEST_COLUMNS), _test_rows(results, "none")), results
    found = {exclusions: _between_tests(study, groups, per_person)
             for exclusions, groups in variants.items()}
    rows = [row for exclusions, results in found.items() for row in _test_rows(results, exclusions)]
    return Table("condition-tests.csv", list(TEST_COLUMNS), rows), found["none"]


# -------------------------------------------------------------------------- repeated measures

def _gee(study: StudyContext, people: Sequence[Participant], per_person: PerPerson,
         pid: Callable[[str], str], exclusions: str) -> list[GeeContrast]:
    """The GEE contrasts on the completed participants' scored answers (``people``: those the
    exclusions leave)."""
    rows = [(pid(p.public_id), a.algorithm, bool(a.correct))
            for p in in_sample(people, "completed") for a in per_person.get(p.id, []) if is_scored(a)]
    return [replace(c, exclusions=exclusions)
            for c in gee_contrasts(rows, [name for _, name in study.conditions])]


def repeated_measures(study: StudyContext, people: Sequence[Participant], per_person: PerPerson,
                      pid: Callable[[str], str], excluded: set[int] | None
                      ) -> tuple[Table, list[GeeContrast]]:
    """``repeated-measures.csv`` of a within-subjects study and its contrasts: the model of every
    participant, and (``excluded``: a study with catch trials) the model without those."""
    contrasts = _gee(study, people, per_person, pid, "none")
    if excluded is not None:
        contrasts += _gee(study, [p for p in people if p.id not in excluded], per_person, pid,
                          "catch")
    return Table("repeated-measures.csv", list(GEE_COLUMNS), [c.row() for c in contrasts]), contrasts


# ---------------------------------------------------------------------------------- catch trials

def _catch_in(study: StudyContext, name: str) -> Callable[[Any], bool]:
    """Whether an answer is a catch answer of the condition ``name`` (or of any, for ``all``):
    within subjects a condition's catch answers are those shown in its block."""
    def keep(answer: Any) -> bool:
        return is_catch(answer) and (name == "all" or not study.within
                                     or condition_of(study, answer) == name)
    return keep


def catch_table(study: StudyContext, by_condition: Groups, per_person: PerPerson,
                excluded: set[int]) -> Table:
    """``catch.csv``: the catch answers per sample and condition, and of every condition together."""
    table = Table("catch.csv", list(CATCH_COLUMNS))
    rule = (f"exclude_if_catch_failed = {study.definition.catch_rule} of "
            f"{study.definition.catch_trials}" if study.definition.catch_rule else "no exclusion")
    groups = [(a, by_condition.get(a, [])) for _, a in study.conditions]
    # Every participant once (within subjects each is a member of every condition).
    everyone = list({p.id: p for _, members in groups for p in members}.values())
    groups.append(("all", everyone))
    for sample in SAMPLES:
        for name, members in groups:
            with_answers, caught = _answered(in_sample(members, sample), per_person,
                                             _catch_in(study, name))
            answers = [a for p in with_answers for a in caught[p.id]]
            correct = sum(a.correct for a in answers)
            ci = wilson(correct, len(answers))
            table.rows.append([sample, name, *factor_values(study, name), len(with_answers),
                               len(answers), correct, ci.value, ci.low, ci.high,
                               sum(p.id in excluded for p in with_answers), rule])
    return table
