"""The researcher's live monitor of one study, computed from the same export the CSV files come from.

Per condition: participants by status, the balance the assignment sees (completed + recently active,
against the target per condition), the live accuracy / mean score / mean confidence with their 95 %
intervals (every stored scored answer, the ``all`` sample of ``summary.csv``) and the same for the
completed participants; and a participant list with progress, last activity and any flag of
``participants.csv`` (answers no honest viewer gives). Within subjects the balance is that of the
order rows (every participant is in every condition) and the GEE contrasts of
``repeated-measures.csv`` sit beside the per-condition intervals. Because every
figure is read off ``app.researcher.exports.collect``, the page and the downloaded files cannot disagree.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy.orm import Session

from app.participant.assignment import condition_fill, order_fill, order_of
from app.researcher.exports import collect
from app.researcher.records import ABANDONED
from app.researcher.results import ConditionSummary, StudyExport
from app.storage.models import ParticipantStatus
from app.study.store import StudyContext

__all__ = ["ConditionStatus", "ParticipantLine", "StudyMonitor", "STATUSES", "study_monitor"]

STATUSES = (ParticipantStatus.STARTED, ParticipantStatus.IN_PROGRESS, ABANDONED,
            ParticipantStatus.COMPLETED, ParticipantStatus.WITHDRAWN)


@dataclass(frozen=True)
class ConditionStatus:
    condition: str
    by_status: dict[str, int]
    fill: int                 # what assignment balances on: completed + active in the window
    target: int | None
    assigned: int             # every participant ever assigned here


@dataclass(frozen=True)
class ParticipantLine:
    participant_id: str
    condition: str | None
    status: str
    platform: str
    answered: int
    total: int
    score: int
    created_at: datetime
    last_seen_at: datetime
    flag: str = ""           # participants.csv flag_reason ("" when not flagged)


@dataclass
class StudyMonitor:
    study: StudyContext
    now: datetime
    export: StudyExport
    not_consented: dict[str, int]          # started / abandoned, no condition yet
    conditions: list[ConditionStatus]
    participants: list[ParticipantLine]

    @property
    def live(self) -> list[ConditionSummary]:
        return self.export.summary_for("all")

    @property
    def completed(self) -> list[ConditionSummary]:
        return self.export.summary_for("completed")

    @property
    def figure_tables(self) -> list[tuple[str, list[ConditionSummary], str]]:
        """(title, rows, id suffix) of each figures table: without exclusions, and with the
        catch-trial rule's exclusions where the study has catch trials."""
        tables = [("Live figures (every stored scored answer)", self.live, "all"),
                  ("Completed participants (the analysis sample)", self.completed, "completed")]
        if self.export.has_exclusions:
            tables += [("Live figures, with exclusions (catch-trial rule)",
                        self.export.summary_for("all", "catch"), "all-excluded"),
                       ("Completed participants, with exclusions (catch-trial rule)",
                        self.export.summary_for("completed", "catch"), "completed-excluded")]
        return tables

    @property
    def balance_gap(self) -> int:
        """Largest difference in fill between two conditions."""
        fills = [c.fill for c in self.conditions]
        return max(fills) - min(fills) if fills else 0


def study_monitor(session: Session, study: StudyContext, secret: str, now: datetime) -> StudyMonitor:
    export = collect(session, study, secret, now)
    rows = export.participants.dicts()
    if study.within:
        conditions, not_consented = _order_balance(session, study, rows, now)
        return _monitor(study, now, export, rows, conditions, not_consented)
    fill = condition_fill(session, study, now)
    by_condition = {algorithm: Counter() for _, algorithm in study.conditions}
    not_consented = _tally(rows, by_condition, "condition")
    cap = study.definition.assignment.participants_per_condition
    conditions = [
        ConditionStatus(algorithm, {s: by_condition[algorithm][s] for s in STATUSES}, fill.get(cid, 0),
                        cap, sum(by_condition[algorithm].values()))
        for cid, algorithm in study.conditions]
    return _monitor(study, now, export, rows, conditions, not_consented)


def _tally(rows: list[dict], counters: dict[Any, Counter], key: str) -> Counter:
    """Count the participant rows by status into the counter of their ``key``; returns the counts
    of those without one (not consented)."""
    not_consented: Counter = Counter()
    for row in rows:
        target = counters.get(row[key])
        (target if target is not None else not_consented)[row["status"]] += 1
    return not_consented


def _order_balance(session: Session, study: StudyContext, rows: list[dict], now: datetime
                   ) -> tuple[list[ConditionStatus], Counter]:
    """Within subjects: one line per order row of the counterbalancing square."""
    fill = order_fill(session, study, now)
    by_row: dict[int, Counter] = {row: Counter() for row in fill}
    not_consented = _tally(rows, by_row, "order_row")
    lines = [ConditionStatus(f"order {row + 1}: " + " > ".join(a for _, a in order_of(study, row)),
                             {s: by_row[row][s] for s in STATUSES}, fill[row], None,
                             sum(by_row[row].values()))
             for row in fill]
    return lines, not_consented


def _monitor(study: StudyContext, now: datetime, export: StudyExport, rows: list[dict],
             conditions: list[ConditionStatus], not_consented: Counter) -> StudyMonitor:
    total = study.total_trials
    lines = [ParticipantLine(r["participant_id"], r["condition"], r["status"], r["platform"],
                             r["answers"], total, r["total_score"], r["created_at"], r["last_seen_at"],
                             r["flag_reason"] or (f"excluded: {r['exclusion_reason']}"
                                                  if r["exclusion_reason"] else ""))
             for r in rows]
    lines.sort(key=lambda line: line.last_seen_at, reverse=True)
    return StudyMonitor(study=study, now=now, export=export,
                        not_consented={s: not_consented[s] for s in STATUSES if not_consented[s]},
                        conditions=conditions, participants=lines)
