"""One reconciliation of the platforms' submissions with the site's records, in the same terms
for Prolific and MTurk.

A submission (Prolific) or assignment (MTurk) is matched with the site's session by its id
(Prolific's ``SESSION_ID``, MTurk's ``assignmentId``) and the participant's platform id; then:

- ``approve``: the site holds a completed session for it, with the right completion code, and
  the catch-trial rule does not exclude it -- ready to approve;
- ``failed_check``: completed, but the catch-trial rule excludes it -- listed as "may be rejected
  (FAILED_CHECK)"; nothing is rejected unless the researcher asks;
- ``wrong_code``: submitted with a code that is not the session's;
- ``no_data``: submitted, but the site has no completed session for it;
- ``approved``, ``rejected``, ``returned``, ``timed_out``, ``active``, ``screened_out``: the
  platform's own state; nothing to do.
"""

from __future__ import annotations

import csv
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from datetime import datetime
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.researcher.records import excluded_by_catch
from app.storage.models import ParticipantStatus, WorkerIdentity
from app.study.store import StudyContext

__all__ = ["Reconciled", "VERDICTS", "judge", "print_table", "record_statuses", "write_csv"]

VERDICTS = {
    "approve": "ready to approve",
    "failed_check": "may be rejected (FAILED_CHECK)",
    "wrong_code": "submitted a code that is not the session's",
    "no_data": "no completed session on the site",
    "approved": "approved",
    "rejected": "rejected",
    "returned": "returned",
    "timed_out": "timed out",
    "active": "still taking part",
    "screened_out": "screened out",
}
# The platforms' statuses in the shared terms ("awaiting": submitted, waiting for review).
NORMAL = {
    "AWAITING REVIEW": "awaiting", "AWAITING_REVIEW": "awaiting", "Submitted": "awaiting",
    "APPROVED": "approved", "Approved": "approved", "REJECTED": "rejected", "Rejected": "rejected",
    "RETURNED": "returned", "TIMED-OUT": "timed_out", "TIMED_OUT": "timed_out",
    "ACTIVE": "active", "RESERVED": "active", "SCREENED OUT": "screened_out",
    "SCREENED_OUT": "screened_out",
}


@dataclass(frozen=True)
class Reconciled:
    platform: str
    recipient: str             # the Prolific submission (SESSION_ID) or the MTurk assignment
    worker: str                # the Prolific PID or the MTurk worker id
    platform_status: str
    entered_code: str | None   # the code the participant gave the platform
    participant: str | None    # the site's pseudonym of the participant (None: not found)
    site_status: str | None
    catch_failed: int
    paid_score: int | None
    verdict: str
    note: str
    participant_pk: int | None = None


def judge(platform_status: str, site_status: str | None, entered: str | None, expected: str | None,
          catch_failed: int, rule: int) -> tuple[str, str]:
    """(verdict, note) of one submission; see the module's docstring."""
    state = NORMAL.get(platform_status, "active" if platform_status in ("", None) else platform_status.lower())
    excluded = excluded_by_catch(catch_failed, rule)
    if state != "awaiting":
        note = (f"failed {catch_failed} catch trial(s)" if excluded else "")
        return (state if state in VERDICTS else "active"), note
    if site_status is None:
        return "no_data", "no session on the site with this id and participant"
    if site_status != ParticipantStatus.COMPLETED:
        return "no_data", f"the site's session is {site_status}, not completed"
    if entered is not None and expected is not None and entered != expected:
        return "wrong_code", f"entered {entered!r}"
    if excluded:
        return "failed_check", (f"failed {catch_failed} catch trial(s) (exclude_if_catch_failed "
                                f"= {rule}); reject only with --reject-failed-checks")
    return "approve", "" if entered is not None else "the platform reported no code"


CSV_FIELDS = [f.name for f in fields(Reconciled) if f.name != "participant_pk"]


def write_csv(rows: Sequence[Reconciled], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_FIELDS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({**asdict(row), "verdict": VERDICTS.get(row.verdict, row.verdict)})
    return path


def print_table(rows: Iterable[Reconciled]) -> None:
    rows = list(rows)
    counts = Counter(r.verdict for r in rows)
    print(f"{len(rows)} submission(s): " + ", ".join(f"{n} {VERDICTS.get(v, v)}"
                                                    for v, n in counts.most_common()))
    if not rows:
        return
    print(f"  {'id':<26} {'platform':<16} {'site':<12} {'catch':>5} {'score':>6}  verdict")
    for r in rows:
        print(f"  {r.recipient:<26} {r.platform_status:<16} {r.site_status or '-':<12} "
              f"{r.catch_failed:>5} {'' if r.paid_score is None else r.paid_score:>6}  "
              f"{VERDICTS.get(r.verdict, r.verdict)}{'; ' + r.note if r.note else ''}")


def record_statuses(session: Session, study: StudyContext, rows: list[Reconciled],
                    now: datetime, platform: str = "prolific") -> int:
    """Keep each matched participant's platform status (what the monitor shows); returns how many."""
    found = {r.participant_pk: r.platform_status for r in rows if r.participant_pk is not None}
    if not found:
        return 0
    for identity in session.scalars(select(WorkerIdentity).where(
            WorkerIdentity.study_id == study.id, WorkerIdentity.platform == platform,
            WorkerIdentity.participant_id.in_(list(found)))):
        identity.platform_status = found[identity.participant_id][:32]
        identity.platform_checked_at = now
    return len(found)
