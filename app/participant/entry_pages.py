"""The way into a study: the entry link (MTurk, Prolific, direct), the Start button of a direct
link, and the page that says the browser refused the new session's cookie."""

from __future__ import annotations

import logging
from urllib.parse import urlencode

from fastapi import APIRouter, Depends, Request
from sqlalchemy.orm import Session
from starlette.responses import Response

from app.errors import Forbidden, Msg
from app.participant import journey as P
from app.participant.entry import MTURK_KEYS, PROLIFIC_KEYS, parse_entry
from app.participant.forms import form_fields, redirect
from app.participant.urls import stage_url, study_url
from app.security import csrf_for_start, verify_csrf_for_start
from app.study.store import StudyContext
from app.web.limits import TooManyEntries, address_key
from app.web.site import COOKIE_NAME, Site, get_site

__all__ = ["NEW_SESSION_MARK", "cookie_refused", "cookies_blocked", "router"]

router = APIRouter()
log = logging.getLogger("leaderid.web")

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


def cookie_refused(request: Request) -> bool:
    """Whether this request follows a new session's cookie that the browser did not keep."""
    return (request.cookies.get(COOKIE_NAME) is None
            and request.query_params.get(NEW_SESSION_MARK) == "1")


def cookies_blocked(request: Request, site: Site, slug: str) -> Response:
    """The page that says the cookie was refused, with a link that resumes in a new tab."""
    kept = _entry_ids(request.query_params)
    reopen = study_url(slug) + (f"?{urlencode(kept)}" if kept else "")
    log.info("a new session's cookie did not come back (cookies blocked) on %s", request.url.path)
    return site.render(request, "cookies.html", {"participant": None, "reopen_url": reopen,
                                                 "resumes": bool(kept)}, 403)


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
    context = {"study": study, "definition": study.definition, "participant": None,
               "modes": sorted({spec.mode for spec in study.specs})}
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
        response = redirect(_after_new_cookie(stage_url(slug, current), request.query_params))
        site.set_session_cookie(request, response, slug, outcome.session_token)
        return response
    return redirect(stage_url(slug, current))


@router.post("/study/{slug}/start", name="start")
async def start(slug: str, request: Request, site: Site = Depends(get_site)) -> Response:
    form = await form_fields(request)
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
        return redirect(study_url(slug, "consent"))
    response = redirect(_after_new_cookie(study_url(slug, "consent")))
    site.set_session_cookie(request, response, slug, token)
    return response
