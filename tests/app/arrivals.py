"""Participants who press "I agree" at the same instant (threads behind a barrier), for the tests
that the last places of a study or of a block order cannot be given twice."""

from __future__ import annotations

import threading

from app.errors import StudyFull
from app.participant import journey as P
from app.storage.db import Database
from app.storage.models import Participant, utcnow
from app.study.store import StudyContext

__all__ = ["consent_at_once"]


def consent_at_once(db: Database, study: StudyContext, waiting: int) -> list[str]:
    """Start ``waiting`` direct participants, then have them all consent at once, each in its own
    transaction; returns the sorted outcomes ("assigned", or "full" when no place was left)."""
    with db.write() as s:
        pids = [P.start_direct(s, study, utcnow())[0].id for _ in range(waiting)]
    barrier = threading.Barrier(len(pids))
    outcomes: list[str] = []

    def consent(pid: int) -> None:
        barrier.wait()
        try:
            with db.write() as s:
                P.give_consent(s, study, s.get(Participant, pid), "v1", utcnow())
            outcomes.append("assigned")
        except StudyFull:
            outcomes.append("full")

    threads = [threading.Thread(target=consent, args=(pid,)) for pid in pids]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return sorted(outcomes)
