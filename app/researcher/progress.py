"""The monitor's header: each condition's completed participants against its target, and its live
accuracy, read off the study's snapshot (``app.researcher.snapshot``).

Between subjects a condition's target is ``participants_per_condition``; within subjects every
participant is in every condition, so each condition's completed count is the study's and the
target caps the participants in all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.researcher.snapshot import MonitorSnapshot
from app.storage.models import ParticipantStatus
from app.study.store import StudyContext

__all__ = ["ProgressLine", "progress_lines"]


@dataclass(frozen=True)
class ProgressLine:
    condition: str
    completed: int
    target: int | None
    answers: int                 # scored answers stored (every participant, the live sample)
    accuracy: float | None       # live accuracy (0-1) and its 95 % Wilson interval
    accuracy_low: float | None
    accuracy_high: float | None

    @property
    def percent(self) -> float | None:
        """Completed as a share of the target, capped at 100 (None without a target)."""
        if not self.target:
            return None
        return min(100.0, 100.0 * self.completed / self.target)

    def as_json(self) -> dict[str, Any]:
        return {"condition": self.condition, "completed": self.completed, "target": self.target,
                "scored_answers": self.answers, "live_accuracy": self.accuracy,
                "live_accuracy_ci": [self.accuracy_low, self.accuracy_high]}


def progress_lines(study: StudyContext, snapshot: MonitorSnapshot) -> list[ProgressLine]:
    live = {s.condition: s for s in snapshot.summary_for("all")}
    target = study.definition.assignment.participants_per_condition
    if study.within:
        everyone = sum(c.by_status.get(ParticipantStatus.COMPLETED, 0) for c in snapshot.conditions)
        done = {name: everyone for _, name in study.conditions}
    else:
        done = {c.condition: c.by_status.get(ParticipantStatus.COMPLETED, 0)
                for c in snapshot.conditions}
    lines = []
    for _, name in study.conditions:
        s = live.get(name)
        lines.append(ProgressLine(
            name, done.get(name, 0), target, s.answers if s else 0,
            s.accuracy.value if s else None, s.accuracy.low if s else None,
            s.accuracy.high if s else None))
    return lines
