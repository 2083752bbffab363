"""The researcher's landing page, behind a sign-in with the researcher token from the settings.

The sign-in cookie is an HMAC-signed, time-stamped value (HttpOnly, SameSite=Strict, path
/researcher); the sign-in form carries a time-stamped CSRF token. Outside development the token must
be set explicitly (LEADERID_RESEARCHER_TOKEN).
"""

from __future__ import annotations

import hashlib
import hmac
import time

from fastapi import APIRouter, Depends, Request
from fastapi.responses import RedirectResponse
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.responses import Response

from app.models import Study
from app.security import csrf_for_start, same, verify_csrf_for_start
from app.services.errors import Forbidden, Msg
from app.services.monitor import study_counts
from app.web.site import Site, get_site

router = APIRouter(prefix="/researcher")

COOKIE = "leaderid_researcher"
MAX_AGE_S = 12 * 3600
FORM_SCOPE = "researcher-sign-in"


def _signature(site: Site, stamp: str) -> str:
    return hmac.new(site.secret.encode(), f"researcher:{stamp}".encode(), hashlib.sha256).hexdigest()


def signed_in(site: Site, request: Request) -> bool:
    value = request.cookies.get(COOKIE, "")
    stamp, _, mac = value.partition(".")
    if not (stamp.isascii() and stamp.isdigit()) or not 0 <= time.time() - int(stamp) <= MAX_AGE_S:
        return False
    return same(_signature(site, stamp), mac)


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
    if not signed_in(site, request):
        return _redirect("/researcher/sign-in")

    def run(session: Session) -> list:
        now = site.now()
        slugs = session.scalars(select(Study.slug).order_by(Study.slug)).all()
        return [study_counts(session, site.study(session, slug), now) for slug in slugs]

    studies = await site.read(run)
    return site.render(request, "researcher/home.html", {
        "studies": studies, "study": None, "participant": None,
        "sign_out_token": csrf_for_start(site.secret, FORM_SCOPE)})


@router.get("/sign-in", name="researcher_sign_in")
async def sign_in_page(request: Request, site: Site = Depends(get_site)) -> Response:
    return site.render(request, "researcher/sign_in.html", {
        "study": None, "participant": None, "error": None,
        "form_token": csrf_for_start(site.secret, FORM_SCOPE)})


@router.post("/sign-in")
async def sign_in(request: Request, site: Site = Depends(get_site)) -> Response:
    form = await request.form()
    if not verify_csrf_for_start(site.secret, FORM_SCOPE, str(form.get("form_token", ""))):
        raise Forbidden(Msg.BAD_CSRF)
    given = str(form.get("token", ""))
    if not hmac.compare_digest(given.encode(), site.settings.researcher_secret().encode()):
        return site.render(request, "researcher/sign_in.html", {
            "study": None, "participant": None, "error": "That token is not right.",
            "form_token": csrf_for_start(site.secret, FORM_SCOPE)}, 401)
    stamp = str(int(time.time()))
    response = _redirect("/researcher")
    response.set_cookie(COOKIE, f"{stamp}.{_signature(site, stamp)}", max_age=MAX_AGE_S,
                        path="/researcher", httponly=True, samesite="strict",
                        secure=site.cookie_secure(request))
    return response


@router.post("/sign-out")
async def sign_out(request: Request, site: Site = Depends(get_site)) -> Response:
    form = await request.form()
    if not verify_csrf_for_start(site.secret, FORM_SCOPE, str(form.get("form_token", ""))):
        raise Forbidden(Msg.BAD_CSRF)
    response = _redirect("/researcher/sign-in")
    response.delete_cookie(COOKIE, path="/researcher")
    return response
