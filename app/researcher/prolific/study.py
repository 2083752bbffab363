"""The Prolific study of a leaderid study: the draft's payload, its transitions, and where its id
is kept (``studies.prolific_study_id``), so that every later command needs only ``--study NAME``.

The payload's fields are those of "Create a draft study" (POST /api/v1/studies/,
https://docs.prolific.com/api-reference/studies): ``external_study_url`` carries Prolific's
``{{%PROLIFIC_PID%}}``, ``{{%STUDY_ID%}}`` and ``{{%SESSION_ID%}}`` placeholders, which the site
reads (``app.participant.entry``); ``prolific_id_option = "url_parameters"`` says the id comes in
the URL; the completion code is the study file's ``[completion] prolific_code`` -- the one the
site's end page sends the participant back with -- and asks Prolific to leave each submission for
manual review (``MANUALLY_REVIEW``), which ``leaderid prolific review`` / ``approve`` do;
``reward`` is in cents, ``estimated_completion_time`` in minutes; desktop only (the task needs a
keyboard's space bar).
"""

from __future__ import annotations

from typing import Any
from urllib.parse import urlsplit

from app.study.store import StudyContext

__all__ = ["TRANSITIONS", "default_places", "draft_payload", "participant_url"]

# The study transitions leaderid offers, as the API names them (POST /api/v1/studies/{id}/transition/).
TRANSITIONS = {"publish": "PUBLISH", "pause": "PAUSE", "resume": "START", "stop": "STOP"}
PLACEHOLDERS = "PROLIFIC_PID={{%PROLIFIC_PID%}}&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}"
LOCAL_HOSTS = ("localhost", "127.0.0.1")


def participant_url(public_url: str | None, slug: str) -> str:
    """The study link Prolific sends participants to, with its placeholders."""
    if not public_url:
        raise ValueError("LEADERID_PUBLIC_URL is not set: give the site's public address, e.g. "
                         "LEADERID_PUBLIC_URL=https://study.example.org (Prolific sends "
                         "participants to <that>/study/NAME)")
    parts = urlsplit(public_url)
    local = parts.hostname in LOCAL_HOSTS
    if parts.scheme not in ("https", "http") or not parts.hostname or (parts.scheme == "http" and not local):
        raise ValueError(f"LEADERID_PUBLIC_URL must be the site's https:// address, got {public_url!r}")
    if parts.query or parts.fragment:
        raise ValueError(f"LEADERID_PUBLIC_URL is the site's address alone (no ?query or #part), "
                         f"got {public_url!r}")
    return f"{public_url.rstrip('/')}/study/{slug}?{PLACEHOLDERS}"


def default_places(study: StudyContext) -> int | None:
    """Participants the study file asks for: per condition × conditions (between subjects), the
    total (within subjects: everyone sees every condition); None when the file sets no cap."""
    per = study.definition.assignment.participants_per_condition
    if per is None:
        return None
    return per if study.within else per * len(study.conditions)


def draft_payload(study: StudyContext, public_url: str | None, *, reward_cents: int, minutes: int,
                  places: int | None = None, max_minutes: int | None = None) -> dict[str, Any]:
    """The JSON of the draft study; a ValueError says which input is wrong and how to fix it."""
    if reward_cents < 1:
        raise ValueError(f"--reward is the payment per participant in cents (e.g. 450 for 4.50), "
                         f"at least 1; got {reward_cents}")
    if minutes < 1:
        raise ValueError(f"--minutes is the estimated completion time in whole minutes, at least 1; "
                         f"got {minutes}")
    code = study.definition.completion.prolific_code
    if not code:
        raise ValueError("the study file has no [completion] prolific_code: set it (e.g. "
                         "prolific_code = \"C1A2B3C4\") so the end page can send participants "
                         "back to Prolific with it, restart the site, then create the study")
    chosen = places if places is not None else default_places(study)
    if chosen is None:
        raise ValueError("the study file sets no participants_per_condition; give --places N")
    if chosen < 1:
        raise ValueError(f"--places must be at least 1, got {chosen}")
    payload: dict[str, Any] = {
        "name": study.title,
        "internal_name": f"leaderid {study.slug}",
        "description": study.definition.description,
        "external_study_url": participant_url(public_url, study.slug),
        "prolific_id_option": "url_parameters",
        "completion_codes": [{"code": code, "code_type": "COMPLETED",
                              "actions": [{"action": "MANUALLY_REVIEW"}]}],
        "total_available_places": chosen,
        "reward": reward_cents,
        "estimated_completion_time": minutes,
        "device_compatibility": ["desktop"],
    }
    if max_minutes is not None:
        if max_minutes < minutes:
            raise ValueError(f"--max-minutes ({max_minutes}) is less than --minutes ({minutes})")
        payload["maximum_allowed_time"] = max_minutes
    return payload
