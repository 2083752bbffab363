"""The participant's pages (server-rendered): entry, consent, instructions, task, questionnaire, end.

The server keeps each participant's step; opening any page of a study redirects to the step the
participant is at, so reloads and returns resume where they left off.
"""

from __future__ import annotations

import logging
from typing import Any
from urllib.parse import urlencode

from fastapi import APIRouter, Depends, Request
from fastapi.responses import FileResponse, RedirectResponse
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response

from app.errors import Forbidden, Invalid, Msg, NotFound, StudyFull
from app.participant import journey as P
from app.participant.entry import MTURK_KEYS, PROLIFIC_KEYS, parse_entry
from app.participant.illustration import illustration_file, illustration_source, make_illustration
from app.participant.journey import Stage
from app.participant.urls import api_url, media_url, stage_url, study_url
from app.security import (
    csrf_for_session,
    csrf_for_start,
    verify_csrf_for_session,
    verify_csrf_for_start,
)
from app.storage.models import Participant, Stimulus, Trial
from app.study.store import StudyContext
from app.web.limits import TooManyEntries, address_key
from app.web.site import COOKIE_NAME, Site, get_site

router = APIRouter()
log = logging.getLogger("leaderid.web")


def _redirect(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


def _base(study: StudyContext, participant: Participant | None, site: Site,
          token: str | None) -> dict[str, Any]:
    return {
        "study": study, "definition": study.definition, "participant": participant,
        "csrf_token": csrf_for_session(site.secret, token) if token else "",
        "withdraw_url": study_url(study.slug, "withdraw") if participant is not None else None,
    }


def _page_for(site: Site, request: Request, slug: str, wanted: str, extra=None) -> Any:
    """Common path of a stage page: the participant, or a redirect to the step they are at."""
    token = request.cookies.get(COOKIE_NAME)

    def load(session: Session) -> Any:
        study = site.study(session, slug)
        participant = P.authenticate(session, study, token, site.now(), allow_withdrawn=True)
        current = P.stage(session, study, participant)
        if current != wanted:
            return stage_url(slug, current)
        context = _base(study, participant, site, token)
        if extra is not None:
            context.update(extra(session, study, participant))
        return context
    return load


# Added to the redirect that follows a new session cookie: a page that then arrives without the
# cookie knows that the browser refused it (Safari before 18.4 or a "block all cookies" setting
# inside MTurk's cross-site frame), and says so instead of "no session".
NEW_SESSION_MARK = "new"
_ENTRY_PARAMS = MTURK_KEYS + PROLIFIC_KEYS


def _entry_ids(query) -> dict[str, str]:  # noqa: ANN001
    """The platform ids of an entry link (what lets a new tab resume the same session)."""
    return {k: v for k, v in query.items() if k in _ENTRY_PARAMS}


def _after_new_cookie(url: str, entry_query=None) -> str:  # noqa: ANN001
    return f"{url}?{urlencode({NEW_SESSION_MARK: '1', **_entry_ids(entry_query or {})})}"


def _cookies_blocked(request: Request, site: Site, slug: str) -> Response:
    kept = _entry_ids(request.query_params)
    reopen = study_url(slug) + (f"?{urlencode(kept)}" if kept else "")
    log.info("a new session's cookie did not come back (cookies blocked) on %s", request.url.path)
    return site.render(request, "cookies.html", {"participant": None, "reopen_url": reopen,
                                                 "resumes": bool(kept)}, 403)


async def _show(request: Request, site: Site, slug: str, wanted: str, template: str,
                extra=None) -> Response:
    if request.cookies.get(COOKIE_NAME) is None and request.query_params.get(NEW_SESSION_MARK) == "1":
        return _cookies_blocked(request, site, slug)
    result = await site.write(_page_for(site, request, slug, wanted, extra))
    if isinstance(result, str):
        return _redirect(result)
    return site.render(request, template, result)


async def _form(request: Request) -> dict[str, str]:
    form = await request.form()
    return {k: v for k, v in form.items() if isinstance(v, str)}


def _check_csrf(site: Site, request: Request, form: dict[str, str]) -> str:
    token = request.cookies.get(COOKIE_NAME)
    if not token:
        raise Forbidden(Msg.NO_SESSION)
    if not verify_csrf_for_session(site.secret, token, form.get("csrf_token")):
        raise Forbidden(Msg.BAD_CSRF)
    return token


def _limit_new_session(site: Site, request: Request) -> None:
    key = address_key(request.client.host if request.client else None)
    if not site.entry_limiter.allow(key):
        minutes = max(1, round(site.entry_limiter.retry_after(key) / 60))
        log.warning("refused a new session from %s: over %d per %.0f s", key,
                    site.entry_limiter.limit, site.entry_limiter.window_s)
        raise TooManyEntries(f"Too many new sessions were started from your network address; "
                             f"please open the study link again in about {minutes} minutes.")


@router.get("/study/{slug}", name="entry")
async def entry(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    settings = site.settings
    params = parse_entry(dict(request.query_params), allowed_turk_hosts=settings.turk_submit_hosts,
                         development=settings.is_development)
    cookie = request.cookies.get(COOKIE_NAME)

    def run(session: Session) -> tuple[StudyContext, P.Entry, str | None]:
        study = site.study(session, slug)
        now = site.now()
        outcome = P.enter(session, study, params, cookie, now)
        if outcome.participant is not None and outcome.participant.created_at == now:
            _limit_new_session(site, request)  # a newcomer: undone (rolled back) if over the limit
        current = P.stage(session, study, outcome.participant) if outcome.participant else None
        return study, outcome, current

    study, outcome, current = await site.write(run)
    context = {"study": study, "definition": study.definition, "participant": None}
    if outcome.kind == "preview":
        return site.render(request, "preview.html", context)
    if outcome.kind == "refused":
        return site.render(request, "message.html", {**context, "heading": "Thank you",
                           "message": Msg.REPEAT_WORKER, "platform": params.platform}, 403)
    if outcome.kind == "other_attempt":
        log.warning("refused to resume a known %s worker with another %s and no session cookie",
                    params.platform, "assignment" if params.platform == "mturk" else "session id")
        message = (Msg.OTHER_ATTEMPT_MTURK if params.platform == "mturk"
                   else Msg.OTHER_ATTEMPT_PROLIFIC)
        return site.render(request, "message.html", {**context, "heading": "Session already open",
                           "message": message, "platform": None}, 409)
    if outcome.kind in ("full", "closed"):
        message = Msg.STUDY_FULL if outcome.kind == "full" else Msg.STUDY_CLOSED
        return site.render(request, "message.html", {**context, "heading": "Study not open",
                           "message": message, "platform": params.platform}, 409)
    if outcome.kind == "start":
        return site.render(request, "welcome.html",
                           {**context, "start_token": csrf_for_start(site.secret, slug),
                            "start_url": study_url(slug, "start")})
    if outcome.session_token:
        response = _redirect(_after_new_cookie(stage_url(slug, current), request.query_params))
        site.set_session_cookie(request, response, slug, outcome.session_token)
        return response
    return _redirect(stage_url(slug, current))


@router.post("/study/{slug}/start", name="start")
async def start(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    form = await _form(request)
    if not verify_csrf_for_start(site.secret, slug, form.get("start_token")):
        raise Forbidden(Msg.BAD_CSRF)
    cookie = request.cookies.get(COOKIE_NAME)

    def run(session: Session) -> str | None:
        study = site.study(session, slug)
        if P.find_participant(session, study, cookie) is not None:
            return None  # pressed Start twice: keep the session already made
        _limit_new_session(site, request)
        _, token = P.start_direct(session, study, site.now())
        return token

    token = await site.write(run)
    if not token:
        return _redirect(study_url(slug, "consent"))
    response = _redirect(_after_new_cookie(study_url(slug, "consent")))
    site.set_session_cookie(request, response, slug, token)
    return response


@router.get("/study/{slug}/consent", name="consent")
async def consent_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    return await _show(request, site, slug, Stage.CONSENT, "consent.html")


@router.post("/study/{slug}/consent")
async def consent_submit(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    form = await _form(request)
    token = _check_csrf(site, request, form)
    decision = form.get("decision")
    if decision not in ("agree", "decline"):
        raise Invalid("Please choose whether you agree to take part.")

    def run(session: Session) -> tuple[StudyContext, str, str | None]:
        study = site.study(session, slug)
        participant = P.authenticate(session, study, token, site.now())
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
    return _redirect(stage_url(slug, outcome))


def _instructions_extra(site: Site, token: str | None):  # noqa: ANN202
    def extra(session: Session, study: StudyContext, participant: Participant) -> dict:
        first = session.execute(
            select(Trial.token, Stimulus.poster_token).join(Stimulus, Trial.stimulus_id == Stimulus.id)
            .where(Trial.participant_id == participant.id).order_by(Trial.position).limit(1)).first()
        url = (media_url(study.slug, first.token, "poster", first.poster_token, "png", site.secret,
                         token) if first and token else None)
        if illustration_source(session, study) is not None:
            url = study_url(study.slug, "illustration.png")
        return {"poster_url": url, "attempts": participant.comprehension_attempts}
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
    form = await _form(request)
    token = _check_csrf(site, request, form)
    answers = {k.removeprefix("q_"): v for k, v in form.items() if k.startswith("q_")}

    def run(session: Session) -> Any:
        study = site.study(session, slug)
        participant = P.authenticate(session, study, token, site.now())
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
        return _redirect(result)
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
    token = request.cookies.get(COOKIE_NAME)

    def run(session: Session) -> str:
        study = site.study(session, slug)
        participant = P.authenticate(session, study, token, allow_withdrawn=True)
        return stage_url(slug, P.stage(session, study, participant))
    return _redirect(await site.read(run))


@router.get("/study/{slug}/questionnaire", name="questionnaire")
async def questionnaire_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    return await _show(request, site, slug, Stage.QUESTIONNAIRE, "questionnaire.html",
                       lambda s, st, p: {"given": {}, "error": None})


@router.post("/study/{slug}/questionnaire")
async def questionnaire_submit(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    form = await _form(request)
    token = _check_csrf(site, request, form)
    answers = {k.removeprefix("a_"): v for k, v in form.items() if k.startswith("a_")}

    def run(session: Session) -> Any:
        study = site.study(session, slug)
        participant = P.authenticate(session, study, token, site.now())
        current = P.stage(session, study, participant)
        if current != Stage.QUESTIONNAIRE:
            return stage_url(slug, current)
        P.submit_questionnaire(session, study, participant, answers, site.now())
        return stage_url(slug, Stage.DONE)

    try:
        return _redirect(await site.write(run))
    except Invalid as exc:
        message = exc.message

        def again(session: Session) -> Any:
            study = site.study(session, slug)
            participant = P.authenticate(session, study, token)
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

    def run(session: Session) -> Any:
        study = site.study(session, slug)
        participant = P.authenticate(session, study, token, allow_withdrawn=True)
        if P.stage(session, study, participant) == Stage.WITHDRAWN:
            return stage_url(slug, Stage.WITHDRAWN)
        return _base(study, participant, site, token)

    result = await site.read(run)
    if isinstance(result, str):
        return _redirect(result)
    return site.render(request, "withdraw.html", result)


@router.post("/study/{slug}/withdraw")
async def withdraw_submit(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    form = await _form(request)
    token = _check_csrf(site, request, form)

    def run(session: Session) -> None:
        study = site.study(session, slug)
        participant = P.authenticate(session, study, token, allow_withdrawn=True)
        P.withdraw(session, study, participant, site.now())

    await site.write(run)
    return _redirect(stage_url(slug, Stage.WITHDRAWN))


@router.get("/study/{slug}/withdrawn", name="withdrawn")
async def withdrawn_page(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    return await _show(request, site, slug, Stage.WITHDRAWN, "withdrawn.html",
                       lambda s, st, p: {"withdraw_url": None})

