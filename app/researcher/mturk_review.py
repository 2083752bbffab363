"""MTurk's side of the same guarantees as Prolific's: assignments reconciled with the site in
the terms of ``app.researcher.reconcile``, and bonuses recorded in the ledger
(``app.researcher.ledger``) before and after each ``send_bonus``.

MTurk pays bonuses one assignment at a time, each with a ``UniqueRequestToken`` (the same for
the same study, assignment and round), so MTurk itself refuses a retry within 24 hours. The
ledger covers the rest: a batch is written before the first payment, each payment is stamped
when MTurk took it, and a rerun sends only the unstamped ones -- after asking MTurk
(``list_bonus_payments``) whether the assignment already holds a bonus, for a crash between a
payment and its stamp more than a day ago.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.participant.scoring import paid_scores
from app.researcher.ledger import (
    PAID,
    Owed,
    cents,
    dollars,
    open_batches,
    owed_amount,
    record_batch,
    recorded_recipients,
    set_state,
)
from app.researcher.mturk import AssignmentView, _call, _pages
from app.researcher.mturk_hit import request_token
from app.researcher.reconcile import Reconciled, judge
from app.researcher.records import catch_failures
from app.security import pseudonym
from app.storage.db import Database
from app.storage.models import Participant, WorkerIdentity
from app.study.store import StudyContext

__all__ = ["MTurkBonusRun", "pay_recorded", "reconcile_assignments"]

PLATFORM = "mturk"
FIRST_ROUND = "1"  # the default --batch of `mturk bonus`


def reconcile_assignments(session: Session, study: StudyContext, secret: str,
                          views: list[AssignmentView]) -> list[Reconciled]:
    """Each assignment in the shared terms (the code checked is the session's own)."""
    rows = session.execute(
        select(WorkerIdentity.assignment_id, WorkerIdentity.worker_id, Participant)
        .join(Participant, Participant.id == WorkerIdentity.participant_id)
        .where(WorkerIdentity.study_id == study.id, WorkerIdentity.platform == PLATFORM)).all()
    known = {a: (w, p) for a, w, p in rows if a}
    failed = catch_failures(session, study)
    scores = paid_scores(session, [p.id for _, _, p in rows])
    rule = study.definition.catch_rule
    out = []
    for v in views:
        found = known.get(v.assignment_id)
        p = found[1] if found and found[0] == v.worker_id else None
        verdict, note = judge(v.status, p.status if p else None, v.submitted_code,
                              p.completion_code if p else None, failed.get(p.id, 0) if p else 0, rule)
        if p is not None and p.completion_code is None and verdict == "approve":
            verdict, note = "no_data", "the site's session has no completion code"
        out.append(Reconciled(
            platform=PLATFORM, recipient=v.assignment_id, worker=v.worker_id,
            platform_status=v.status, entered_code=v.submitted_code,
            participant=pseudonym(secret, p.public_id) if p else None,
            site_status=p.status if p else None, catch_failed=failed.get(p.id, 0) if p else 0,
            paid_score=scores.get(p.id) if p else None, verdict=verdict, note=note,
            participant_pk=p.id if p else None))
    return out


@dataclass
class MTurkBonusRun:
    new: list[Owed] = field(default_factory=list)
    sent: list[tuple[str, Decimal]] = field(default_factory=list)
    already: list[str] = field(default_factory=list)   # found paid on MTurk, stamped now
    skipped: list[str] = field(default_factory=list)


def _holds_bonus(client: Any, assignment_id: str) -> bool:
    return bool(list(_pages(client, "list_bonus_payments", "BonusPayments",
                            AssignmentId=assignment_id, MaxResults=100)))


def pay_recorded(client: Any, db: Database, study: StudyContext, rows: list[Reconciled],
                 workers: dict[str, str], *, reason: str, amount: Decimal | None,
                 per_point: Decimal | None, label: str, pay: bool) -> MTurkBonusRun:
    """Bonuses to the verified completions (``approve``/``approved``) through the ledger; without
    ``pay`` only what would be paid. ``workers``: assignment id → worker id."""
    if not reason.strip():
        raise ValueError("--reason is required: MTurk shows it to the worker with the bonus")
    run = MTurkBonusRun()
    owed = []
    for r in rows:
        if r.verdict not in ("approve", "approved"):
            run.skipped.append(f"{r.recipient}: {r.verdict}{' (' + r.note + ')' if r.note else ''}")
            continue
        value = owed_amount(r.paid_score, amount, per_point)
        if value <= 0:
            run.skipped.append(f"{r.recipient}: the bonus would be {value}")
            continue
        owed.append(Owed(r.recipient, r.participant_pk, r.paid_score, value))
    with db.read() as session:
        unfinished = [(b.id, [(p.recipient, p.amount_cents) for p in b.payments if p.paid_at is None])
                      for b in open_batches(session, study, PLATFORM, label)]
        recorded = recorded_recipients(session, study, PLATFORM, label)
    run.new = [o for o in owed if o.recipient not in recorded]
    if not pay:
        return run
    # (batch, its unstamped payments, ask MTurk first): a recorded batch's unstamped payment may
    # have gone out before a crash; so may a first-round bonus paid outside leaderid.
    work = [(batch_id, payments, True) for batch_id, payments in unfinished]
    if run.new:
        work.append((record_batch(db, study, PLATFORM, label, run.new),
                     [(o.recipient, cents(o.amount)) for o in run.new], label == FIRST_ROUND))
    for batch_id, payments, ask in work:
        for assignment_id, amount_cents in payments:
            if ask and _holds_bonus(client, assignment_id):
                run.already.append(assignment_id)
            else:
                _call(client, "send_bonus", WorkerId=workers[assignment_id],
                      BonusAmount=str(dollars(amount_cents)), AssignmentId=assignment_id,
                      Reason=reason,
                      UniqueRequestToken=request_token(study.slug, "bonus", assignment_id, label))
                run.sent.append((assignment_id, dollars(amount_cents)))
            set_state(db, batch_id, PAID, recipients=[assignment_id])
    return run
