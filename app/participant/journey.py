"""A participant's way through a study: entry, consent, instructions check, questionnaire, the end.

The server keeps the pointer: ``stage()`` says where a participant is from what is stored, so a
reload or a return to the link always lands on the right step.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.errors import Conflict, Forbidden, Gone, Invalid, Msg, StudyFull, Unauthenticated
from app.participant.assignment import assign_condition, has_room, is_assigned
from app.participant.entry import EntryParams
from app.participant.scoring import paid_score_sum
from app.security import hash_token, new_public_id, new_session_token, same
from app.storage.models import Answer, Participant, ParticipantStatus, Trial, WorkerIdentity
from app.study.store import StudyContext

__all__ = [
    "Entry",
    "Progress",
    "Stage",
    "authenticate",
    "check_comprehension",
    "decline_consent",
    "enter",
    "give_consent",
    "progress",
    "proves_identity",
    "stage",
    "start_direct",
    "submit_questionnaire",
    "withdraw",
]

CODE_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"
# last_seen_at is refreshed at most this often (it only has to be right to the minute, for the
# assignment's activity window), which spares most requests an UPDATE.
LAST_SEEN_RESOLUTION = timedelta(seconds=15)


class Stage:
    CONSENT = "consent"
    INSTRUCTIONS = "instructions"
    TASK = "task"
    QUESTIONNAIRE = "questionnaire"
    DONE = "done"
    WITHDRAWN = "withdrawn"


@dataclass(frozen=True)
class Entry:
    """What the entry link leads to. ``session_token`` is set when the browser needs a new cookie."""

    # "preview" | "participant" | "refused" (took part before) | "other_attempt" (a known worker
    # with another assignment / session id and no session cookie) | "full" | "closed" | "start"
    kind: str
    participant: Participant | None = None
    session_token: str | None = None


@dataclass(frozen=True)
class Progress:
    answered: int
    total: int
    demos_total: int
    score: int        # the paid score (scoring.PAID_SCORE): every non-demo answer, catch included
    max_score: int


def find_participant(session: Session, study: StudyContext, session_token: str | None) -> Participant | None:
    if not session_token:
        return None
    return session.scalar(select(Participant).where(
        Participant.session_token_hash == hash_token(session_token),
        Participant.study_id == study.id))


def authenticate(session: Session, study: StudyContext, session_token: str | None,
                 now: datetime | None = None, allow_withdrawn: bool = False) -> Participant:
    """The participant holding this session token, or ``Unauthenticated``; marks them active."""
    participant = find_participant(session, study, session_token)
    if participant is None:
        raise Unauthenticated(Msg.NO_SESSION)
    if participant.status == ParticipantStatus.WITHDRAWN and not allow_withdrawn:
        raise Gone(Msg.WITHDRAWN)
    if now is not None and now - participant.last_seen_at >= LAST_SEEN_RESOLUTION:
        participant.last_seen_at = now
    return participant


def _new_participant(session: Session, study: StudyContext, params: EntryParams,
                     now: datetime) -> tuple[Participant, str]:
    token = new_session_token()
    participant = Participant(
        public_id=new_public_id(), study_id=study.id, platform=params.platform, mode=params.mode,
        status=ParticipantStatus.STARTED, session_token_hash=hash_token(token), created_at=now,
        last_seen_at=now)
    session.add(participant)
    session.flush()
    if params.identified:
        session.add(WorkerIdentity(
            participant_id=participant.id, study_id=study.id, platform=params.platform,
            worker_id=params.worker_id, assignment_id=params.assignment_id, hit_id=params.hit_id,
            turk_submit_to=params.turk_submit_to, prolific_study_id=params.prolific_study_id,
            prolific_session_id=params.prolific_session_id, created_at=now))
        session.flush()
    return participant, token


def _refresh_identity(identity: WorkerIdentity, params: EntryParams) -> None:
    # A worker who returned a HIT and accepted it again comes back with a new assignment; the
    # completion form must go with the new one. Only done for the browser that holds the session.
    for field in ("assignment_id", "hit_id", "turk_submit_to", "prolific_study_id", "prolific_session_id"):
        value = getattr(params, field)
        if value is not None:
            setattr(identity, field, value)


def proves_identity(identity: WorkerIdentity, params: EntryParams) -> bool:
    """Whether an entry link without the session cookie may resume ``identity``'s session.

    Worker ids are not secret (a requester, another study, a forum post may show them); what only
    the participant holds is the platform's id of this very attempt: the MTurk ``assignmentId``
    (random, one per accepted assignment) or the Prolific ``SESSION_ID``. It must be the one stored.
    """
    stored = identity.assignment_id if params.platform == "mturk" else identity.prolific_session_id
    given = params.assignment_id if params.platform == "mturk" else params.prolific_session_id
    return bool(stored) and bool(given) and same(stored, given or "")


def enter(session: Session, study: StudyContext, params: EntryParams, cookie_token: str | None,
          now: datetime) -> Entry:
    """Resolve an entry link into a participant (new or resumed), or a page that stores nothing.

    A known worker resumes with the session cookie, or without it (another browser, a new tab
    after the frame refused the cookie) only with the same assignment (MTurk) or session (Prolific)
    id as stored; any other entry for that worker is refused and changes nothing.
    """
    if params.preview:
        return Entry("preview")
    current = find_participant(session, study, cookie_token)
    if params.identified:
        identity = session.scalar(select(WorkerIdentity).where(
            WorkerIdentity.study_id == study.id, WorkerIdentity.platform == params.platform,
            WorkerIdentity.worker_id == params.worker_id))
        if identity is not None:
            participant = identity.participant
            holder = current is participant
            if participant.status in (ParticipantStatus.COMPLETED, ParticipantStatus.WITHDRAWN):
                if participant.status == ParticipantStatus.COMPLETED and holder:
                    return Entry("participant", participant)  # reopening the end page
                return Entry("refused", participant)
            if holder:
                _refresh_identity(identity, params)
                participant.last_seen_at = now
                return Entry("participant", participant)
            if not proves_identity(identity, params):
                return Entry("other_attempt", participant)
            participant.last_seen_at = now
            token = new_session_token()
            participant.session_token_hash = hash_token(token)
            return Entry("participant", participant, token)
        if not study.is_open:
            return Entry("closed")
        if not has_room(session, study, now):
            return Entry("full")
        participant, token = _new_participant(session, study, params, now)
        return Entry("participant", participant, token)
    if current is not None:
        if current.status == ParticipantStatus.WITHDRAWN:
            return Entry("participant", current)
        current.last_seen_at = now
        return Entry("participant", current)
    if not study.is_open:
        return Entry("closed")
    if not has_room(session, study, now):
        return Entry("full")
    return Entry("start")


def start_direct(session: Session, study: StudyContext, now: datetime) -> tuple[Participant, str]:
    """A participant from a direct link (no platform id) after they pressed Start."""
    if not study.is_open:
        raise Forbidden(Msg.STUDY_CLOSED)
    if not has_room(session, study, now):
        raise StudyFull(Msg.STUDY_FULL)
    return _new_participant(session, study, EntryParams(platform="direct", mode="direct"), now)


def progress(session: Session, study: StudyContext, participant: Participant) -> Progress:
    answered, score = session.execute(
        select(func.count(Answer.id), paid_score_sum(Answer))  # the paid score (see scoring.PAID_SCORE)
        .where(Answer.participant_id == participant.id)).one()
    return Progress(answered=int(answered), total=study.total_trials,
                    demos_total=study.definition.demos, score=int(score),
                    max_score=study.scored_trials * study.definition.score.max_points)


def stage(session: Session, study: StudyContext, participant: Participant) -> str:
    status = participant.status
    if status == ParticipantStatus.WITHDRAWN:
        return Stage.WITHDRAWN
    if status == ParticipantStatus.COMPLETED:
        return Stage.DONE
    if status == ParticipantStatus.STARTED or not is_assigned(participant):
        return Stage.CONSENT
    if participant.comprehension_passed_at is None:
        return Stage.INSTRUCTIONS
    if participant.trials_finished_at is None:
        return Stage.TASK
    return Stage.QUESTIONNAIRE


def _expect(session: Session, study: StudyContext, participant: Participant, wanted: str) -> None:
    current = stage(session, study, participant)
    if current != wanted:
        raise Conflict(f"This step ({wanted}) is not open now; you are at the {current} step. "
                       f"Reload the page to continue.")


def give_consent(session: Session, study: StudyContext, participant: Participant,
                 consent_version: str, now: datetime) -> None:
    """Store consent (version and time) and assign a condition; ``StudyFull`` if none has room."""
    if is_assigned(participant) and participant.status != ParticipantStatus.STARTED:
        return  # consent given before (a repeated form post)
    _expect(session, study, participant, Stage.CONSENT)
    if consent_version != study.definition.consent.version:
        raise Conflict("The consent text has changed since the page was loaded; please read it "
                       "again and agree.")
    assign_condition(session, study, participant, now)
    participant.consented_at = now
    participant.consent_version = consent_version
    participant.status = ParticipantStatus.IN_PROGRESS
    if not study.definition.comprehension:
        participant.comprehension_passed_at = now


def decline_consent(session: Session, study: StudyContext, participant: Participant) -> None:
    """The participant does not agree: nothing of theirs is kept."""
    _expect(session, study, participant, Stage.CONSENT)
    session.delete(participant)


def check_comprehension(session: Session, study: StudyContext, participant: Participant,
                        answers: dict[str, str], now: datetime) -> list[str]:
    """Count an attempt; returns the keys answered wrongly (empty: passed, the trials open)."""
    if participant.comprehension_passed_at is not None:
        return []
    _expect(session, study, participant, Stage.INSTRUCTIONS)
    wrong = []
    for question in study.definition.comprehension:
        given = answers.get(question.key)
        if given is None or not given.isdigit() or int(given) != question.answer:
            wrong.append(question.key)
    participant.comprehension_attempts += 1
    if not wrong:
        participant.comprehension_passed_at = now
    return wrong


def _completion_code(study: StudyContext) -> str:
    rule = study.definition.completion
    return rule.prefix + "".join(secrets.choice(CODE_ALPHABET) for _ in range(rule.length))


def submit_questionnaire(session: Session, study: StudyContext, participant: Participant,
                         answers: dict[str, str], now: datetime) -> str:
    """Store the end questionnaire and finish: returns the completion code.

    The code exists only once the server holds every expected answer.
    """
    if participant.status == ParticipantStatus.COMPLETED and participant.completion_code:
        return participant.completion_code
    _expect(session, study, participant, Stage.QUESTIONNAIRE)
    held = progress(session, study, participant).answered
    if held != study.total_trials:
        raise Conflict(Msg.TRIALS_LEFT)
    stored: dict[str, str] = {}
    for question in study.definition.questionnaire:
        text = (answers.get(question.key) or "").strip()
        if question.required and not text:
            raise Invalid(f"Please answer: {question.question}")
        if len(text) > question.max_length:
            raise Invalid(f"The answer to \"{question.question}\" is {len(text)} characters long; "
                          f"please shorten it to at most {question.max_length}.")
        stored[question.key] = text
    participant.questionnaire = stored
    participant.completion_code = _completion_code(study)
    participant.completed_at = now
    participant.status = ParticipantStatus.COMPLETED
    return participant.completion_code


def withdraw(session: Session, study: StudyContext, participant: Participant, now: datetime) -> int:
    """Delete the participant's answers, trials and questionnaire; returns how many answers went.

    The row itself stays (status ``withdrawn``, no research data) so a repeat entry is refused.
    """
    if participant.status == ParticipantStatus.WITHDRAWN:
        return 0
    deleted = session.execute(delete(Answer).where(Answer.participant_id == participant.id)).rowcount
    session.execute(delete(Trial).where(Trial.participant_id == participant.id))
    participant.questionnaire = None
    participant.completion_code = None
    participant.status = ParticipantStatus.WITHDRAWN
    participant.withdrawn_at = now
    return int(deleted or 0)
