"""Reading the entry link: MTurk (with its preview), Prolific, or a direct link.

MTurk appends ``assignmentId``, ``hitId``, ``workerId`` and ``turkSubmitTo``; while a worker only
previews the HIT ``assignmentId`` is ``ASSIGNMENT_ID_NOT_AVAILABLE`` and nothing may be stored.
Prolific appends ``PROLIFIC_PID``, ``STUDY_ID`` and ``SESSION_ID``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

from app.errors import Invalid

__all__ = ["EntryParams", "PREVIEW_ASSIGNMENT", "parse_entry", "submit_hosts"]

PREVIEW_ASSIGNMENT = "ASSIGNMENT_ID_NOT_AVAILABLE"
ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,128}$")
MTURK_KEYS = ("assignmentId", "hitId", "workerId", "turkSubmitTo")
PROLIFIC_KEYS = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")


@dataclass(frozen=True)
class EntryParams:
    platform: str                      # "mturk" | "prolific" | "direct"
    mode: str                          # "live" | "sandbox" | "direct"
    preview: bool = False
    worker_id: str | None = None
    assignment_id: str | None = None
    hit_id: str | None = None
    turk_submit_to: str | None = None
    prolific_study_id: str | None = None
    prolific_session_id: str | None = None

    @property
    def identified(self) -> bool:
        return self.worker_id is not None


def _id(query: Mapping[str, str], key: str, what: str, required: bool) -> str | None:
    value = query.get(key)
    if value is None or value == "":
        if required:
            raise Invalid(f"The study link is missing {key} ({what}); open the study again from the "
                          f"platform's page.")
        return None
    if not ID_PATTERN.match(value):
        raise Invalid(f"The study link has an invalid {key} ({what}): it may contain only letters, "
                      f"digits, '-' and '_' (at most 128).")
    return value


# turkSubmitTo as MTurk sends it: a scheme, a host name and nothing else (a trailing slash at most).
# Anything more (userinfo, a backslash, a path, a query, spaces or control characters) is refused
# before any URL parser sees it: parsers disagree about such strings (``https://evil\\@www.mturk.com``
# is www.mturk.com to Python and evil to a browser).
SUBMIT_URL = re.compile(r"^(https?)://([A-Za-z0-9.-]{1,253})(?::([0-9]{1,5}))?/?$")
# Development also accepts a completion form posted to this machine (a local test page).
DEV_SUBMIT_HOSTS = ("localhost", "127.0.0.1")


def submit_hosts(allowed_hosts: list[str], development: bool) -> list[str]:
    """The hosts a completion form may be posted to (also the CSP's ``form-action``)."""
    hosts = [h.lower() for h in allowed_hosts]
    return hosts + [h for h in DEV_SUBMIT_HOSTS if h not in hosts] if development else hosts


def _submit_url(value: str | None, allowed_hosts: list[str], development: bool) -> tuple[str, str]:
    if not value:
        raise Invalid("The study link is missing turkSubmitTo; open the HIT again from MTurk.")
    found = SUBMIT_URL.match(value)
    if found is None:
        raise Invalid("The study link has an invalid turkSubmitTo; it must be the MTurk address "
                      "alone (e.g. https://www.mturk.com).")
    scheme, host, port = found.group(1), found.group(2).lower(), found.group(3)
    hosts = submit_hosts(allowed_hosts, development)
    local = development and host in DEV_SUBMIT_HOSTS
    if host not in hosts or (not local and (scheme != "https" or port is not None)):
        raise Invalid(f"The study link's turkSubmitTo ({scheme}://{host}"
                      f"{':' + port if port else ''}) is not an MTurk address; accepted: "
                      f"{', '.join('https://' + h for h in allowed_hosts)}.")
    mode = "sandbox" if "sandbox" in host else "live"
    return f"{scheme}://{host}{':' + port if port else ''}", mode


def parse_entry(query: Mapping[str, str], *, allowed_turk_hosts: list[str],
                development: bool) -> EntryParams:
    """The platform and ids in an entry URL's query; ``Invalid`` names what is malformed."""
    if any(k in query for k in MTURK_KEYS):
        assignment = query.get("assignmentId", "")
        if assignment == PREVIEW_ASSIGNMENT:
            return EntryParams(platform="mturk", mode="preview", preview=True)
        assignment_id = _id(query, "assignmentId", "MTurk assignment", True)
        hit_id = _id(query, "hitId", "MTurk HIT", True)
        worker_id = _id(query, "workerId", "MTurk worker", True)
        submit, mode = _submit_url(query.get("turkSubmitTo"), allowed_turk_hosts, development)
        return EntryParams(platform="mturk", mode=mode, worker_id=worker_id,
                           assignment_id=assignment_id, hit_id=hit_id, turk_submit_to=submit)
    if any(k in query for k in PROLIFIC_KEYS):
        return EntryParams(
            platform="prolific", mode="live",
            worker_id=_id(query, "PROLIFIC_PID", "Prolific participant", True),
            prolific_study_id=_id(query, "STUDY_ID", "Prolific study", False),
            prolific_session_id=_id(query, "SESSION_ID", "Prolific session", False))
    return EntryParams(platform="direct", mode="direct")
