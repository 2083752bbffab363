"""URLs of the participant side, in one place."""

from __future__ import annotations

from app.participant.journey import Stage
from app.security import media_alias, media_expiry, media_signature

STAGE_PAGES = {
    Stage.CONSENT: "consent",
    Stage.INSTRUCTIONS: "instructions",
    Stage.TASK: "task",
    Stage.QUESTIONNAIRE: "questionnaire",
    Stage.DONE: "done",
    Stage.WITHDRAWN: "withdrawn",
}


def study_url(slug: str, page: str = "") -> str:
    return f"/study/{slug}/{page}" if page else f"/study/{slug}"


def stage_url(slug: str, stage: str) -> str:
    return study_url(slug, STAGE_PAGES[stage])


def media_url(slug: str, trial_token: str, kind: str, file_token: str, ext: str, secret: str,
              session_token: str) -> str:
    """A stimulus file's URL for one participant: named by that participant's own alias of the
    file (``kind`` is question, review or poster of the trial ``trial_token``) and signed for their
    session (see app.participant.media)."""
    name = f"{media_alias(secret, slug, trial_token, kind, file_token)}.{ext}"
    expiry = media_expiry()
    signature = media_signature(secret, slug, name, expiry, session_token)
    return f"/study/{slug}/media/{name}?e={expiry}&s={signature}"


def api_url(slug: str, path: str) -> str:
    return f"/study/{slug}/api/{path}"
