"""The score rule and the server-side clamp of a reported stop time."""

from datetime import UTC, datetime, timedelta

import pytest

from app.participant.scoring import score_answer
from app.study.definition import ScoreRule

T0 = datetime(2024, 1, 1, tzinfo=UTC)


@pytest.mark.parametrize(("watched", "points"), [
    (0.0, 100), (0.4, 100), (0.999, 100), (1.0, 80), (1.5, 80), (2.2, 60), (3.9, 40), (4.6, 20),
    (4.999, 20), (5.0, 0)])
def test_countdown_in_whole_seconds(watched: float, points: int) -> None:
    assert ScoreRule().points(True, 5.0 - watched, 5.0) == points


def test_wrong_answer_scores_nothing() -> None:
    assert ScoreRule().points(False, 5.0, 5.0) == 0


def test_floor_and_exact_rules() -> None:
    assert ScoreRule(rounding="floor").points(True, 4.5, 5.0) == 80
    assert ScoreRule(rounding="exact").points(True, 4.5, 5.0) == 90
    assert ScoreRule(max_points=50).points(True, 5.0, 5.0) == 50


def _score(video_time, stop_after, answer_after, choice=3, leader=3, grace=1.0):  # noqa: ANN001, ANN202
    return score_answer(ScoreRule(grace_seconds=grace), 5.0, choice=choice, leader=leader,
                        reported_video_time=video_time, issued_at=T0,
                        stopped_at=None if stop_after is None else T0 + timedelta(seconds=stop_after),
                        received_at=T0 + timedelta(seconds=answer_after))


def test_honest_answer_scored_from_reported_time() -> None:
    scored = _score(video_time=1.2, stop_after=1.5, answer_after=4.0)
    assert scored.correct and scored.score == 80 and not scored.clamped and not scored.too_fast
    assert scored.reported_time_left == pytest.approx(3.8)
    assert scored.server_stop_elapsed_ms == pytest.approx(1500)
    assert scored.server_elapsed_ms == pytest.approx(4000)


def test_forged_early_stop_is_clamped_by_server_clock() -> None:
    # The browser claims a stop at 0.1 s, but the server saw the stop 3.5 s after issuing.
    scored = _score(video_time=0.1, stop_after=3.5, answer_after=6.0)
    assert scored.clamped
    assert scored.time_left_used == pytest.approx(5.0 - 3.5 + 1.0)
    assert scored.score == 60  # not 100


def test_without_stop_request_the_answer_time_bounds_the_score() -> None:
    scored = _score(video_time=0.2, stop_after=None, answer_after=4.5)
    assert scored.clamped and scored.score == 40


def test_unstopped_video_scores_zero_even_if_right() -> None:
    scored = _score(video_time=None, stop_after=None, answer_after=7.0)
    assert scored.correct and scored.score == 0 and scored.time_left_used == 0


def test_impossibly_fast_answers_are_flagged() -> None:
    assert _score(video_time=0.1, stop_after=0.05, answer_after=0.1).too_fast
    # Claims 3 s of video watched, but only 1 s passed on the server.
    assert _score(video_time=3.0, stop_after=0.9, answer_after=1.0).too_fast
    assert not _score(video_time=1.0, stop_after=1.2, answer_after=2.0).too_fast
