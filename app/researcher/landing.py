"""The researcher's landing page, behind a sign-in with the researcher token from the settings.

A sign-in is a row of ``researcher_sessions``: the cookie (HttpOnly, SameSite=Strict, path
/researcher) holds a random token, the row its hash, the fingerprint of the researcher token it
was made with, and its expiry (12 h). Signing out deletes the row, and changing
LEADERID_RESEARCHER_TOKEN invalidates every sign-in made with the old token at once. The sign-in
form carries a time-stamped CSRF token, the sign-out form one bound to the sign-in itself. Wrong
tokens are limited per network address (``LEADERID_SIGN_IN_LIMIT`` per
``LEADERID_SIGN_IN_WINDOW_S``, 10 per 15 minutes): a refused address gets 429 whatever it sends.
Outside development the token must be set explicitly and be at least 32 characters long.
"""

from __future__ import annotations

import hmac
import logging
from datetime import timedelta

from fastapi import APIRouter, Depends, Request
from fastapi.responses import RedirectResponse
from sqlalchemy import delete, select
from sqlalchemy.orm import Session
from starlette.responses import Response

from app.errors import Forbidden, Msg
from app.researcher.counts import study_counts
from app.security import (
    csrf_for_session,
    csrf_for_start,
    hash_token,
    new_session_token,
    same,
    token_fingerprint,
    verify_csrf_for_start,
)
from app.storage.models import ResearcherSession, Study
from app.web.limits import TooManyEntries, address_key
from app.web.site import Site, get_site

router = APIRouter(prefix="/researcher")
log = logging.getLogger("leaderid.web")

COOKIE = "leaderid_researcher"
MAX_AGE_S = 12 * 3600
FORM_SCOPE = "researcher-sign-in"


def _fingerprint(site: Site) -> str:
    return token_fingerprint(site.secret, site.settings.researcher_secret())


def _sign_out_token(site: Site, cookie: str) -> str:
    return csrf_for_session(site.secret, "researcher:" + cookie)


async def researcher_cookie(site: Site, request: Request) -> str | None:
    """The researcher cookie if it names a live sign-in made with the current token, else None."""
    value = request.cookies.get(COOKIE, "")
    if not value or len(value) > 128:
        return None
    fingerprint = _fingerprint(site)

    def run(session: Session) -> bool:
        row = session.scalar(select(ResearcherSession).where(
            ResearcherSession.token_hash == hash_token(value)))
        return (row is not None and same(row.token_fingerprint, fingerprint)
                and row.expires_at > site.now())
    return value if await site.read(run) else None


async def signed_in(site: Site, request: Request) -> bool:
    return await researcher_cookie(site, request) is not None


def help_text(site: Site, base: str) -> str:
    """How to reach and sign in to the researcher page (printed by ``leaderid serve``)."""
    settings = site.settings
    if settings.researcher_token is not None:
        how = "sign in with the token in LEADERID_RESEARCHER_TOKEN"
    else:
        token = settings.researcher_secret()  # generated on first start, kept in the data folder
        how = (f"sign in with the development token {token} (kept in "
               f"{(settings.data_dir / 'researcher_token').resolve()}; set "
               f"LEADERID_RESEARCHER_TOKEN to choose your own)")
    return f"Researcher page  : {base}/researcher\n                   {how}"


def _redirect(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


@router.get("", name="researcher_home")
async def home(request: Request, site: Site = Depends(get_site)) -> Response:
    cookie = await researcher_cookie(site, request)
    if cookie is None:
        return _redirect("/researcher/sign-in")

    def run(session: Session) -> list:
        now = site.now()
        slugs = session.scalars(select(Study.slug).order_by(Study.slug)).all()
        return [study_counts(session, site.study(session, slug), now) for slug in slugs]

    studies = await site.read(run)
    return site.render(request, "researcher/home.html", {
        "studies": studies, "study": None, "participant": None,
        "sign_out_token": _sign_out_token(site, cookie)})


@router.get("/sign-in", name="researcher_sign_in")
async def sign_in_page(request: Request, site: Site = Depends(get_site)) -> Response:
    return site.render(request, "researcher/sign_in.html", {
        "study": None, "participant": None, "error": None,
        "form_token": csrf_for_start(site.secret, FORM_SCOPE)})


def _refuse_if_throttled(site: Site, key: str) -> None:
    wait = site.sign_in_limiter.retry_after(key)
    if wait > 0:
        minutes = max(1, round(wait / 60))
        raise TooManyEntries(f"Too many wrong researcher tokens were sent from your network "
                             f"address; sign-in is closed to it for about {minutes} minutes.")


@router.post("/sign-in")
async def sign_in(request: Request, site: Site = Depends(get_site)) -> Response:
    key = address_key(request.client.host if request.client else None)
    _refuse_if_throttled(site, key)
    form = await request.form()
    if not verify_csrf_for_start(site.secret, FORM_SCOPE, str(form.get("form_token", ""))):
        raise Forbidden(Msg.BAD_CSRF)
    given = str(form.get("token", ""))
    if not hmac.compare_digest(given.encode("utf-8", "surrogatepass"),
                               site.settings.researcher_secret().encode()):
        site.sign_in_limiter.allow(key)  # counts the failure
        log.warning("wrong researcher token from %s", key)
        return site.render(request, "researcher/sign_in.html", {
            "study": None, "participant": None, "error": "That token is not right.",
            "form_token": csrf_for_start(site.secret, FORM_SCOPE)}, 401)
    token = new_session_token()
    fingerprint = _fingerprint(site)

    def run(session: Session) -> None:
        now = site.now()
        session.execute(delete(ResearcherSession).where(ResearcherSession.expires_at <= now))
        session.add(ResearcherSession(token_hash=hash_token(token), token_fingerprint=fingerprint,
                                      created_at=now, expires_at=now + timedelta(seconds=MAX_AGE_S)))

    await site.write(run)
    response = _redirect("/researcher")
    response.set_cookie(COOKIE, token, max_age=MAX_AGE_S, path="/researcher", httponly=True,
                        samesite="strict", secure=site.cookie_secure(request))
    return response


@router.post("/sign-out")
async def sign_out(request: Request, site: Site = Depends(get_site)) -> Response:
    form = await request.form()
    cookie = await researcher_cookie(site, request)
    if cookie is None:
        # Nothing to sign out of (and a cookie this request did not bring is left alone).
        return _redirect("/researcher/sign-in")
    if not same(_sign_out_token(site, cookie), str(form.get("form_token", ""))):
        raise Forbidden(Msg.BAD_CSRF)

    def run(session: Session) -> None:
        session.execute(delete(ResearcherSession).where(
            ResearcherSession.token_hash == hash_token(cookie)))

    await site.write(run)
    response = _redirect("/researcher/sign-in")
    response.delete_cookie(COOKIE, path="/researcher", httponly=True, samesite="strict",
                           secure=site.cookie_secure(request))
    return response
