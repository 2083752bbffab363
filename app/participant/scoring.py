"""Server-side scoring of an answer, from the study's rule and the server's own clock.

The browser reports the video's ``currentTime`` at the space press; the server knows when it issued
the trial and when the space press (the stop request) reached it. The time left that is scored is the
reported one, but never more than the server's clock allows (its elapsed time plus a grace for the
network and the video's start), so a forged early stop cannot inflate the score.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from app.study.definition import ScoreRule

__all__ = ["MIN_HUMAN_SECONDS", "Scored", "score_answer"]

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
                 stopped_at: datetime | None, received_at: datetime) -> Scored:
    """Score one answer. ``reported_video_time`` None means the video ran to its end unstopped."""
    watched = seconds if reported_video_time is None else min(max(reported_video_time, 0.0), seconds)
    reported_left = seconds - watched
    elapsed = max((received_at - issued_at).total_seconds(), 0.0)
    stop_elapsed = None if stopped_at is None else max((stopped_at - issued_at).total_seconds(), 0.0)
    reference = stop_elapsed if stop_elapsed is not None else elapsed
    allowed_left = seconds - reference + rule.grace_seconds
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
