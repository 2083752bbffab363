"""Trials: issuing the current one, the space press, and storing an answer exactly once.

Nothing here returns the true leader before the answer is stored. An answer carries an idempotency
key: the same key again returns the stored result (a retry, not counted twice); another answer to an
answered trial is refused and changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session, joinedload

from app.errors import Conflict, Invalid, Msg, NotFound
from app.participant.journey import Progress, Stage, progress, stage
from app.participant.schemas import AnswerIn
from app.participant.scoring import Scored, score_answer
from app.storage.models import Answer, Participant, Stimulus, Trial
from app.study.store import StudyContext

__all__ = ["AnswerResult", "TrialView", "current_trial", "elapsed_seconds", "grace_for",
           "record_stop", "reissued", "stop_score", "submit_answer", "trial_mode"]

PROBE_STOP_HERE = ("A probe trial is stopped on its page (the Stop button or the space bar), "
                   "not through this address; reload the page.")


def trial_mode(study: StudyContext, stimulus: Stimulus) -> str:
    """``watch`` (a video) or ``probe`` (run live, ``app.probe``): the mode of the stimulus's condition."""
    try:
        return study.spec(stimulus.condition_id).mode
    except KeyError:
        return "watch"


@dataclass(frozen=True)
class TrialView:
    trial: Trial
    stimulus: Stimulus
    number: int
    of: int
    block: int = 0    # 0 practice, 1..blocks the scored block
    blocks: int = 1


@dataclass(frozen=True)
class AnswerResult:
    answer: Answer
    stimulus: Stimulus
    replayed: bool
    progress: Progress
    next_stage: str


def _view(study: StudyContext, trial: Trial) -> TrialView:
    demos = study.definition.demos
    if trial.is_demo:
        return TrialView(trial, trial.stimulus, trial.position + 1, demos, 0, study.blocks)
    return TrialView(trial, trial.stimulus, trial.position - demos + 1, study.scored_trials,
                     trial.block, study.blocks)


def _next_unanswered(session: Session, participant: Participant) -> Trial | None:
    return session.scalar(
        select(Trial).outerjoin(Answer, Answer.trial_id == Trial.id)
        .where(Trial.participant_id == participant.id, Answer.id.is_(None))
        .options(joinedload(Trial.stimulus))
        .order_by(Trial.position).limit(1))


def current_trial(session: Session, study: StudyContext, participant: Participant,
                  now: datetime) -> TrialView | None:
    """The next unanswered trial, marked issued (the first time); None when all are answered."""
    if stage(session, study, participant) != Stage.TASK:
        raise Conflict(Msg.NOT_IN_TASK)
    trial = _next_unanswered(session, participant)
    if trial is None:
        participant.trials_finished_at = participant.trials_finished_at or now
        return None
    if trial.issued_at is None:
        # The clock of a trial starts at its first issue; a reload shows the video again but keeps
        # the clock, so reloading cannot buy time.
        trial.issued_at = now
    elif trial.reissued_at is None and trial.stopped_at is None:
        trial.reissued_at = now  # the grace of the first start is spent (grace_for)
    trial.issue_count += 1
    return _view(study, trial)


def elapsed_seconds(trial: Trial, now: datetime) -> float:
    """Seconds of the trial's clock at ``now``: since its first issue (0 before it)."""
    if trial.issued_at is None:
        return 0.0
    return max((now - trial.issued_at).total_seconds(), 0.0)


def reissued(trial: Trial) -> bool:
    """Whether the trial was issued again before any stop (a reload mid-video): the page then
    resumes the video where the server's clock is, and counts without the grace."""
    return trial.reissued_at is not None and (trial.stopped_at is None
                                              or trial.stopped_at >= trial.reissued_at)


def grace_for(study: StudyContext, trial: Trial) -> float:
    """How far a stop of ``trial`` may run ahead of the server's clock. The grace covers the
    network and the video's start after the first issue; after a reload the video resumes at the
    server's clock, and a second grace would let a reload raise the points (a stop then would be
    scored from up to the grace more than the participant had before). A probe trial is scored
    by its server-side step (``app.probe``) and keeps the rule's grace."""
    if reissued(trial) and trial_mode(study, trial.stimulus) != "probe":
        return 0.0
    return study.definition.score.grace_seconds


def stop_score(study: StudyContext, trial: Trial) -> Scored | None:
    """What a right answer to a stopped trial will score: the stop's video time, bounded by the
    server's clock at the stop (None before a stop). The page shows it as soon as the stop is
    stored, so the countdown a participant sees is the server's, reloads included."""
    if trial.stopped_at is None or trial.issued_at is None:
        return None
    leader = trial.stimulus.leader_label
    return score_answer(study.definition.score, study.seconds_for(trial.stimulus.condition_id),
                        choice=leader, leader=leader,
                        reported_video_time=trial.stop_video_time, issued_at=trial.issued_at,
                        stopped_at=trial.stopped_at, received_at=trial.stopped_at,
                        grace_seconds=grace_for(study, trial))


def _owned_trial(session: Session, participant: Participant, token: str) -> Trial:
    trial = session.scalar(
        select(Trial).where(Trial.token == token, Trial.participant_id == participant.id)
        .options(joinedload(Trial.stimulus), joinedload(Trial.answer)))
    if trial is None:
        raise NotFound(Msg.UNKNOWN_TRIAL)
    return trial


def record_stop(session: Session, study: StudyContext, participant: Participant, token: str,
                video_time: float, client_ms: float | None, now: datetime, *,
                probe: bool = False) -> Trial:
    """The space press: the first one per trial is kept (its server time bounds the score). A
    probe trial's stop comes from its socket (``probe``), with the server's own step time."""
    trial = _owned_trial(session, participant, token)
    if (trial_mode(study, trial.stimulus) == "probe") != probe:
        raise Conflict(PROBE_STOP_HERE if not probe else "This trial is not a probe trial.")
    if trial.answer is not None:
        raise Conflict(Msg.ALREADY_ANSWERED)
    if trial.issued_at is None:
        raise Conflict(Msg.NOT_ISSUED)
    if trial.stopped_at is None:
        trial.stopped_at = now
        trial.stop_video_time = min(video_time, study.seconds_for(trial.stimulus.condition_id))
        trial.stop_client_ms = client_ms
    return trial


def _validate(study: StudyContext, stimulus: Stimulus, body: AnswerIn) -> None:
    labels = sorted(stimulus.labels)
    if body.choice not in labels:
        raise Invalid(f"choice {body.choice} is not one of the agent numbers in this video "
                      f"({', '.join(map(str, labels))}).")
    slider = study.definition.confidence
    if not slider.min <= body.confidence <= slider.max:
        raise Invalid(f"confidence must be between {slider.min} and {slider.max} "
                      f"(got {body.confidence}).")
    if slider.require_move and body.confidence_moved is not True:
        raise Invalid(Msg.CONFIDENCE_NOT_MOVED)
    seconds = study.seconds_for(stimulus.condition_id)
    if body.video_time is not None and body.video_time > seconds + 0.5:
        raise Invalid(f"video_time {body.video_time} is past the end of the {seconds:g}-s video.")


def _result(session: Session, study: StudyContext, participant: Participant, answer: Answer,
            stimulus: Stimulus, replayed: bool) -> AnswerResult:
    done = progress(session, study, participant)
    return AnswerResult(answer=answer, stimulus=stimulus, replayed=replayed, progress=done,
                        next_stage=stage(session, study, participant))


def submit_answer(session: Session, study: StudyContext, participant: Participant, token: str,
                  body: AnswerIn, now: datetime) -> AnswerResult:
    """Store and score an answer, or recognise a retry of one already stored."""
    trial = _owned_trial(session, participant, token)
    stimulus = trial.stimulus
    existing = trial.answer
    if existing is not None:
        if existing.idempotency_key == body.idempotency_key:
            return _result(session, study, participant, existing, stimulus, replayed=True)
        raise Conflict(Msg.ALREADY_ANSWERED)
    if stage(session, study, participant) != Stage.TASK:
        raise Conflict(Msg.NOT_IN_TASK)
    reused = session.scalar(select(Answer.id).where(
        Answer.participant_id == participant.id, Answer.idempotency_key == body.idempotency_key))
    if reused is not None:
        raise Conflict(Msg.KEY_REUSED)
    if trial.issued_at is None:
        raise Conflict(Msg.NOT_ISSUED)
    probe = trial_mode(study, stimulus) == "probe"
    _validate(study, stimulus, body.model_copy(update={"video_time": None}) if probe else body)
    video_time = body.video_time
    if probe or (video_time is None and trial.stop_video_time is not None):
        # A probe trial's time is the server's step at the stop (None: it ran to its end).
        video_time = trial.stop_video_time
    scored = score_answer(study.definition.score, study.seconds_for(stimulus.condition_id),
                          choice=body.choice,
                          leader=stimulus.leader_label, reported_video_time=video_time,
                          issued_at=trial.issued_at, stopped_at=trial.stopped_at, received_at=now,
                          grace_seconds=grace_for(study, trial))
    space_to_click = (body.click_ms - body.space_ms
                      if body.click_ms is not None and body.space_ms is not None else None)
    answer = Answer(
        trial_id=trial.id, participant_id=participant.id, idempotency_key=body.idempotency_key,
        is_demo=trial.is_demo, choice_label=body.choice, leader_label=stimulus.leader_label,
        correct=scored.correct, confidence=body.confidence, score=scored.score, received_at=now,
        server_stop_elapsed_ms=scored.server_stop_elapsed_ms,
        server_elapsed_ms=scored.server_elapsed_ms, reported_video_time=video_time,
        reported_time_left=scored.reported_time_left, time_left_used=scored.time_left_used,
        clamped=scored.clamped, too_fast=scored.too_fast, client_loaded_ms=body.loaded_ms,
        client_play_ms=body.play_ms, client_space_ms=body.space_ms, client_click_ms=body.click_ms,
        client_submit_ms=body.submit_ms, space_to_click_ms=space_to_click, replays=body.replays,
        confidence_moved=body.confidence_moved)
    session.add(answer)
    session.flush()  # a concurrent duplicate fails here (unique trial_id) and is retried by the caller
    trial.answer = answer
    done = progress(session, study, participant)
    if done.answered >= study.total_trials:
        participant.trials_finished_at = now
    return AnswerResult(answer=answer, stimulus=stimulus, replayed=False, progress=done,
                        next_stage=stage(session, study, participant))
