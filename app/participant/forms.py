"""What the participant's pages do with a posted form: read its fields, check its CSRF token, and
answer with a 303 redirect."""

from __future__ import annotations

from fastapi import Request
from fastapi.responses import RedirectResponse

from app.errors import Forbidden, Msg
from app.security import verify_csrf_for_session
from app.web.site import COOKIE_NAME, Site

__all__ = ["check_csrf", "form_fields", "posted_answers", "redirect"]


def redirect(url: str) -> RedirectResponse:
    """See ``url`` (303): the answer to a form, or to a page that is not the participant's step."""
    return RedirectResponse(url, status_code=303)


async def form_fields(request: Request) -> dict[str, str]:
    """The posted form's text fields (files are no field of any participant form)."""
    form = await request.form()
    return {k: v for k, v in form.items() if isinstance(v, str)}


def check_csrf(site: Site, request: Request, form: dict[str, str]) -> str:
    """The session token of the participant who posted ``form``, once its CSRF token is checked."""
    token = request.cookies.get(COOKIE_NAME)
    if not token:
        raise Forbidden(Msg.NO_SESSION)
    if not verify_csrf_for_session(site.secret, token, form.get("csrf_token")):
        raise Forbidden(Msg.BAD_CSRF)
    return token


async def posted_answers(site: Site, request: Request, prefix: str) -> tuple[str, dict[str, str]]:
    """The poster's session token (CSRF checked) and the form's answers, the fields named
    ``<prefix><key>``, by key."""
    form = await form_fields(request)
    token = check_csrf(site, request, form)
    return token, {k.removeprefix(prefix): v for k, v in form.items() if k.startswith(prefix)}
