"""Issue 16 over HTTP (SQLite and PostgreSQL): what the page is told so that it shows the server's
points (the clock's elapsed time with a reissued trial, the points a stop will give), the optional
"move the slider" rule and its stored flag, the questionnaire's "(optional)", the favicon and the
instructions' picture."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from app.errors import Msg
from app.participant.illustration import pick_frame_index
from app.storage.models import Answer, Trial
from tests.app.flow import Person
from tests.app.study_env import Env, build_env


def _leader(env: Env, token: str) -> int:
    with env.db.read() as s:
        return s.scalars(select(Trial).where(Trial.token == token)).one().stimulus.leader_label


def _age_trial(env: Env, token: str, seconds: float) -> None:
    """As if the trial had first been issued ``seconds`` earlier (a reload after that long)."""
    with env.db.write() as s:
        trial = s.scalars(select(Trial).where(Trial.token == token)).one()
        trial.issued_at = trial.issued_at - timedelta(seconds=seconds)


def test_stop_tells_the_points_the_server_gives(env: Env) -> None:
    person = Person(env.client.app)
    person.begin()
    rule, seconds = env.definition.score, env.study.seconds
    # First issue: the clock starts at 0; a stop at 0.5 s of video is worth what the video shows.
    first = person.trial().json()["trial"]
    assert first["elapsed"] < 1.0 and first["stop_points"] is None
    stop = person.stop(first["token"], video_time=0.5).json()
    assert stop["points_if_right"] == rule.points(True, seconds - 0.5, seconds) and not stop["clamped"]
    answer = person.answer(first["token"], _leader(env, first["token"]), video_time=0.5).json()
    assert answer["score"] == stop["points_if_right"] and answer["clamped"] is False

    # A reload 2.5 s after the first issue: the trial comes back with its clock running, and a
    # stop early in the replayed video is worth only what the server's clock allows.
    token = person.trial().json()["trial"]["token"]
    _age_trial(env, token, 2.5)
    again = person.trial().json()["trial"]
    assert again["token"] == token and again["elapsed"] >= 2.5
    stop = person.stop(token, video_time=0.2).json()
    allowed = seconds - 2.5 + rule.grace_seconds  # at most; the request took a little longer
    assert stop["clamped"] is True
    assert stop["points_if_right"] <= rule.points(True, allowed, seconds)
    assert stop["points_if_right"] < rule.points(True, seconds - 0.2, seconds)
    # The reloaded page is told the same figure, and the right answer scores exactly it.
    assert person.trial().json()["trial"]["stop_points"] == stop["points_if_right"]
    right = person.answer(token, _leader(env, token), video_time=0.2).json()
    assert right["score"] == stop["points_if_right"] and right["clamped"] is True


def test_a_wrong_answer_scores_nothing_whatever_the_stop_showed(env: Env) -> None:
    person = Person(env.client.app)
    person.begin()
    token = person.trial().json()["trial"]["token"]
    stop = person.stop(token, video_time=0.3).json()
    assert stop["points_if_right"] > 0
    leader = _leader(env, token)
    wrong = person.answer(token, 1 if leader != 1 else 2, video_time=0.3).json()
    assert wrong["correct"] is False and wrong["score"] == 0


@pytest.fixture
def moving_env(tmp_path: Path, db_url: str, fake_set: Path) -> Iterator[Env]:
    built = build_env(tmp_path, db_url, fake_set,
                      confidence='{ min = 0, max = 100, start = 50, require_move = true }')
    with built.client:
        yield built
    built.db.dispose()


def test_a_study_may_require_moving_the_slider(moving_env: Env) -> None:
    env = moving_env
    person = Person(env.client.app)
    person.begin()
    token = person.trial().json()["trial"]["token"]
    person.stop(token)
    for moved in (None, False):
        extra = {} if moved is None else {"confidence_moved": moved}
        refused = person.answer(token, 1, confidence=50, **extra)
        assert refused.status_code == 422 and refused.json() == {"detail": Msg.CONFIDENCE_NOT_MOVED}
    accepted = person.answer(token, 1, confidence=50, confidence_moved=True)
    assert accepted.status_code == 200, accepted.text
    with env.db.read() as s:
        assert s.scalars(select(Answer.confidence_moved)).all() == [True]
    assert "require_move" in person.follow("/task").text  # the page knows the rule


def test_by_default_an_untouched_slider_is_accepted_and_recorded(env: Env) -> None:
    person = Person(env.client.app)
    person.begin()
    for moved in (False, True, None):
        token = person.trial().json()["trial"]["token"]
        person.stop(token)
        extra = {} if moved is None else {"confidence_moved": moved}
        assert person.answer(token, 1, confidence=50, **extra).status_code == 200
    with env.db.read() as s:
        stored = s.scalars(select(Answer.confidence_moved).order_by(Answer.id)).all()
    assert stored == [False, True, None]


def test_questionnaire_says_optional_once(tmp_path: Path, sqlite_url: str, fake_set: Path) -> None:
    from fastapi.testclient import TestClient

    from app.paths import DEFAULT_STUDY_FILE
    from app.storage.db import Database
    from app.study.definition import load_study_definition
    from app.study.stimulus_set import load_stimulus_set
    from app.study.store import sync_study
    from app.web.main import create_app
    from tests.app.study_env import make_settings, write_study_file

    study_file = write_study_file(tmp_path / "study.toml", fake_set)
    with study_file.open("a") as f:
        f.write('\n[[questionnaire]]\nkey = "comments"\nquestion = "Any comments (optional)?"\n'
                'required = false\n\n[[questionnaire]]\nkey = "more"\nquestion = "Anything else?"\n'
                'required = false\n')
    db = Database(sqlite_url)
    with db.write() as session:
        sync_study(session, load_study_definition(study_file), load_stimulus_set(fake_set))
    with TestClient(create_app(make_settings(tmp_path, sqlite_url, study_file), db)) as client:
        person = Person(client.app)
        person.begin()
        person.play_all()
        page = person.follow("/questionnaire").text
    db.dispose()
    assert "Any comments (optional)?</label>" in page  # not "(optional)? (optional)"
    assert 'Anything else? <span class="muted">(optional)</span></label>' in page
    assert page.count("(optional)") == 2
    # The bundled study's optional question no longer names itself optional.
    default = load_study_definition(DEFAULT_STUDY_FILE)
    optional = [q for q in default.questionnaire if not q.required]
    assert optional and all("optional" not in q.question.lower() for q in optional)


def test_favicon_is_served(sqlite_env: Env) -> None:
    for url in ("/favicon.ico", "/static/favicon.svg"):
        response = sqlite_env.client.get(url)
        assert response.status_code == 200 and response.headers["content-type"].startswith("image/svg")
        assert response.content.startswith(b"<svg")
    page = sqlite_env.client.get("/study/test-study")
    assert 'rel="icon" href="/static/favicon.svg' in page.text


def test_instructions_picture_is_a_practice_frame(sqlite_env: Env) -> None:
    env = sqlite_env
    person = Person(env.client.app)
    assert person.start_direct().status_code == 303
    assert person.consent().status_code == 303
    page = person.follow("/instructions").text
    assert 'src="/study/test-study/illustration.png"' in page
    picture = person.client.get("/study/test-study/illustration.png")
    assert picture.status_code == 200 and picture.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert list((env.settings.data_dir / "illustrations").glob("test-study-*.png"))


def test_picture_frame_is_the_one_with_the_robots_apart() -> None:
    """Four discs on a plain floor: packed together in the first frames, apart in frame 3."""
    def frame(centres: list[tuple[int, int]]) -> np.ndarray:
        image = np.full((120, 120, 3), 250, np.uint8)
        yy, xx = np.mgrid[:120, :120]
        for cx, cy in centres:
            image[(xx - cx) ** 2 + (yy - cy) ** 2 <= 36] = (62, 110, 180)
        return image

    packed = [(55, 55), (62, 55), (55, 62), (62, 62)]
    loose = [(52, 52), (68, 52), (52, 68), (68, 68)]  # 4 px between discs
    apart = [(20, 20), (100, 20), (20, 100), (100, 100)]
    frames = [frame(packed), frame(packed), frame(loose), frame(apart), frame(loose)]
    assert pick_frame_index(frames) == 3
