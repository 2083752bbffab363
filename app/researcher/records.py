"""What the exports read of a study's stored records, and what each answer row is.

The answers come as plain rows; a row is demo, scored or catch, blind or not, and counts in a
condition. Also participants' derived status and the path of the stimulus manifest.
"""

from __future__ import annotations

from collections.abc import Iterable
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.participant.assignment import order_of
from app.storage.models import (
    Answer,
    Condition,
    Participant,
    ParticipantStatus,
    Stimulus,
    Study,
    Trial,
)
from app.study.store import StudyContext
from training.render.manifest import CATCH_CONTROLLER

__all__ = ["ABANDONED", "CATCH_ALGORITHM", "answer_rows", "binomial_tail", "catch_failures", "condition_of",
           "derived_status", "excluded_by_catch", "in_sample", "is_blind", "is_catch", "is_scored", "manifest_path_of",
           "phase_of"]

ABANDONED = "abandoned"
# The catch team's controller, as the manifest names it.
CATCH_ALGORITHM = CATCH_CONTROLLER
# Before this much video (by the server's clock or the browser's) nothing has moved that could
# show the leader: answers given so early are guesses for an honest viewer.
BLIND_SECONDS = 0.3


def derived_status(status: str, last_seen_at: datetime, now: datetime, active_minutes: float) -> str:
    """Stored status, or ``abandoned`` for one started / in progress and inactive too long."""
    if status in (ParticipantStatus.STARTED, ParticipantStatus.IN_PROGRESS) and \
            last_seen_at < now - timedelta(minutes=active_minutes):
        return ABANDONED
    return status


def in_sample(people: Iterable[Participant], sample: str) -> list[Participant]:
    """The participants of a sample: ``all`` of them, or those who ``completed`` the study."""
    return [p for p in people if sample == "all" or p.status == ParticipantStatus.COMPLETED]


def is_blind(answer: Any) -> bool:
    """Whether an answer row came before its video could show any motion (see ``blind_answers``)."""
    if answer.reported_video_time is not None and answer.reported_video_time < BLIND_SECONDS:
        return True
    elapsed = (answer.server_stop_elapsed_ms if answer.server_stop_elapsed_ms is not None
               else answer.server_elapsed_ms)
    return elapsed is not None and elapsed < BLIND_SECONDS * 1000.0


def binomial_tail(k: int, n: int, p: float) -> float:
    """P(X >= k) for X ~ Binomial(n, p) (scipy's survival function)."""
    if k <= 0:
        return 1.0
    from scipy.stats import binom

    return min(1.0, float(binom.sf(k - 1, n, p)))


def excluded_by_catch(failed: int, rule: int) -> bool:
    """The catch-trial rule: ``failed`` wrong catch answers exclude a participant when the study's
    rule (``exclude_if_catch_failed``; 0: never) is at most that many. One definition for the
    exports, the assignment's ``replace_excluded`` and the platforms' reviews."""
    return rule > 0 and failed >= rule


def is_catch(answer: Any) -> bool:
    """Whether an answer row is to a catch trial (an attention check)."""
    return getattr(answer, "stimulus_role", None) == "catch"


def is_scored(answer: Any) -> bool:
    """Whether an answer row counts in the condition results: scored, neither demo nor catch."""
    return not answer.is_demo and not is_catch(answer)


def phase_of(answer: Any) -> str:
    """``demo``, ``catch`` or ``scored``: the ``phase`` column of an answer row."""
    return "demo" if answer.is_demo else ("catch" if is_catch(answer) else "scored")


def condition_of(study: StudyContext, answer: Any) -> str:
    """The condition an answer row counts in: within subjects a catch trial's is that of the
    block it was shown in (a plain set's catch stimuli hang on the first condition)."""
    if (study.within and is_catch(answer) and answer.order_row is not None
            and answer.trial_block >= 1):
        return order_of(study, answer.order_row)[answer.trial_block - 1][1]
    return answer.algorithm


def answer_rows(session: Session, study: StudyContext) -> list[Any]:
    """Every stored answer of the study as a plain row (no ORM objects: a full study reads in a
    fraction of the time): the ``answers`` columns by name, plus ``trial_position``,
    ``trial_issued_at``, ``trial_stopped_at``, ``trial_issue_count``, ``stimulus_id``, ``trial_block``, ``trial_token``,
    ``stimulus_key``, ``stimulus_seed``, ``n_agents``, ``public_id`` and ``algorithm``; in
    condition, participant and trial order (within subjects: participant and trial order, each
    participant's blocks together)."""
    order = ((Participant.id, Trial.position) if study.within
             else (Condition.position, Participant.id, Trial.position))
    # A catch trial's stimulus hangs on the first condition; between subjects its answer counts
    # under the participant's condition (within subjects every stimulus has its block's).
    condition_id = (Stimulus.condition_id if study.within
                    else func.coalesce(Participant.condition_id, Stimulus.condition_id))
    return session.execute(
        select(*Answer.__table__.columns, Trial.position.label("trial_position"),
               Trial.issued_at.label("trial_issued_at"), Trial.stopped_at.label("trial_stopped_at"),
               Trial.issue_count.label("trial_issue_count"), Trial.stimulus_id.label("stimulus_id"),
               Trial.block.label("trial_block"), Trial.token.label("trial_token"),
               Stimulus.role.label("stimulus_role"),
               Stimulus.stimulus_key, Stimulus.seed.label("stimulus_seed"), Stimulus.n_agents,
               Participant.public_id, Participant.order_row, Condition.algorithm)
        .join(Trial, Answer.trial_id == Trial.id)
        .join(Stimulus, Trial.stimulus_id == Stimulus.id)
        .join(Participant, Answer.participant_id == Participant.id)
        .join(Condition, condition_id == Condition.id)
        .where(Participant.study_id == study.id)
        .order_by(*order)).all()


def catch_failures(session: Session, study: StudyContext) -> dict[int, int]:
    """Wrong catch answers per participant pk (participants without one are left out)."""
    rows = session.execute(
        select(Answer.participant_id, func.count())
        .join(Trial, Trial.id == Answer.trial_id).join(Stimulus, Stimulus.id == Trial.stimulus_id)
        .where(Stimulus.study_id == study.id, Stimulus.role == "catch", Answer.correct.is_(False))
        .group_by(Answer.participant_id)).all()
    return {int(pid): int(n) for pid, n in rows}


def manifest_path_of(session: Session, study: StudyContext) -> Path:
    """The stimulus manifest the study was synced from (as the database stored it)."""
    return Path(session.scalar(select(Study.manifest_path).where(Study.id == study.id)))
