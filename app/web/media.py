"""Stimulus files, served with HTTP range requests (browsers seek in videos) and private, immutable
cache headers (a file's token never changes its content).

Every media URL is signed for one participant session (``app.web.urls.media_url``): the signature
covers the file name, an expiry and the hash of the participant's session cookie, so a URL works
only in the browser it was issued to. The server issues a question video's and poster's URL with the
participant's own trial, and a review video's URL only in the response that stored the answer, so
the review is served only to the participant who answered that trial. Checking the signature needs
no database, which keeps video seeking cheap.
"""

from __future__ import annotations

import re

from fastapi import APIRouter, Depends, Request
from fastapi.responses import FileResponse
from sqlalchemy.orm import Session

from app.security import verify_media_signature
from app.services.errors import Forbidden, Msg, NotFound, Unauthenticated
from app.services.studies import StudyContext
from app.web.site import COOKIE_NAME, Site, get_site

router = APIRouter()

FILE_NAME = re.compile(r"^([0-9a-f]{16})\.(webm|mp4|png)$")
MEDIA_TYPES = {"webm": "video/webm", "mp4": "video/mp4", "png": "image/png"}
CACHE = "private, max-age=21600, immutable"


async def _study(site: Site, slug: str) -> StudyContext:
    cached = site.registry.peek(slug)
    if cached is not None:
        return cached

    def load(session: Session) -> StudyContext:
        return site.study(session, slug)
    return await site.read(load)


@router.api_route("/study/{slug}/media/{name}", methods=["GET", "HEAD"], name="media")
async def media(slug: str, name: str, request: Request, e: str | None = None, s: str | None = None,
                site: Site = Depends(get_site)) -> FileResponse:
    if FILE_NAME.match(name) is None:
        raise NotFound(Msg.MEDIA_NOT_FOUND)
    session_token = request.cookies.get(COOKIE_NAME)
    if not session_token:
        raise Unauthenticated(Msg.NO_SESSION)
    if not verify_media_signature(site.secret, slug, name, e, s, session_token):
        raise Forbidden(Msg.MEDIA_FORBIDDEN)
    study = await _study(site, slug)
    path = study.media_dir / name
    if not path.is_file():
        raise NotFound(Msg.MEDIA_NOT_FOUND)
    return FileResponse(path, media_type=MEDIA_TYPES[name.rsplit(".", 1)[1]],
                        headers={"Cache-Control": CACHE})
