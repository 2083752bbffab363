"""Stimulus files: question videos and posters for the participant's own condition, review videos
only after the participant has answered that trial. Served with HTTP range requests (browsers seek
in videos) and private, immutable cache headers (a file's token never changes its content)."""

from __future__ import annotations

import re

from fastapi import APIRouter, Depends, Request
from fastapi.responses import FileResponse
from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from app.models import Answer, Stimulus, Trial
from app.services import participants as P
from app.services.errors import Forbidden, Msg, NotFound, Unauthenticated
from app.web.site import COOKIE_NAME, Site, get_site

router = APIRouter()

FILE_NAME = re.compile(r"^([0-9a-f]{16})\.(webm|mp4|png)$")
MEDIA_TYPES = {"webm": "video/webm", "mp4": "video/mp4", "png": "image/png"}
CACHE = "private, max-age=604800, immutable"


@router.api_route("/study/{slug}/media/{name}", methods=["GET", "HEAD"], name="media")
async def media(slug: str, name: str, request: Request, site: Site = Depends(get_site)) -> FileResponse:
    match = FILE_NAME.match(name)
    if match is None:
        raise NotFound(Msg.MEDIA_NOT_FOUND)
    token, ext = match.groups()
    session_token = request.cookies.get(COOKIE_NAME)
    if not session_token:
        raise Unauthenticated(Msg.NO_SESSION)

    def run(session: Session):  # noqa: ANN202
        study = site.study(session, slug)
        participant = P.authenticate(session, study, session_token)
        stimulus = session.scalar(select(Stimulus).where(
            Stimulus.study_id == study.id, Stimulus.condition_id == participant.condition_id,
            or_(Stimulus.question_token == token, Stimulus.review_token == token,
                Stimulus.poster_token == token)))
        if stimulus is None:
            raise NotFound(Msg.MEDIA_NOT_FOUND)
        kind_ok = ext == "png" if token == stimulus.poster_token else ext in stimulus.formats
        if not kind_ok:
            raise NotFound(Msg.MEDIA_NOT_FOUND)
        if token == stimulus.review_token:
            answered = session.scalar(
                select(Answer.id).join(Trial, Trial.id == Answer.trial_id)
                .where(Trial.participant_id == participant.id, Trial.stimulus_id == stimulus.id)
                .limit(1))
            if answered is None:
                raise Forbidden(Msg.REVIEW_LOCKED)
        return study.media_dir / name

    path = await site.read(run)
    if not path.is_file():
        raise NotFound(Msg.MEDIA_NOT_FOUND)
    return FileResponse(path, media_type=MEDIA_TYPES[ext],
                        headers={"Cache-Control": CACHE, "X-Content-Type-Options": "nosniff"})
