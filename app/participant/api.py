"""The participant JSON API used by the task page: state, current trial, space press, answer.

Every state-changing request carries the page's CSRF token in ``X-CSRF-Token``. Errors are JSON
``{"detail": "..."}`` with a 4xx status that says what was wrong.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from fastapi import APIRouter, Depends, Header, Path, Request
from sqlalchemy.orm import Session

from app.errors import Forbidden, Msg, Unauthenticated
from app.participant import journey as P
from app.participant import trials as T
from app.participant.schemas import (
    AnswerIn,
    AnswerOut,
    StateOut,
    StopIn,
    StopOut,
    TrialOut,
    VideoUrls,
)
from app.participant.urls import media_url, stage_url
from app.security import verify_csrf_for_session
from app.storage.models import Participant
from app.study.store import StudyContext
from app.web.site import COOKIE_NAME, Site, get_site

router = APIRouter(prefix="/study/{slug}/api")

R = TypeVar("R")
TOKEN_PATH = Path(min_length=1, max_length=64, description="the trial's opaque token")


def _videos(site: Site, study: StudyContext, trial_token: str, kind: str, file_token: str,
            formats: list[str], session_token: str) -> VideoUrls:
    return VideoUrls(**{fmt: media_url(study.slug, trial_token, kind, file_token, fmt, site.secret,
                                       session_token) for fmt in formats})


def _trial_out(site: Site, study: StudyContext, view: T.TrialView, session_token: str) -> TrialOut:
    stimulus = view.stimulus
    stopped = T.stop_score(study, view.trial)
    mode = T.trial_mode(study, stimulus)
    probe = None
    if mode == "probe":
        from app.probe.look import question_look

        probe = {"socket": f"/study/{study.slug}/api/trials/{view.trial.token}/probe",
                 "look": question_look(study.definition.video.size)}
    return TrialOut(
        token=view.trial.token, position=view.trial.position, is_demo=view.trial.is_demo,
        number=view.number, of=view.of, block=view.block, blocks=view.blocks,
        n_agents=stimulus.n_agents,
        labels=sorted(stimulus.labels),
        video=_videos(site, study, view.trial.token, "question", stimulus.question_token,
                      stimulus.formats, session_token),
        poster=media_url(study.slug, view.trial.token, "poster", stimulus.poster_token, "png",
                         site.secret, session_token),
        seconds=study.seconds_for(stimulus.condition_id), elapsed=T.elapsed_seconds(view.trial, site.now()),
        stopped=view.trial.stopped_at is not None, stop_video_time=view.trial.stop_video_time,
        stop_points=stopped.score if stopped else None,
        stop_clamped=stopped.clamped if stopped else False,
        resume=T.reissued(view.trial), grace_seconds=T.grace_for(study, view.trial), mode=mode, probe=probe)


def _state(site: Site, session: Session, study: StudyContext, participant, view=None,  # noqa: ANN001
           session_token: str = "") -> StateOut:
    done = P.progress(session, study, participant)
    current = P.stage(session, study, participant)
    return StateOut(stage=current, next_url=stage_url(study.slug, current), answered=done.answered,
                    total=done.total, demos=done.demos_total, score=done.score,
                    max_score=done.max_score,
                    trial=_trial_out(site, study, view, session_token) if view is not None else None)


async def _as_participant(request: Request, site: Site, slug: str,
                          action: Callable[[Session, StudyContext, Participant, str], R], *,
                          check_csrf: bool = False, csrf: str | None = None) -> R:
    """``action(session, study, participant, session_token)`` in a write transaction, for the
    participant of the request's session cookie (marked active now); with ``check_csrf`` the
    request's ``X-CSRF-Token`` (``csrf``) must be that session's."""
    token = request.cookies.get(COOKIE_NAME)
    if not token:
        raise Unauthenticated(Msg.NO_SESSION)
    if check_csrf and not verify_csrf_for_session(site.secret, token, csrf):
        raise Forbidden(Msg.BAD_CSRF)

    def run(session: Session) -> R:
        study = site.study(session, slug)
        return action(session, study, P.authenticate(session, study, token, site.now()), token)
    return await site.write(run)


@router.get("/state", response_model=StateOut)
async def state(slug: str, request: Request, site: Site = Depends(get_site)) -> StateOut:
    """Where the participant is (no trial is issued)."""
    return await _as_participant(request, site, slug, lambda session, study, participant, _: _state(
        site, session, study, participant))


@router.get("/trial", response_model=StateOut)
async def current_trial(slug: str, request: Request, site: Site = Depends(get_site)) -> StateOut:
    """The next unanswered trial (issued now, or again after a reload); ``trial`` is null once all
    are answered. Never contains the leader."""
    def issue(session: Session, study: StudyContext, participant: Participant, token: str) -> StateOut:
        if P.stage(session, study, participant) != P.Stage.TASK:
            return _state(site, session, study, participant)
        view = T.current_trial(session, study, participant, site.now())
        return _state(site, session, study, participant, view, token)
    return await _as_participant(request, site, slug, issue)


@router.post("/trials/{trial_token}/stop", response_model=StopOut)
async def stop(slug: str, body: StopIn, request: Request, trial_token: str = TOKEN_PATH,
               x_csrf_token: str | None = Header(None), site: Site = Depends(get_site)) -> StopOut:
    """The space press: the server notes its own time of it (the first one counts)."""
    def press(session: Session, study: StudyContext, participant: Participant, _: str) -> StopOut:
        trial = T.record_stop(session, study, participant, trial_token, body.video_time,
                              body.client_ms, site.now())
        scored = T.stop_score(study, trial)
        return StopOut(token=trial.token, stopped=True, stop_video_time=trial.stop_video_time,
                       points_if_right=scored.score, clamped=scored.clamped)
    return await _as_participant(request, site, slug, press, check_csrf=True, csrf=x_csrf_token)


@router.post("/trials/{trial_token}/answer", response_model=AnswerOut)
async def answer(slug: str, body: AnswerIn, request: Request, trial_token: str = TOKEN_PATH,
                 x_csrf_token: str | None = Header(None), site: Site = Depends(get_site)) -> AnswerOut:
    """Store the answer (or recognise a retry by its idempotency key) and return the feedback."""
    def store(session: Session, study: StudyContext, participant: Participant,
              token: str) -> AnswerOut:
        result = T.submit_answer(session, study, participant, trial_token, body, site.now())
        stored = result.answer
        probe = T.trial_mode(study, result.stimulus) == "probe"
        return probe, AnswerOut(
            token=trial_token, replayed=result.replayed, is_demo=stored.is_demo,
            choice=stored.choice_label, leader=stored.leader_label, correct=stored.correct,
            score=stored.score, clamped=stored.clamped, confidence=stored.confidence, total_score=result.progress.score,
            answered=result.progress.answered, total=result.progress.total,
            review=VideoUrls() if probe else _videos(
                site, study, trial_token, "review", result.stimulus.review_token,
                result.stimulus.formats, token),
            replay=f"/study/{slug}/api/trials/{trial_token}/replay" if probe else None,
            next_stage=result.next_stage, next_url=stage_url(slug, result.next_stage))
    probe, out = await _as_participant(request, site, slug, store, check_csrf=True, csrf=x_csrf_token)
    if probe:
        # The run stops where it is (if it was never stopped), its record is saved before the
        # page can ask for the review, and it leaves memory.
        request.app.state.probe.forget(trial_token)
    return out
