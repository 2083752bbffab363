"""Counts for the researcher's landing page: participants per condition and status, answers held.

Within subjects every participant with an order of blocks counts in every condition, and answers
count under the condition of their video."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import datetime, timedelta

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.storage.models import Answer, Participant, ParticipantStatus, Stimulus, Trial
from app.study.store import StudyContext

__all__ = ["ConditionCounts", "study_counts"]


@dataclass
class ConditionCounts:
    algorithm: str
    in_progress: int = 0   # consented, active within the assignment window
    abandoned: int = 0     # consented, inactive for longer than the window
    completed: int = 0
    withdrawn: int = 0
    answers: int = 0

    @property
    def filled(self) -> int:
        return self.completed + self.in_progress


@dataclass
class StudyCounts:
    study: StudyContext
    not_consented: int = 0
    conditions: list[ConditionCounts] = field(default_factory=list)


def study_counts(session: Session, study: StudyContext, now: datetime) -> StudyCounts:
    since = now - timedelta(minutes=study.definition.assignment.active_minutes)
    by_id = {cid: ConditionCounts(algorithm) for cid, algorithm in study.conditions}
    counts = StudyCounts(study=study, conditions=list(by_id.values()))
    active = Participant.last_seen_at >= since  # one expression, one bind (PostgreSQL's GROUP BY)
    if study.within:
        return _within_counts(session, study, counts, by_id, active)
    rows = session.execute(
        select(Participant.condition_id, Participant.status, active, func.count())
        .where(Participant.study_id == study.id)
        .group_by(Participant.condition_id, Participant.status, active))
    for condition_id, status, active, n in rows:
        _count(counts, by_id.get(condition_id), status, active, int(n))
    answers = session.execute(
        select(Participant.condition_id, func.count(Answer.id))
        .join(Answer, Answer.participant_id == Participant.id)
        .where(Participant.study_id == study.id).group_by(Participant.condition_id))
    _add_answers(by_id, answers)
    return counts


def _add_answers(by_id: dict[int, ConditionCounts], answers: Iterable[tuple[int, int]]) -> None:
    """Each condition's answers held, from (condition id, count) rows."""
    for condition_id, n in answers:
        if condition_id in by_id:
            by_id[condition_id].answers = int(n)


def _count(counts: StudyCounts, target: ConditionCounts | None, status: str, active: bool,
           n: int) -> None:
    if target is None:
        counts.not_consented += n
    elif status == ParticipantStatus.COMPLETED:
        target.completed += n
    elif status == ParticipantStatus.WITHDRAWN:
        target.withdrawn += n
    elif active:
        target.in_progress += n
    else:
        target.abandoned += n


def _within_counts(session: Session, study: StudyContext, counts: StudyCounts,
                   by_id: dict[int, ConditionCounts], active: object) -> StudyCounts:
    ordered = Participant.order_row.is_not(None)
    rows = session.execute(
        select(ordered, Participant.status, active, func.count())
        .where(Participant.study_id == study.id)
        .group_by(ordered, Participant.status, active))
    for has_order, status, is_active, n in rows:
        for target in (by_id.values() if has_order else [None]):
            _count(counts, target, status, is_active, int(n))
    answers = session.execute(
        select(Stimulus.condition_id, func.count(Answer.id))
        .join(Trial, Trial.stimulus_id == Stimulus.id).join(Answer, Answer.trial_id == Trial.id)
        .where(Stimulus.study_id == study.id).group_by(Stimulus.condition_id))
    _add_answers(by_id, answers)
    return counts
