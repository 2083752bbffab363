"""Server-side scoring of an answer, from the study's rule and the server's own clock.

The browser reports the video's ``currentTime`` at the space press; the server knows when it issued
the trial and when the space press (the stop request) reached it. The time left that is scored is the
reported one, but never more than the server's clock allows (its elapsed time plus a grace for the
network and the video's start), so a forged early stop cannot inflate the score.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from app.study.definition import ScoreRule

__all__ = ["MIN_HUMAN_SECONDS", "PAID_SCORE", "Scored", "counts_for_pay", "paid_score_sum", "paid_scores",
           "score_answer"]

# An answer received this soon after the trial was issued cannot come from someone who watched it.
MIN_HUMAN_SECONDS = 0.5
# How far the reported watching time may exceed the server's elapsed time before it is impossible.
CLOCK_TOLERANCE_SECONDS = 0.25


@dataclass(frozen=True)
class Scored:
    correct: bool
    score: int
    reported_time_left: float
    time_left_used: float
    clamped: bool
    too_fast: bool
    server_elapsed_ms: float
    server_stop_elapsed_ms: float | None


def score_answer(rule: ScoreRule, seconds: float, *, choice: int, leader: int,
                 reported_video_time: float | None, issued_at: datetime,
                 stopped_at: datetime | None, received_at: datetime,
                 grace_seconds: float | None = None) -> Scored:
    """Score one answer. ``reported_video_time`` None means the video ran to its end unstopped.
    ``grace_seconds``: how far the stop may run ahead of the server's clock (default the rule's;
    0 after a reload, see ``app.participant.trials.grace_for``)."""
    watched = seconds if reported_video_time is None else min(max(reported_video_time, 0.0), seconds)
    reported_left = seconds - watched
    elapsed = max((received_at - issued_at).total_seconds(), 0.0)
    stop_elapsed = None if stopped_at is None else max((stopped_at - issued_at).total_seconds(), 0.0)
    reference = stop_elapsed if stop_elapsed is not None else elapsed
    grace = rule.grace_seconds if grace_seconds is None else grace_seconds
    allowed_left = seconds - reference + grace
    time_left = max(0.0, min(reported_left, allowed_left))
    correct = choice == leader
    return Scored(
        correct=correct,
        score=rule.points(correct, time_left, seconds),
        reported_time_left=reported_left,
        time_left_used=time_left,
        clamped=reported_left > allowed_left,
        too_fast=elapsed < MIN_HUMAN_SECONDS or elapsed + CLOCK_TOLERANCE_SECONDS < watched,
        server_elapsed_ms=elapsed * 1000.0,
        server_stop_elapsed_ms=None if stop_elapsed is None else stop_elapsed * 1000.0,
    )


# ------------------------------------------------------------------------------ the paid score

PAID_SCORE = ("Sum of the points of every scored answer, catch trials included, demos left out: "
              "the running total the participant saw during the task and on the end page, and "
              "the score `leaderid prolific bonus` and `leaderid mturk bonus` pay by (--per-point). "
              "Catch trials look and score like any other video to the participant, so leaving "
              "them out would pay less than the total they were shown.")


def counts_for_pay(is_demo: bool) -> bool:
    """Whether an answer's points are in the paid score (see ``PAID_SCORE``)."""
    return not is_demo


def paid_score_sum(answer: Any) -> Any:
    """The paid score as a SQL aggregate over ``answer`` (the Answer model or an alias)."""
    from sqlalchemy import func

    return func.coalesce(func.sum(answer.score).filter(answer.is_demo.is_(False)), 0)


def paid_scores(session: Any, participant_ids: list[int]) -> dict[int, int]:
    """Each participant's paid score (0 without answers), read in one query."""
    from sqlalchemy import select

    from app.storage.models import Answer

    if not participant_ids:
        return {}
    rows = session.execute(select(Answer.participant_id, paid_score_sum(Answer))
                           .where(Answer.participant_id.in_(participant_ids))
                           .group_by(Answer.participant_id)).all()
    found = {int(pid): int(total) for pid, total in rows}
    return {pid: found.get(pid, 0) for pid in participant_ids}
