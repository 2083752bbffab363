"""Counts for the researcher's landing page: participants per condition and status, answers held."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timedelta

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.models import Answer, Participant, ParticipantStatus
from app.services.studies import StudyContext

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
    rows = session.execute(
        select(Participant.condition_id, Participant.status, active, func.count())
        .where(Participant.study_id == study.id)
        .group_by(Participant.condition_id, Participant.status, active))
    for condition_id, status, active, n in rows:
        target = by_id.get(condition_id)
        if target is None:
            counts.not_consented += int(n)
        elif status == ParticipantStatus.COMPLETED:
            target.completed += int(n)
        elif status == ParticipantStatus.WITHDRAWN:
            target.withdrawn += int(n)
        elif active:
            target.in_progress += int(n)
        else:
            target.abandoned += int(n)
    answers = session.execute(
        select(Participant.condition_id, func.count(Answer.id))
        .join(Answer, Answer.participant_id == Participant.id)
        .where(Participant.study_id == study.id).group_by(Participant.condition_id))
    for condition_id, n in answers:
        if condition_id in by_id:
            by_id[condition_id].answers = int(n)
    return counts
