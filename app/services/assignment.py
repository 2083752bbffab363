"""Balanced between-subjects assignment: the least filled condition first.

A condition's fill counts its completed participants and those in progress who were active in the
last ``active_minutes``. The choice is made inside the caller's write transaction with the study row
locked (``SELECT … FOR UPDATE`` on PostgreSQL; SQLite's ``BEGIN IMMEDIATE`` already holds the
database's write lock), so two participants arriving at once cannot both take the last place.
"""

from __future__ import annotations

import secrets
from datetime import datetime, timedelta

from sqlalchemy import and_, func, insert, or_, select
from sqlalchemy.orm import Session

from app.models import Participant, ParticipantStatus, Stimulus, Study, Trial
from app.security import new_token
from app.services.errors import Msg, StudyFull
from app.services.studies import StudyContext

__all__ = ["assign_condition", "condition_fill", "lock_study"]


def lock_study(session: Session, study_id: int) -> None:
    """Serialise assignment for one study until the transaction ends."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(select(Study.id).where(Study.id == study_id).with_for_update())


def condition_fill(session: Session, study: StudyContext, now: datetime) -> dict[int, int]:
    """Per condition id: completed participants + in-progress ones active since the window began."""
    since = now - timedelta(minutes=study.definition.assignment.active_minutes)
    rows = session.execute(
        select(Participant.condition_id, func.count())
        .where(Participant.study_id == study.id, Participant.condition_id.is_not(None),
               or_(Participant.status == ParticipantStatus.COMPLETED,
                   and_(Participant.status == ParticipantStatus.IN_PROGRESS,
                        Participant.last_seen_at >= since)))
        .group_by(Participant.condition_id)).all()
    fill = {cid: 0 for cid, _ in study.conditions}
    fill.update({cid: int(n) for cid, n in rows if cid in fill})
    return fill


def _ever_assigned(session: Session, study: StudyContext) -> dict[int, int]:
    rows = session.execute(
        select(Participant.condition_id, func.count())
        .where(Participant.study_id == study.id, Participant.condition_id.is_not(None))
        .group_by(Participant.condition_id)).all()
    return {cid: int(n) for cid, n in rows}


def has_room(session: Session, study: StudyContext, now: datetime) -> bool:
    cap = study.definition.assignment.participants_per_condition
    return cap is None or any(n < cap for n in condition_fill(session, study, now).values())


def assign_condition(session: Session, study: StudyContext, participant: Participant,
                     now: datetime) -> int:
    """Give ``participant`` a condition and its trial plan; returns the condition id.

    Idempotent: a participant who already has a condition keeps it. Raises ``StudyFull`` when
    every condition has reached ``participants_per_condition``.
    """
    if participant.condition_id is not None:
        return participant.condition_id
    lock_study(session, study.id)
    session.refresh(participant)  # what another request committed before we got the lock
    if participant.condition_id is not None:
        return participant.condition_id
    fill = condition_fill(session, study, now)
    cap = study.definition.assignment.participants_per_condition
    open_ids = [cid for cid, _ in study.conditions if cap is None or fill[cid] < cap]
    if not open_ids:
        raise StudyFull(Msg.STUDY_FULL)
    ever = _ever_assigned(session, study)
    order = {cid: i for i, (cid, _) in enumerate(study.conditions)}
    chosen = min(open_ids, key=lambda cid: (fill[cid], ever.get(cid, 0), order[cid]))
    participant.condition_id = chosen
    participant.assigned_at = now
    _plan_trials(session, study, participant, chosen)
    return chosen


def _plan_trials(session: Session, study: StudyContext, participant: Participant,
                 condition_id: int) -> None:
    stimuli = session.execute(select(Stimulus.id, Stimulus.role)
                              .where(Stimulus.condition_id == condition_id)
                              .order_by(Stimulus.role, Stimulus.index)).all()
    demos = [sid for sid, role in stimuli if role == "demo"]
    pool = [sid for sid, role in stimuli if role == "trial"]
    # Demos keep their order (the same practice for everyone); the scored videos are drawn from the
    # condition's pool (all of it without ``pool =``) and shuffled, per person.
    scored = secrets.SystemRandom().sample(pool, min(study.definition.trials, len(pool)))
    # One multi-row INSERT: a few dozen ORM objects per arrival were the slowest part of a burst.
    session.execute(insert(Trial), [
        {"token": new_token(), "participant_id": participant.id, "stimulus_id": sid,
         "position": position, "is_demo": position < len(demos), "issue_count": 0}
        for position, sid in enumerate(demos + scored)])
