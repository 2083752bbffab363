"""Stimulus files, served with HTTP range requests (browsers seek in videos) and private, immutable
cache headers (a file's token never changes its content).

A participant's browser never sees a stimulus file's own name: each file is known to each
participant by an alias of their own (``app.security.media_alias``, derived from their trial's
random token), so names cannot be compared between participants to pass answers on. Every media URL
is signed for one participant session (``app.participant.urls.media_url``): the signature covers the alias,
an expiry and the hash of the participant's session cookie, so a URL works only in the browser it
was issued to. The server issues a question video's and poster's URL with the
participant's own trial, and a review video's URL only in the response that stored the answer, so
the review is served only to the participant who answered that trial. Checking the signature needs
no database, which keeps video seeking cheap.
"""

from __future__ import annotations

import re

from fastapi import APIRouter, Depends, Request
from fastapi.responses import FileResponse
from sqlalchemy.orm import Session

from app.errors import Forbidden, Msg, NotFound, Unauthenticated
from app.security import media_etag, media_file_token, verify_media_signature
from app.study.store import StudyContext
from app.web.site import COOKIE_NAME, Site, get_site

router = APIRouter()

FILE_NAME = re.compile(r"^([0-9a-f]{32})\.(webm|mp4|png)$")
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
    alias, ext = FILE_NAME.match(name).groups()
    path = study.media_dir / f"{media_file_token(site.secret, slug, alias)}.{ext}"
    if not path.is_file():
        raise NotFound(Msg.MEDIA_NOT_FOUND)
    stat = path.stat()
    # The ETag is the participant's own too (Starlette's would be the same for everyone who gets
    # that file, and so name it).
    etag = media_etag(site.secret, slug, name, stat.st_mtime_ns, stat.st_size)
    response = FileResponse(path, media_type=MEDIA_TYPES[ext], stat_result=stat,
                            headers={"Cache-Control": CACHE, "ETag": f'"{etag}"'})
    # No Last-Modified: a set renders its catch videos last, so the files' times would tell a
    # catch trial from a scored one (the participant's own ETag is the validator).
    del response.headers["last-modified"]
    return response
