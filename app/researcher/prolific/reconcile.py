"""Prolific's submissions reconciled with the site (``app.researcher.reconcile``'s terms).

A submission's ``id`` is the ``SESSION_ID`` the site received, ``participant_id`` (or
``participant``) the ``PROLIFIC_PID``, ``study_code`` / ``entered_code`` the completion code the
participant came back with (docs: "Retrieve a submission" and "List submissions",
https://docs.prolific.com/api-reference/submissions/get-submission). What Prolific said of each
submission is kept as that participant's platform status, for the monitor.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.participant.scoring import paid_scores
from app.researcher.reconcile import Reconciled, judge
from app.researcher.records import catch_failures
from app.security import pseudonym
from app.storage.models import Participant, WorkerIdentity
from app.study.store import StudyContext

__all__ = ["pid_of", "reconcile"]


def pid_of(submission: dict[str, Any]) -> str:
    return str(submission.get("participant_id") or submission.get("participant") or "")


def code_of(submission: dict[str, Any]) -> str | None:
    return submission.get("study_code") or submission.get("entered_code")


def reconcile(session: Session, study: StudyContext, secret: str,
              submissions: list[dict[str, Any]]) -> list[Reconciled]:
    rows = session.execute(
        select(WorkerIdentity, Participant)
        .join(Participant, Participant.id == WorkerIdentity.participant_id)
        .where(WorkerIdentity.study_id == study.id, WorkerIdentity.platform == "prolific")).all()
    by_session = {i.prolific_session_id: (i, p) for i, p in rows if i.prolific_session_id}
    by_pid = {i.worker_id: (i, p) for i, p in rows if not i.prolific_session_id}
    failed = catch_failures(session, study)
    scores = paid_scores(session, [p.id for _, p in rows])
    rule = study.definition.catch_rule
    expected = study.definition.completion.prolific_code
    out = []
    for sub in submissions:
        pid = pid_of(sub)
        found = by_session.get(sub["id"]) or by_pid.get(pid)
        note = ""
        if found and found[0].worker_id != pid:
            found, note = None, "the site's session of this SESSION_ID has another PROLIFIC_PID"
        participant = found[1] if found else None
        verdict, why = judge(str(sub.get("status", "")), participant.status if participant else None,
                             code_of(sub), expected, failed.get(participant.id, 0) if participant else 0,
                             rule)
        out.append(Reconciled(
            platform="prolific", recipient=sub["id"], worker=pid, platform_status=str(sub.get("status")),
            entered_code=code_of(sub),
            participant=pseudonym(secret, participant.public_id) if participant else None,
            site_status=participant.status if participant else None,
            catch_failed=failed.get(participant.id, 0) if participant else 0,
            paid_score=scores.get(participant.id) if participant else None,
            verdict=verdict, note=note or why, participant_pk=participant.id if participant else None))
    return out
