"""The participant's pages (server-rendered) of a session: consent, instructions, task,
questionnaire, end, withdrawal; the way in (entry link, Start) is ``app.participant.entry_pages``.

The server keeps each participant's step; opening any page of a study redirects to the step the
participant is at, so reloads and returns resume where they left off.
"""

from __future__ import annotations

import logging
from datetime import datetime
from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import FileResponse
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response

from app.errors import Invalid, Msg, NotFound, StudyFull
from app.participant import entry_pages
from app.participant import journey as P
from app.participant.entry_pages import cookie_refused, cookies_blocked
from app.participant.forms import check_csrf, form_fields, posted_answers, redirect
from app.participant.illustration import illustration_file, illustration_source, make_illustration
from app.participant.journey import Stage
from app.participant.urls import api_url, media_url, stage_url, study_url
from app.security import csrf_for_session
from app.storage.models import Participant, Stimulus, Trial
from app.study.store import StudyContext
from app.web.site import COOKIE_NAME, Site, get_site

router = APIRouter()
router.include_router(entry_pages.router)
log = logging.getLogger("leaderid.web")


def _base(study: StudyContext, participant: Participant | None, site: Site,
          token: str | None) -> dict[str, Any]:
    return {
        "study": study, "definition": study.definition, "participant": participant,
        "csrf_token": csrf_for_session(site.secret, token) if token else "",
        "withdraw_url": study_url(study.slug, "withdraw") if participant is not None else None,
    }


def _participant(site: Site, session: Session, slug: str, token: str | None,
                 now: datetime | None = None,
                 allow_withdrawn: bool = False) -> tuple[StudyContext, Participant]:
    """The study and the participant holding ``token`` (marked active at ``now`` if given)."""
    study = site.study(session, slug)
    return study, P.authenticate(session, study, token, now, allow_withdrawn=allow_withdrawn)


def _page_for(site: Site, request: Request, slug: str, wanted: str, extra=None) -> Any:
    """Common path of a stage page: the participant, or a redirect to the step they are at."""
    token = request.cookies.get(COOKIE_NAME)

    def load(session: Session) -> Any:
        study, participant = _participant(site, session, slug, token, site.now(),
                                          allow_withdrawn=True)
        current = P.stage(session, study, participant)
        if current != wanted:
            return stage_url(slug, current)
        context = _base(study, participant, site, token)
        if extra is not None:
            context.update(extra(session, study, participant))
        return context
    return load


async def _show(request: Request, site: Site, slug: str, wanted: str, template: str,
                extra=None) -> Response:
    if cookie_refused(request):
        return cookies_blocked(request, site, slug)
    result = await site.write(_page_for(site, request, slug, wanted, extra))
    if isinstance(result, str):
        return redirect(result)
    return site.render(request, template, result)


def _located(site: Site, slug: str, token: str | None):  # noqa: ANN202
    """A read of the study, the participant (withdrawn or not) and the step they are at."""
    def run(session: Session) -> tuple[StudyContext, Participant, str]:
        study, participant = _participant(site, session, slug, token, allow_withdrawn=True)
        return study, participant, P.stage(session, study, participant)
    return run


@router.get("/study/{slug}/consent", name="consent")
async def consent_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    return await _show(request, site, slug, Stage.CONSENT, "consent.html")


@router.post("/study/{slug}/consent")
async def consent_submit(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    form = await form_fields(request)
    token = check_csrf(site, request, form)
    decision = form.get("decision")
    if decision not in ("agree", "decline"):
        raise Invalid("Please choose whether you agree to take part.")

    def run(session: Session) -> tuple[StudyContext, str, str | None]:
        study, participant = _participant(site, session, slug, token, site.now())
        platform = participant.platform
        if decision == "decline":
            P.decline_consent(session, study, participant)
            return study, "declined", platform
        try:
            P.give_consent(session, study, participant, form.get("consent_version", ""), site.now())
        except StudyFull:
            P.decline_consent(session, study, participant)
            return study, "full", platform
        return study, P.stage(session, study, participant), platform

    study, outcome, platform = await site.write(run)
    context = {"study": study, "definition": study.definition, "participant": None,
               "platform": platform}
    if outcome == "declined":
        response = site.render(request, "message.html", {**context, "heading": "You did not consent",
                               "message": "Nothing about you has been stored. You may close this "
                               "window." + (" Please return the HIT." if platform == "mturk" else "")})
        response.delete_cookie(COOKIE_NAME, path=f"/study/{slug}")
        return response
    if outcome == "full":
        return site.render(request, "message.html", {**context, "heading": "Study not open",
                           "message": Msg.STUDY_FULL}, 409)
    return redirect(stage_url(slug, outcome))


def _instructions_extra(site: Site, token: str | None):  # noqa: ANN202
    def extra(session: Session, study: StudyContext, participant: Participant) -> dict:
        first = session.execute(
            select(Trial.token, Stimulus.poster_token).join(Stimulus, Trial.stimulus_id == Stimulus.id)
            .where(Trial.participant_id == participant.id).order_by(Trial.position).limit(1)).first()
        url = (media_url(study.slug, first.token, "poster", first.poster_token, "png", site.secret,
                         token) if first and token else None)
        if illustration_source(session, study) is not None:
            url = study_url(study.slug, "illustration.png")
        # The kinds of trial this participant meets (a mode factor between subjects: one of them).
        conditions = session.scalars(select(Stimulus.condition_id).join(Trial, Trial.stimulus_id == Stimulus.id)
                                     .where(Trial.participant_id == participant.id).distinct()).all()
        by_id = {cid: spec.mode for (cid, _), spec in zip(study.conditions, study.specs, strict=True)}
        modes = sorted({by_id[c] for c in conditions if c in by_id} or set(by_id.values()))
        return {"poster_url": url, "attempts": participant.comprehension_attempts, "modes": modes}
    return extra


@router.get("/study/{slug}/illustration.png", name="illustration")
async def illustration(slug: str, site: Site = Depends(get_site)) -> Response:
    """The instructions' picture: the frame of the study's first practice video (question version)
    where the robots' numbers can be read (``app.participant.illustration``)."""
    def find(session: Session) -> Any:
        return illustration_source(session, site.study(session, slug))

    found = await site.read(find)
    if found is None:
        raise NotFound(Msg.MEDIA_NOT_FOUND)
    video, token = found
    try:
        path = await run_in_threadpool(make_illustration, video,
                                       illustration_file(site.settings.data_dir, slug, token))
    except Exception:  # noqa: BLE001 - a picture that cannot be made is a missing picture
        log.exception("could not make the instructions picture of study %s from %s", slug, video)
        path = None
    if path is None:
        raise NotFound(Msg.MEDIA_NOT_FOUND)
    return FileResponse(path, media_type="image/png", headers={"Cache-Control": "public, max-age=3600"})


@router.get("/study/{slug}/instructions", name="instructions")
async def instructions_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    return await _show(request, site, slug, Stage.INSTRUCTIONS, "instructions.html",
                       _instructions_extra(site, request.cookies.get(COOKIE_NAME)))


@router.post("/study/{slug}/instructions")
async def instructions_submit(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    token, answers = await posted_answers(site, request, "q_")

    def run(session: Session) -> Any:
        study, participant = _participant(site, session, slug, token, site.now())
        if P.stage(session, study, participant) != Stage.INSTRUCTIONS:
            return stage_url(slug, P.stage(session, study, participant))
        wrong = P.check_comprehension(session, study, participant, answers, site.now())
        if not wrong:
            return stage_url(slug, Stage.TASK)
        context = _base(study, participant, site, token)
        context.update(_instructions_extra(site, token)(session, study, participant))
        context.update(wrong=wrong, given=answers)
        return context

    result = await site.write(run)
    if isinstance(result, str):
        return redirect(result)
    return site.render(request, "instructions.html", result, 422)


def _task_extra(session: Session, study: StudyContext, participant: Participant) -> dict:
    definition = study.definition
    config = {
        "state_url": api_url(study.slug, "state"), "trial_url": api_url(study.slug, "trial"),
        "trials_url": api_url(study.slug, "trials"), "next_url": study_url(study.slug, "next"),
        "seconds": study.seconds, "score": definition.score.model_dump(),
        "confidence": definition.confidence.model_dump(), "demos": definition.demos,
        "trials": study.scored_trials, "public_id": participant.public_id,
    }
    return {"config": config}


@router.get("/study/{slug}/task", name="task")
async def task_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    return await _show(request, site, slug, Stage.TASK, "task.html", _task_extra)


@router.get("/study/{slug}/next", name="next")
async def next_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    _, _, current = await site.read(_located(site, slug, request.cookies.get(COOKIE_NAME)))
    return redirect(stage_url(slug, current))


@router.get("/study/{slug}/questionnaire", name="questionnaire")
async def questionnaire_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    return await _show(request, site, slug, Stage.QUESTIONNAIRE, "questionnaire.html",
                       lambda s, st, p: {"given": {}, "error": None})


@router.post("/study/{slug}/questionnaire")
async def questionnaire_submit(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    token, answers = await posted_answers(site, request, "a_")

    def run(session: Session) -> Any:
        study, participant = _participant(site, session, slug, token, site.now())
        current = P.stage(session, study, participant)
        if current != Stage.QUESTIONNAIRE:
            return stage_url(slug, current)
        P.submit_questionnaire(session, study, participant, answers, site.now())
        return stage_url(slug, Stage.DONE)

    try:
        return redirect(await site.write(run))
    except Invalid as exc:
        message = exc.message

        def again(session: Session) -> Any:
            study, participant = _participant(site, session, slug, token)
            return {**_base(study, participant, site, token), "given": answers,
                    "error": message}
        return site.render(request, "questionnaire.html", await site.read(again), 422)


def _done_extra(session: Session, study: StudyContext, participant: Participant) -> dict:
    identity = participant.identity
    done = P.progress(session, study, participant)
    context: dict[str, Any] = {"code": participant.completion_code, "progress": done,
                               "mturk": None, "prolific_url": None}
    if participant.platform == "mturk" and identity is not None and identity.turk_submit_to:
        context["mturk"] = {"action": identity.turk_submit_to + "/mturk/externalSubmit",
                            "assignment_id": identity.assignment_id}
    code = study.definition.completion.prolific_code
    if participant.platform == "prolific" and code:
        context["prolific_url"] = f"https://app.prolific.com/submissions/complete?cc={code}"
    return context


@router.get("/study/{slug}/done", name="done")
async def done_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    return await _show(request, site, slug, Stage.DONE, "done.html", _done_extra)


@router.get("/study/{slug}/withdraw", name="withdraw")
async def withdraw_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    token = request.cookies.get(COOKIE_NAME)
    study, participant, current = await site.read(_located(site, slug, token))
    if current == Stage.WITHDRAWN:
        return redirect(stage_url(slug, Stage.WITHDRAWN))
    return site.render(request, "withdraw.html", _base(study, participant, site, token))


@router.post("/study/{slug}/withdraw")
async def withdraw_submit(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    form = await form_fields(request)
    token = check_csrf(site, request, form)

    def run(session: Session) -> None:
        study, participant = _participant(site, session, slug, token, allow_withdrawn=True)
        P.withdraw(session, study, participant, site.now())

    await site.write(run)
    return redirect(stage_url(slug, Stage.WITHDRAWN))


@router.get("/study/{slug}/withdrawn", name="withdrawn")
async def withdrawn_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    return await _show(request, site, slug, Stage.WITHDRAWN, "withdrawn.html",
                       lambda s, st, p: {"withdraw_url": None})
