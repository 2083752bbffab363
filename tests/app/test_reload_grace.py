"""Issue 44 §2 over HTTP (SQLite and PostgreSQL): a reload in the middle of a video spends the
grace of the first start. The trial comes back with ``resume`` (play on from the server's clock)
and no grace, and a stop after it is scored from the server's clock alone, so no reload raises
the points a stop earns; a stop before the reload keeps its figure."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import select

from app.participant.scoring import score_answer
from app.storage.models import Answer, Trial
from app.study.definition import ScoreRule
from tests.app.flow import Person
from tests.app.study_env import Env


def _trial(env: Env, token: str) -> Trial:
    with env.db.read() as s:
        return s.scalars(select(Trial).where(Trial.token == token)).one()


def _age(env: Env, token: str, seconds: float) -> None:
    """As if the trial had first been issued ``seconds`` earlier."""
    with env.db.write() as s:
        trial = s.scalars(select(Trial).where(Trial.token == token)).one()
        trial.issued_at -= timedelta(seconds=seconds)


def _leader(env: Env, token: str) -> int:
    with env.db.read() as s:
        return s.scalars(select(Trial).where(Trial.token == token)).one().stimulus.leader_label


def test_the_grace_is_the_rules_unless_given() -> None:
    rule = ScoreRule(max_points=100, rounding="ceil", grace_seconds=1.0)
    from app.storage.models import utcnow

    t0 = utcnow()
    common = dict(choice=1, leader=1, reported_video_time=0.2, issued_at=t0,
                  stopped_at=t0 + timedelta(seconds=2.5), received_at=t0 + timedelta(seconds=3))
    with_grace = score_answer(rule, 5.0, **common)
    without = score_answer(rule, 5.0, **common, grace_seconds=0.0)
    assert with_grace.time_left_used == 3.5 and with_grace.score == 80
    assert without.time_left_used == 2.5 and without.score == 60 and without.clamped


def test_a_reload_mid_video_gains_nothing(env: Env) -> None:
    person = Person(env.client.app)
    person.begin()
    rule, seconds = env.definition.score, env.study.seconds
    first = person.trial().json()["trial"]
    assert first["resume"] is False and first["grace_seconds"] == rule.grace_seconds
    token = first["token"]
    # 1.2 s into the video the participant reloads: the trial comes back to be resumed at the
    # server's clock, without the grace.
    _age(env, token, 1.2)
    again = person.trial().json()["trial"]
    assert again["token"] == token and again["resume"] is True and again["grace_seconds"] == 0
    assert again["elapsed"] >= 1.2
    assert _trial(env, token).reissued_at is not None
    # A stop that claims the video was only at 0.1 s (it restarted) is worth no more than the
    # server's clock at the stop allows, with no grace.
    stop = person.stop(token, video_time=0.1).json()
    trial = _trial(env, token)
    at_stop = (trial.stopped_at - trial.issued_at).total_seconds()
    assert stop["clamped"] is True
    assert stop["points_if_right"] == rule.points(True, seconds - at_stop, seconds)
    # A reload after the stop changes nothing, and the answer scores exactly the stop's figure.
    assert person.trial().json()["trial"]["stop_points"] == stop["points_if_right"]
    right = person.answer(token, _leader(env, token), video_time=0.1).json()
    assert right["score"] == stop["points_if_right"]
    with env.db.read() as s:
        stored = s.scalars(select(Answer).where(Answer.trial_id == trial.id)).one()
    assert stored.time_left_used <= seconds - stored.server_stop_elapsed_ms / 1000 + 1e-9


def test_a_stop_before_the_reload_keeps_the_grace(env: Env) -> None:
    person = Person(env.client.app)
    person.begin()
    token = person.trial().json()["trial"]["token"]
    stop = person.stop(token, video_time=0.4).json()
    # Reloaded after the stop: the stop's figure stands (its grace included), nothing resumes.
    again = person.trial().json()["trial"]
    assert again["stopped"] is True and again["resume"] is False
    assert again["stop_points"] == stop["points_if_right"]
    assert _trial(env, token).reissued_at is None
    right = person.answer(token, _leader(env, token), video_time=0.4).json()
    assert right["score"] == stop["points_if_right"]
