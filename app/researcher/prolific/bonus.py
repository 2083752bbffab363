"""Prolific bonuses through the ledger (``app.researcher.ledger``), so that none is paid twice.

Prolific pays a bonus in two steps: "Set up bonuses" (POST /api/v1/submissions/bonus-payments/,
https://docs.prolific.com/api-reference/bonuses/create-bonus-payments) makes a bulk bonus payment
and pays nothing; "Pay bonuses" (POST /api/v1/bulk-bonus-payments/{id}/pay/,
https://docs.prolific.com/api-reference/bonuses/pay-bonus-payments) pays it, asynchronously, and
is not idempotent: a second call pays everyone again. So, with ``--pay``:

1. the batch and each person's amount are written (``created``), committed;
2. Prolific sets it up; its id and charge are written, committed;
3. the batch is marked ``paying``, committed; then -- and only then -- the pay request is sent,
   once, never retried after an unclear answer;
4. the batch is marked ``paid``.

A rerun first finishes what is recorded: a ``created`` batch is set up (if step 2 never came
back) and paid -- that batch, never a new one for the same people; a ``paying`` batch (the
request went out, its answer was lost) is checked against the submissions' ``bonus_payments``
(https://docs.prolific.com/api-reference/submissions/get-submission) and marked paid when Prolific
shows it, and is otherwise left alone: it is never paid a second time by leaderid.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from app.researcher.ledger import (
    CREATED,
    PAID,
    PAYING,
    Owed,
    discard_unsent,
    dollars,
    open_batches,
    record_batch,
    recorded_recipients,
    set_state,
)
from app.researcher.prolific.api import ProlificAPI, ProlificError
from app.storage.db import Database
from app.study.store import StudyContext

__all__ = ["BonusRun", "csv_bonuses", "run_bonuses"]

PLATFORM = "prolific"


def _reached(point: str) -> None:
    """A named point between two committed steps; tests make the process die here (a crash)."""


@dataclass
class BonusRun:
    new: list[Owed] = field(default_factory=list)             # not in any batch of the round yet
    finished: list[tuple[int, str]] = field(default_factory=list)   # (batch, what happened)
    waiting: list[tuple[int, str]] = field(default_factory=list)    # batches left as they are
    paid_batch: int | None = None

    @property
    def total(self) -> Any:
        return sum((o.amount for o in self.new), start=dollars(0))


def csv_bonuses(rows: list[tuple[str, Any]]) -> str:
    """``<submission id>,<amount>`` lines, amounts in the study's currency (e.g. 1.50)."""
    return "".join(f"{recipient},{amount}\n" for recipient, amount in rows)


def _set_up(api: ProlificAPI, db: Database, prolific_id: str, batch_id: int,
            rows: list[tuple[str, Any]]) -> str:
    try:
        made = api.create_bonus(prolific_id, csv_bonuses(rows))
    except ProlificError as exc:
        if exc.status is not None and 400 <= exc.status < 500:
            discard_unsent(db, batch_id)  # refused outright: Prolific made nothing
        raise
    charged = made.get("total_amount")
    set_state(db, batch_id, CREATED, external_id=str(made["id"]),
              charged_cents=int(round(float(charged))) if charged is not None else None)
    _reached("created")
    return str(made["id"])


def _pay(api: ProlificAPI, db: Database, batch_id: int, external_id: str) -> None:
    set_state(db, batch_id, PAYING)
    _reached("paying")
    api.pay_bonus(external_id)
    _reached("pay-sent")
    set_state(db, batch_id, PAID)


def _shown_paid(payments: list[Any], submissions: dict[str, dict[str, Any]]) -> bool:
    """Whether every payment of a batch shows among its submission's ``bonus_payments`` (cents)."""
    for p in payments:
        shown = (submissions.get(p.recipient) or {}).get("bonus_payments") or []
        if not any(int(round(float(b))) == p.amount_cents for b in shown):
            return False
    return True


def run_bonuses(api: ProlificAPI, db: Database, study: StudyContext, prolific_id: str,
                owed: list[Owed], label: str, pay: bool,
                submissions: Callable[[], list[dict[str, Any]]]) -> BonusRun:
    """Finish the round's recorded batches, then (with ``pay``) pay the new people in one batch;
    without ``pay`` only say what would happen."""
    run = BonusRun()
    with db.read() as session:
        batches = [(b.id, b.state, b.external_id, list(b.payments))
                   for b in open_batches(session, study, PLATFORM, label)]
        already = recorded_recipients(session, study, PLATFORM, label)
    run.new = [o for o in owed if o.recipient not in already]
    shown: dict[str, dict[str, Any]] | None = None
    for batch_id, state, external_id, payments in batches:
        people = f"{len(payments)} bonus(es), {dollars(sum(p.amount_cents for p in payments))}"
        if state == PAYING:
            if shown is None:
                shown = {s["id"]: s for s in submissions()}
            if _shown_paid(payments, shown):
                set_state(db, batch_id, PAID)
                run.finished.append((batch_id, f"{people}: its pay request had gone out; "
                                               f"Prolific shows the bonuses, so it is marked paid"))
            else:
                run.waiting.append((batch_id, f"{people}: the pay request for bulk payment "
                                              f"{external_id} was sent but Prolific does not show "
                                              f"the bonuses yet (it pays within minutes). It is "
                                              f"never sent again; run this later to mark it paid, "
                                              f"or check the study's bonuses in Prolific"))
            continue
        if not pay:
            run.waiting.append((batch_id, f"{people}: recorded, not paid yet; --pay pays this "
                                          f"batch (no new one is made for these people)"))
            continue
        rows = [(p.recipient, dollars(p.amount_cents)) for p in payments]
        external_id = external_id or _set_up(api, db, prolific_id, batch_id, rows)
        _pay(api, db, batch_id, external_id)
        run.finished.append((batch_id, f"{people}: paid (bulk payment {external_id})"))
    if pay and run.new:
        batch_id = record_batch(db, study, PLATFORM, label, run.new)
        _reached("recorded")
        external_id = _set_up(api, db, prolific_id, batch_id,
                              [(o.recipient, o.amount) for o in run.new])
        _pay(api, db, batch_id, external_id)
        run.paid_batch = batch_id
    return run

