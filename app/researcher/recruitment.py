"""Recruitment on the platforms, as leaderid last saw it: for ``prolific status`` and the
monitor's recruitment panel.

The platforms' own figures (places, submissions or assignments by status) are fetched by the
``prolific`` / ``mturk`` commands and kept in ``studies.recruitment``; each participant's platform
status in ``worker_identities``; bonuses in the ledger (``app.researcher.ledger``). The monitor
only reads them: it never calls a platform.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.researcher.ledger import totals
from app.researcher.records import catch_failures, excluded_by_catch
from app.security import pseudonym
from app.storage.models import Participant, ParticipantStatus, Study, WorkerIdentity, utcnow
from app.study.store import StudyContext

__all__ = ["PlatformPanel", "places_to_add", "record_snapshot", "recruitment_panel", "site_counts",
           "status_counts"]

# Submissions that hold a place on Prolific (the others -- returned, timed out, rejected -- free it).
HOLDING = ("RESERVED", "ACTIVE", "AWAITING REVIEW", "AWAITING_REVIEW", "APPROVED", "SCREENED OUT")


def status_counts(items: list[dict[str, Any]], key: str = "status") -> dict[str, int]:
    return dict(Counter(str(i.get(key)) for i in items))


def site_counts(session: Session, study: StudyContext, platform: str, now: datetime) -> dict[str, int]:
    """The site's own count of the platform's participants: completed, in progress (active in
    the assignment window), withdrawn, and excluded (completed, excluded by the catch-trial rule)."""
    since = now - timedelta(minutes=study.definition.assignment.active_minutes)
    people = session.execute(select(Participant.id, Participant.status, Participant.last_seen_at).where(
        Participant.study_id == study.id, Participant.platform == platform)).all()
    failed = catch_failures(session, study)
    rule = study.definition.catch_rule
    out = {"completed": 0, "in_progress": 0, "withdrawn": 0, "excluded": 0}
    for pk, status, seen in people:
        if status == ParticipantStatus.COMPLETED:
            out["completed"] += 1
            out["excluded"] += excluded_by_catch(failed.get(pk, 0), rule)
        elif status == ParticipantStatus.WITHDRAWN:
            out["withdrawn"] += 1
        elif seen >= since:
            out["in_progress"] += 1
    return out


def places_to_add(study: StudyContext, places: int | None, counts: dict[str, int],
                  site: dict[str, int]) -> int:
    """With ``replace_excluded``: places to add on Prolific so the study can still reach its
    target of kept participants (target − kept − in progress − places Prolific has left)."""
    per = study.definition.assignment.participants_per_condition
    if not study.definition.assignment.replace_excluded or per is None or places is None:
        return 0
    target = per if study.within else per * len(study.conditions)
    kept = site["completed"] - site["excluded"]
    holding = sum(n for s, n in counts.items() if s in HOLDING)
    left = max(places - holding, 0)
    return max(target - kept - site["in_progress"] - left, 0)


def record_snapshot(session: Session, study: StudyContext, platform: str, values: dict[str, Any]) -> None:
    """Keep what a platform just said (merged into what it said before) with the time."""
    row = session.get(Study, study.id)
    current = dict(row.recruitment or {})
    current[platform] = {**current.get(platform, {}), **values, "fetched_at": utcnow().isoformat()}
    row.recruitment = current


@dataclass
class PlatformPanel:
    platform: str
    fetched_at: str | None
    places: int | None
    counts: dict[str, int]
    approved: int
    bonuses: dict[str, Any]
    participants: list[tuple[str, str, str, str | None]] = field(default_factory=list)
    # (pseudonym, site status, platform status, checked at)


def recruitment_panel(session: Session, study: StudyContext, secret: str) -> list[PlatformPanel]:
    """One panel per platform the study has participants, a snapshot or bonuses on."""
    row = session.get(Study, study.id)
    snapshot = row.recruitment or {}
    paid = totals(session, study)
    people = session.execute(
        select(WorkerIdentity.platform, Participant.public_id, Participant.status,
               WorkerIdentity.platform_status, WorkerIdentity.platform_checked_at)
        .join(Participant, Participant.id == WorkerIdentity.participant_id)
        .where(WorkerIdentity.study_id == study.id).order_by(Participant.id)).all()
    platforms = sorted({p for p, *_ in people} | set(snapshot) | set(paid))
    panels = []
    for platform in platforms:
        mine = [(pseudonym(secret, pub), status, ps or "not fetched", at.isoformat() if at else None)
                for p, pub, status, ps, at in people if p == platform]
        counts = dict((snapshot.get(platform) or {}).get("counts") or {})
        panels.append(PlatformPanel(
            platform=platform, fetched_at=(snapshot.get(platform) or {}).get("fetched_at"),
            places=(snapshot.get(platform) or {}).get("places"), counts=counts,
            approved=sum(n for s, n in counts.items() if s.upper() == "APPROVED"),
            bonuses=paid.get(platform, {"paid_people": 0, "paid": 0, "unpaid_people": 0, "unpaid": 0}),
            participants=mine))
    return panels
