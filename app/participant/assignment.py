"""Balanced assignment: the least filled condition first (between subjects), or the least filled
row of the counterbalancing square (within subjects: ``app.participant.blocks``), by the same rule.

A condition's (or row's) fill counts its completed participants and those in progress who were active in the
last ``active_minutes``. The choice is made inside the caller's write transaction with the study row
locked (``SELECT … FOR UPDATE`` on PostgreSQL; SQLite's ``BEGIN IMMEDIATE`` already holds the
database's write lock), so two participants arriving at once cannot both take the last place.

Catch trials join the scored videos at random places: between subjects shuffled in with them,
within subjects at random places across the blocks, each joining the block it lands in (in a
study with ``[factors]``, as that block's condition's catch video). The block orders stay those of
the square, so catch trials leave the counterbalancing as it is.
"""

from __future__ import annotations

import secrets
from collections import defaultdict
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import and_, func, insert, or_, select
from sqlalchemy.orm import Session

from app.errors import Msg, StudyFull
from app.participant.blocks import order_rows
from app.security import new_token
from app.storage.models import Answer, Participant, ParticipantStatus, Stimulus, Study, Trial
from app.study.store import StudyContext

__all__ = ["assign_condition", "condition_fill", "lock_study", "order_fill", "order_of"]


def lock_study(session: Session, study_id: int) -> None:
    """Serialise assignment for one study until the transaction ends."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(select(Study.id).where(Study.id == study_id).with_for_update())


def _active_counts(session: Session, study: StudyContext, column, now: datetime) -> list[tuple[Any, int]]:
    """(value of ``column``, participants) for completed participants and in-progress ones active
    since the assignment window began, grouped by ``column`` (a condition id or an order row)."""
    since = now - timedelta(minutes=study.definition.assignment.active_minutes)
    query = (select(column, func.count())
             .where(Participant.study_id == study.id, column.is_not(None),
                    or_(Participant.status == ParticipantStatus.COMPLETED,
                        and_(Participant.status == ParticipantStatus.IN_PROGRESS,
                             Participant.last_seen_at >= since))))
    rule = study.definition.catch_rule
    if study.definition.assignment.replace_excluded and rule:
        # Completed participants the catch-trial rule excludes (records.excluded_by_catch: at
        # least ``rule`` wrong catch answers) leave their place to someone else.
        excluded = (select(Answer.participant_id)
                    .join(Trial, Trial.id == Answer.trial_id)
                    .join(Stimulus, Stimulus.id == Trial.stimulus_id)
                    .where(Stimulus.study_id == study.id, Stimulus.role == "catch",
                           Answer.correct.is_(False))
                    .group_by(Answer.participant_id).having(func.count() >= rule))
        query = query.where(or_(Participant.status != ParticipantStatus.COMPLETED,
                                Participant.id.not_in(excluded)))
    return session.execute(query.group_by(column)).all()


def condition_fill(session: Session, study: StudyContext, now: datetime) -> dict[int, int]:
    """Per condition id: completed participants + in-progress ones active since the window began."""
    rows = _active_counts(session, study, Participant.condition_id, now)
    fill = {cid: 0 for cid, _ in study.conditions}
    fill.update({cid: int(n) for cid, n in rows if cid in fill})
    return fill


def order_fill(session: Session, study: StudyContext, now: datetime) -> dict[int, int]:
    """Within subjects, per order row: completed + in-progress participants active in the window."""
    rows = _active_counts(session, study, Participant.order_row, now)
    fill = {row: 0 for row in range(len(order_rows(len(study.conditions))))}
    fill.update({int(row): int(n) for row, n in rows if row in fill})
    return fill


def order_of(study: StudyContext, row: int) -> tuple[tuple[int, str], ...]:
    """The (condition id, algorithm) of each block of order row ``row``, first block first."""
    return tuple(study.conditions[i] for i in order_rows(len(study.conditions))[row])


def _ever_ordered(session: Session, study: StudyContext) -> dict[int, int]:
    rows = session.execute(
        select(Participant.order_row, func.count())
        .where(Participant.study_id == study.id, Participant.order_row.is_not(None))
        .group_by(Participant.order_row)).all()
    return {int(row): int(n) for row, n in rows}


def _ever_assigned(session: Session, study: StudyContext) -> dict[int, int]:
    rows = session.execute(
        select(Participant.condition_id, func.count())
        .where(Participant.study_id == study.id, Participant.condition_id.is_not(None))
        .group_by(Participant.condition_id)).all()
    return {cid: int(n) for cid, n in rows}


def has_room(session: Session, study: StudyContext, now: datetime) -> bool:
    cap = study.definition.assignment.participants_per_condition
    if cap is None:
        return True
    if study.within:  # every participant is in every condition
        return sum(order_fill(session, study, now).values()) < cap
    return any(n < cap for n in condition_fill(session, study, now).values())


def is_assigned(participant: Participant) -> bool:
    """Whether the participant has a condition (between) or an order of blocks (within)."""
    return participant.condition_id is not None or participant.order_row is not None


def assign_condition(session: Session, study: StudyContext, participant: Participant,
                     now: datetime) -> int:
    """Give ``participant`` a condition and its trial plan; returns the condition id.

    Idempotent: a participant who already has a condition keeps it. Raises ``StudyFull`` when
    every condition has reached ``participants_per_condition``. Within subjects the participant
    gets an order row instead (``assign_order``) and the first block's condition id is returned.
    """
    if study.within:
        row = assign_order(session, study, participant, now)
        return order_of(study, row)[0][0]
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


def assign_order(session: Session, study: StudyContext, participant: Participant,
                 now: datetime) -> int:
    """Within subjects: give ``participant`` the least filled order row and its blocks' trials.

    The same rule as ``assign_condition`` (fill, then ever assigned, then the row's number), under
    the same lock; idempotent. ``participants_per_condition`` caps the participants in all (each
    is in every condition); ``StudyFull`` past it.
    """
    if participant.order_row is not None:
        return participant.order_row
    lock_study(session, study.id)
    session.refresh(participant)
    if participant.order_row is not None:
        return participant.order_row
    fill = order_fill(session, study, now)
    cap = study.definition.assignment.participants_per_condition
    if cap is not None and sum(fill.values()) >= cap:
        raise StudyFull(Msg.STUDY_FULL)
    ever = _ever_ordered(session, study)
    chosen = min(fill, key=lambda row: (fill[row], ever.get(row, 0), row))
    participant.order_row = chosen
    participant.assigned_at = now
    _plan_blocks(session, study, participant, order_of(study, chosen))
    return chosen


def _plan_blocks(session: Session, study: StudyContext, participant: Participant,
                 order: tuple[tuple[int, str], ...]) -> None:
    condition_ids = [cid for cid, _ in order]
    stimuli = session.execute(select(Stimulus.id, Stimulus.condition_id, Stimulus.role, Stimulus.index)
                              .where(Stimulus.condition_id.in_(condition_ids))
                              .order_by(Stimulus.role, Stimulus.index)).all()
    demos = [sid for sid, cid, role, _ in stimuli if role == "demo" and cid == condition_ids[0]]
    trial_of = {(cid, index): sid for sid, cid, role, index in stimuli if role == "trial"}
    # Trial i of every condition starts from the same positions and goal (a paired stimulus set),
    # so the blocks draw disjoint episode indices: no participant sees one episode twice.
    shared = sorted(set.intersection(*({i for c, i in trial_of if c == cid} for cid in condition_ids)))
    per_block = study.definition.trials_per_block or 0
    rng = secrets.SystemRandom()
    drawn = rng.sample(shared, per_block * len(order))
    scored: list[tuple[int, int]] = []
    for block, cid in enumerate(condition_ids, start=1):
        scored += [(trial_of[(cid, i)], block) for i in drawn[(block - 1) * per_block:block * per_block]]
    plan = [(sid, 0) for sid in demos] + _mix_catch(session, study, scored, condition_ids, rng)
    session.execute(insert(Trial), [
        {"token": new_token(), "participant_id": participant.id, "stimulus_id": sid,
         "position": position, "is_demo": block == 0, "block": block, "issue_count": 0}
        for position, (sid, block) in enumerate(plan)])


def _catch_stimuli(session: Session, study: StudyContext) -> dict[int | None, list[int]]:
    """The study's catch stimulus ids in index order: by condition id in a study with factors
    (each condition has its own), else all under None (shared by every condition)."""
    rows = session.execute(select(Stimulus.id, Stimulus.condition_id)
                           .where(Stimulus.study_id == study.id, Stimulus.role == "catch")
                           .order_by(Stimulus.index, Stimulus.id)).all()
    found: dict[int | None, list[int]] = defaultdict(list)
    for sid, cid in rows:
        found[cid if study.has_factors else None].append(sid)
    return found


def _mix_catch(session: Session, study: StudyContext, scored: list[tuple[int, int]],
               condition_ids: list[int], rng: secrets.SystemRandom) -> list[tuple[int, int]]:
    """Within subjects: the scored (stimulus id, block) list with the catch trials put in at
    random places across the blocks. A catch trial joins the block it lands in (the block of the
    scored video before it, or of the first one at the very start), and in a study with factors
    it is that block's condition's catch video, so it looks like the block's other videos; catch
    trial k always uses catch episode k, so no episode comes twice."""
    count = study.definition.catch_trials
    if not count:
        return scored
    catch = _catch_stimuli(session, study)
    places = set(rng.sample(range(len(scored) + count), count))
    mixed: list[tuple[int, int]] = []
    rest = iter(scored)
    k = 0
    for position in range(len(scored) + count):
        if position not in places:
            mixed.append(next(rest))
            continue
        # The block it lands in: of the scored video before it, or of the first.
        block = mixed[-1][1] if mixed else scored[0][1]
        pool = catch[condition_ids[block - 1] if study.has_factors else None]
        mixed.append((pool[k], block))
        k += 1
    return mixed


def _plan_trials(session: Session, study: StudyContext, participant: Participant,
                 condition_id: int) -> None:
    stimuli = session.execute(select(Stimulus.id, Stimulus.role)
                              .where(Stimulus.condition_id == condition_id)
                              .order_by(Stimulus.role, Stimulus.index)).all()
    demos = [sid for sid, role in stimuli if role == "demo"]
    pool = [sid for sid, role in stimuli if role == "trial"]
    catch = _catch_stimuli(session, study)[condition_id if study.has_factors else None]
    # Demos keep their order (the same practice for everyone); the scored videos are drawn from the
    # condition's pool (all of it without ``pool =``), the catch trials join them, and all are
    # shuffled per person, so a catch trial's place says nothing.
    rng = secrets.SystemRandom()
    scored = rng.sample(pool, min(study.definition.trials, len(pool))) + list(catch)
    rng.shuffle(scored)
    # One multi-row INSERT: a few dozen ORM objects per arrival were the slowest part of a burst.
    session.execute(insert(Trial), [
        {"token": new_token(), "participant_id": participant.id, "stimulus_id": sid,
         "position": position, "is_demo": position < len(demos),
         "block": 0 if position < len(demos) else 1, "issue_count": 0}
        for position, sid in enumerate(demos + scored)])
