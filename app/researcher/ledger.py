"""The bonus ledger: every bonus batch of every platform, recorded before money moves and after.

A round of bonuses has a label (``--batch``, default ``score``); a participant gets at most one
bonus per round -- the database's unique key on (study, platform, round, recipient) says so, not
only this code. A batch goes ``created`` → ``paying`` → ``paid``; each step is committed before
the next request is sent, so whatever crashes where, the next run finds the batch and finishes
it rather than paying anyone again (``app.researcher.prolific.bonus``, ``app.researcher.mturk_review``).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from datetime import datetime
from decimal import ROUND_HALF_UP, Decimal, InvalidOperation

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, selectinload

from app.storage.db import Database
from app.storage.models import BonusBatch, BonusPayment, utcnow
from app.study.store import StudyContext

__all__ = ["CREATED", "PAID", "PAYING", "Owed", "bonus_sums", "cents", "discard_unsent", "dollars", "open_batches",
           "owed_amount",
           "parse_rate", "record_batch", "recorded_recipients", "set_state", "totals"]

CREATED, PAYING, PAID = "created", "paying", "paid"


@dataclass(frozen=True)
class Owed:
    recipient: str
    participant_pk: int | None
    score: int | None
    amount: Decimal


def parse_rate(text: str, what: str) -> Decimal:
    """A positive amount of money (``--amount``, ``--per-point``); a ValueError says what is wrong."""
    try:
        value = Decimal(str(text))
    except InvalidOperation:
        raise ValueError(f"{what} {text!r} is not a number (e.g. 0.50)") from None
    if not value.is_finite() or value <= 0:
        raise ValueError(f"{what} must be more than 0, got {text!r}")
    return value


def owed_amount(score: int | None, amount: Decimal | None, per_point: Decimal | None) -> Decimal:
    """A fixed ``amount``, or ``per_point`` × the paid score, in whole cents (half up)."""
    if (amount is None) == (per_point is None):
        raise ValueError("give exactly one of --amount (each) or --per-point (per point of the paid score)")
    value = amount if amount is not None else per_point * (score or 0)
    return value.quantize(Decimal("0.01"), ROUND_HALF_UP)


def cents(value: Decimal) -> int:
    return int((value * 100).to_integral_value(ROUND_HALF_UP))


def dollars(value: int) -> Decimal:
    return (Decimal(value) / 100).quantize(Decimal("0.01"))


def recorded_recipients(session: Session, study: StudyContext, platform: str, label: str) -> dict[str, int]:
    """Recipient → batch id of everyone in a batch of this round (paid or not)."""
    rows = session.execute(select(BonusPayment.recipient, BonusPayment.batch_id).where(
        BonusPayment.study_id == study.id, BonusPayment.platform == platform,
        BonusPayment.label == label)).all()
    return {r: b for r, b in rows}


def open_batches(session: Session, study: StudyContext, platform: str, label: str) -> list[BonusBatch]:
    """The round's batches that are not paid yet, oldest first, with their payments."""
    return list(session.scalars(
        select(BonusBatch).options(selectinload(BonusBatch.payments))
        .where(BonusBatch.study_id == study.id, BonusBatch.platform == platform,
               BonusBatch.label == label, BonusBatch.state != PAID)
        .order_by(BonusBatch.id)))


def record_batch(db: Database, study: StudyContext, platform: str, label: str,
                 owed: list[Owed]) -> int:
    """Write a new batch (state ``created``) with its payments, committed; returns its id. The
    unique key refuses a recipient already in the round (a second process racing this one)."""
    try:
        return _record(db, study, platform, label, owed)
    except IntegrityError:
        raise ValueError(f"another run recorded bonuses of round {label!r} for some of these "
                         f"people at the same moment; nothing was paid by this one -- run the "
                         f"command again to see and finish that run's batch") from None


def _record(db: Database, study: StudyContext, platform: str, label: str, owed: list[Owed]) -> int:
    with db.write() as session:
        batch = BonusBatch(study_id=study.id, platform=platform, label=label, state=CREATED,
                           total_cents=sum(cents(o.amount) for o in owed), created_at=utcnow())
        session.add(batch)
        session.flush()
        session.add_all(BonusPayment(batch_id=batch.id, study_id=study.id, platform=platform,
                                     label=label, participant_id=o.participant_pk,
                                     recipient=o.recipient, amount_cents=cents(o.amount),
                                     score=o.score) for o in owed)
        return batch.id


def set_state(db: Database, batch_id: int, state: str, *, external_id: str | None = None,
              charged_cents: int | None = None, now: datetime | None = None,
              recipients: list[str] | None = None) -> None:
    """Move a batch on, committed. ``paid`` stamps its payments (``recipients``: only those)."""
    now = now or utcnow()
    with db.write() as session:
        batch = session.get(BonusBatch, batch_id)
        if external_id is not None:
            batch.external_id = external_id
        if charged_cents is not None:
            batch.charged_cents = charged_cents
        if state == PAYING and batch.pay_requested_at is None:
            batch.pay_requested_at = now
        for payment in batch.payments:
            if state == PAID and payment.paid_at is None and (recipients is None or payment.recipient in recipients):
                payment.paid_at = now
        if state == PAID and any(p.paid_at is None for p in batch.payments):
            state = PAYING  # some payments of a per-person platform (MTurk) are still to go
        batch.state = state
        if state == PAID:
            batch.paid_at = now


def totals(session: Session, study: StudyContext) -> dict[str, dict[str, Decimal | int]]:
    """Per platform: bonuses paid and recorded-but-unpaid (amounts and people)."""
    rows = session.execute(
        select(BonusPayment.platform, BonusPayment.paid_at.is_not(None),
               func.count(), func.sum(BonusPayment.amount_cents))
        .where(BonusPayment.study_id == study.id)
        .group_by(BonusPayment.platform, BonusPayment.paid_at.is_not(None))).all()
    out: dict[str, dict[str, Decimal | int]] = defaultdict(
        lambda: {"paid_people": 0, "paid": Decimal("0.00"), "unpaid_people": 0, "unpaid": Decimal("0.00")})
    for platform, paid, n, total in rows:
        key = "paid" if paid else "unpaid"
        out[platform][f"{key}_people"] = int(n)
        out[platform][key] = dollars(int(total or 0))
    return dict(out)


def discard_unsent(db: Database, batch_id: int) -> None:
    """Delete a batch the platform refused to set up (nothing was made there, nothing moved)."""
    with db.write() as session:
        batch = session.get(BonusBatch, batch_id)
        if batch is not None and batch.state == CREATED and batch.external_id is None:
            session.delete(batch)


def bonus_sums(session: Session, study: StudyContext) -> dict[int, tuple[float, float]]:
    """Per participant pk: (bonuses paid, bonuses recorded but not paid), in currency units."""
    rows = session.execute(
        select(BonusPayment.participant_id, BonusPayment.paid_at.is_not(None),
               func.sum(BonusPayment.amount_cents))
        .where(BonusPayment.study_id == study.id, BonusPayment.participant_id.is_not(None))
        .group_by(BonusPayment.participant_id, BonusPayment.paid_at.is_not(None))).all()
    out: dict[int, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for pk, paid, total in rows:
        out[int(pk)][0 if paid else 1] = int(total or 0) / 100
    return {pk: (v[0], v[1]) for pk, v in out.items()}
