"""Bad input gets a clear 4xx with a "detail" message, never a 500, and changes nothing saved."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from app.errors import Msg
from app.storage.models import Answer, Participant
from tests.app.flow import Person
from tests.app.study_env import Env


def snapshot(env: Env) -> list[tuple]:
    with env.db.read() as s:
        return [(a.trial_id, a.choice_label, a.confidence, a.score, a.idempotency_key)
                for a in s.scalars(select(Answer).order_by(Answer.id))]


@pytest.fixture
def ready(env: Env) -> tuple[Env, Person, str]:
    """A participant with one stored answer and the next trial issued."""
    person = Person(env.client.app)
    person.begin()
    first = person.trial().json()["trial"]["token"]
    assert person.answer(first, 1, key="first-answer-key").status_code == 200
    current = person.trial().json()["trial"]["token"]
    return env, person, current


@pytest.mark.parametrize(("change", "message"), [
    ({"choice": 9}, "choice 9 is not one of the agent numbers"),
    ({"choice": 0}, "choice 0 is not one of the agent numbers"),
    ({"confidence": 101}, "confidence must be between 0 and 100 (got 101)"),
    ({"confidence": -1}, "confidence must be between 0 and 100 (got -1)"),
    ({"confidence": "very"}, "confidence: Input should be a valid integer"),
    ({"choice": None}, "choice: Input should be a valid integer"),
    ({"idempotency_key": "x"}, "idempotency_key: String should have at least 8 characters"),
    ({"idempotency_key": "bad key with spaces"}, "idempotency_key: String should match pattern"),
    ({"video_time": -1}, "video_time: Input should be greater than or equal to 0"),
    ({"video_time": 30}, "past the end"),
    ({"surprise": 1}, "surprise: Extra inputs are not permitted"),
])
def test_bad_answer_fields(ready, change: dict, message: str) -> None:  # noqa: ANN001
    env, person, token = ready
    before = snapshot(env)
    body = {"idempotency_key": "good-key-12345", "choice": 1, "confidence": 50, "video_time": 0.5}
    body.update(change)
    response = person.client.post(f"{person.base}/api/trials/{token}/answer", json=body,
                                  headers=person.api_headers())
    assert 400 <= response.status_code < 500
    assert message in response.json()["detail"]
    assert snapshot(env) == before
    # The trial is still open and can be answered properly afterwards.
    assert person.answer(token, 2).status_code == 200


def test_second_answer_to_same_trial(ready) -> None:  # noqa: ANN001
    env, person, token = ready
    assert person.answer(token, 3, key="key-one-aaaa").status_code == 200
    before = snapshot(env)
    second = person.answer(token, 4, key="key-two-bbbb")
    assert second.status_code == 409 and second.json()["detail"] == Msg.ALREADY_ANSWERED
    retry = person.answer(token, 4, key="key-one-aaaa")  # same key: the stored answer comes back
    assert retry.status_code == 200 and retry.json()["replayed"] and retry.json()["choice"] == 3
    assert snapshot(env) == before


def test_unknown_trial_and_another_participants_trial(ready) -> None:  # noqa: ANN001
    env, person, token = ready
    before = snapshot(env)
    other = Person(env.client.app)
    other.begin()
    theirs = other.trial().json()["trial"]["token"]
    for bad in ("0000000000000000", theirs, "not-a-token", "x" * 64):
        response = person.answer(bad, 1)
        assert response.status_code == 404 and response.json()["detail"] == Msg.UNKNOWN_TRIAL
        assert person.stop(bad).status_code == 404
    assert person.client.post(f"{person.base}/api/trials/{'y' * 65}/answer", json={},
                              headers=person.api_headers()).status_code == 422
    assert snapshot(env) == before


def test_trial_not_yet_issued(ready) -> None:  # noqa: ANN001
    env, person, _ = ready
    with env.db.read() as s:
        from app.storage.models import Trial

        participant = s.scalars(select(Participant).order_by(Participant.id)).first()
        later = s.scalar(select(Trial.token).where(Trial.participant_id == participant.id,
                                                   Trial.position == 2))
    response = person.answer(later, 1)
    assert response.status_code == 409 and response.json()["detail"] == Msg.NOT_ISSUED


def test_missing_session_and_csrf(ready) -> None:  # noqa: ANN001
    env, person, token = ready
    before = snapshot(env)
    stranger = Person(env.client.app)
    response = stranger.answer(token, 1)
    assert response.status_code == 401 and response.json()["detail"] == Msg.NO_SESSION
    no_csrf = person.client.post(f"{person.base}/api/trials/{token}/answer",
                                 json={"idempotency_key": "k" * 10, "choice": 1, "confidence": 5})
    assert no_csrf.status_code == 403 and no_csrf.json()["detail"] == Msg.BAD_CSRF
    form = person.post_form("/questionnaire", {"csrf_token": "forged", "a_differences": "x"})
    assert form.status_code == 403 and "did not come from this site" in form.text
    assert snapshot(env) == before


def test_malformed_json_and_wrong_types(ready) -> None:  # noqa: ANN001
    env, person, token = ready
    url = f"{person.base}/api/trials/{token}/answer"
    broken = person.client.post(url, content=b"{not json", headers={
        **person.api_headers(), "Content-Type": "application/json"})
    assert broken.status_code == 422 and "JSON" in broken.json()["detail"]
    listed = person.client.post(url, json=[1, 2], headers=person.api_headers())
    assert listed.status_code == 422 and listed.json()["detail"]


def test_bad_entry_links(env: Env) -> None:
    person = Person(env.client.app)
    bad_worker = person.get("", assignmentId="A1", hitId="H1", workerId="<script>",
                            turkSubmitTo="https://www.mturk.com")
    assert bad_worker.status_code == 422 and "invalid workerId" in bad_worker.text
    assert "<script>" not in bad_worker.text
    missing = person.get("", assignmentId="A1", hitId="H1", turkSubmitTo="https://www.mturk.com")
    assert missing.status_code == 422 and "missing workerId" in missing.text
    bad_submit = person.get("", assignmentId="A1", hitId="H1", workerId="W1",
                            turkSubmitTo="javascript:alert(1)")
    assert bad_submit.status_code == 422 and "turkSubmitTo" in bad_submit.text
    assert person.get("/../../etc").status_code == 404
    unknown = Person(env.client.app, slug="no-such-study").get()
    assert unknown.status_code == 404 and "no study at this address" in unknown.text
    with env.db.read() as s:
        assert s.scalars(select(Participant)).first() is None


def test_pages_out_of_order_redirect_not_error(env: Env) -> None:
    person = Person(env.client.app)
    assert person.get("/task").status_code == 401  # no session yet: a page, not a traceback
    person.start_direct()
    for page in ("/task", "/questionnaire", "/done", "/instructions"):
        response = person.get(page)
        assert response.status_code == 303 and response.headers["location"].endswith("/consent")
    csrf = person.page_csrf("/consent")
    response = person.post_form("/questionnaire", {"csrf_token": csrf, "a_differences": "x"})
    assert response.status_code == 303 and response.headers["location"].endswith("/consent")
    assert person.trial().json()["trial"] is None  # not in the task yet: no trial issued
