"""Bad input, by hand: forged or malformed ids, sessions, signatures and platform parameters get a
clear 4xx and store nothing; HTML and script typed by a participant are escaped on every page that
shows them (participant and researcher pages) and served as a download, never as a page."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.errors import Msg
from app.storage.models import Answer, Participant, WorkerIdentity
from tests.app.flow import Person
from tests.app.researcher_client import sign_in
from tests.app.study_env import Env

SCRIPT = '<script>alert("x")</script><img src=x onerror=alert(1)>"\'&'


def _counts(env: Env) -> tuple[int, int, int]:
    with env.db.read() as s:
        return tuple(s.scalar(select(func.count()).select_from(t))
                     for t in (Participant, WorkerIdentity, Answer))


def _message_page(response, status: int, text: str) -> None:  # noqa: ANN001
    assert response.status_code == status, (response.status_code, response.text[:300])
    assert text in response.text and "<h1>" in response.text and "Traceback" not in response.text


@pytest.mark.parametrize(("params", "status", "text"), [
    ({"assignmentId": "A" * 129, "hitId": "H", "workerId": "W", "turkSubmitTo": "https://www.mturk.com"},
     422, "invalid assignmentId"),
    ({"assignmentId": "A1", "hitId": "H1", "workerId": "W' OR 1=1 --",
      "turkSubmitTo": "https://www.mturk.com"}, 422, "invalid workerId"),
    ({"assignmentId": "A1", "hitId": "H1", "workerId": "Wörker", "turkSubmitTo": "https://www.mturk.com"},
     422, "invalid workerId"),
    ({"assignmentId": "A1", "workerId": "W1", "turkSubmitTo": "https://www.mturk.com"}, 422,
     "missing hitId"),
    ({"assignmentId": "A1", "hitId": "H1", "workerId": "W1"}, 422, "missing turkSubmitTo"),
    ({"assignmentId": "A1", "hitId": "H1", "workerId": "W1",
      "turkSubmitTo": "https://www.mturk.com/x?next=https://evil.example"}, 422, "turkSubmitTo"),
    ({"assignmentId": "A1", "hitId": "H1", "workerId": "W1", "turkSubmitTo": "ftp://www.mturk.com"},
     422, "turkSubmitTo"),
    ({"assignmentId": "A1", "hitId": "H1", "workerId": "W1", "turkSubmitTo": "//evil.example"},
     422, "turkSubmitTo"),
    ({"PROLIFIC_PID": "<b>x</b>", "STUDY_ID": "S", "SESSION_ID": "X"}, 422, "invalid PROLIFIC_PID"),
    ({"PROLIFIC_PID": "", "STUDY_ID": "S"}, 422, "missing PROLIFIC_PID"),
])
def test_malformed_platform_parameters(sqlite_env: Env, params: dict, status: int, text: str) -> None:
    response = Person(sqlite_env.client.app).get("", **params)
    _message_page(response, status, text)
    assert "<b>x</b>" not in response.text and "OR 1=1" not in response.text
    assert _counts(sqlite_env) == (0, 0, 0)


def test_mturk_preview_stores_nothing_whatever_else_it_carries(sqlite_env: Env) -> None:
    response = Person(sqlite_env.client.app).get("", assignmentId="ASSIGNMENT_ID_NOT_AVAILABLE",
                                                 hitId="H1", workerId="W1", turkSubmitTo="x")
    assert response.status_code == 200 and "set-cookie" not in response.headers
    assert _counts(sqlite_env) == (0, 0, 0)


def test_production_accepts_only_mturk_submit_hosts(sqlite_env: Env) -> None:
    settings = sqlite_env.client.app.state.site.settings
    settings.env = "production"
    try:
        for host in ("http://www.mturk.com", "https://www.mturk.com.evil.example",
                     "https://evil.example"):
            response = Person(sqlite_env.client.app).get(
                "", assignmentId="A1", hitId="H1", workerId="W1", turkSubmitTo=host)
            _message_page(response, 422, "turkSubmitTo")
        ok = Person(sqlite_env.client.app).get("", assignmentId="A1", hitId="H1", workerId="W1",
                                               turkSubmitTo="https://www.mturk.com")
        assert ok.status_code == 303
    finally:
        settings.env = "development"


@pytest.mark.parametrize("cookie", [b"forged", b"x" * 5000, "é".encode(), b"", b"a;b=c", b"\t",
                                    b"\xff\xfe"])
def test_forged_session_cookies(sqlite_env: Env, cookie: bytes) -> None:
    person = Person(sqlite_env.client.app)
    person.begin()
    token = person.trial().json()["trial"]["token"]
    other = TestClient(sqlite_env.client.app, raise_server_exceptions=False)
    header = {"Cookie": b"leaderid_session=" + cookie}
    for response in (other.get("/study/test-study/api/trial", headers=header),
                     other.post(f"/study/test-study/api/trials/{token}/answer", headers={
                         **header, "X-CSRF-Token": person.csrf},
                         json={"idempotency_key": "k" * 10, "choice": 1, "confidence": 5})):
        assert response.status_code in (401, 403, 422), response.status_code
        assert response.json()["detail"]
    page = other.get("/study/test-study/task", follow_redirects=False, headers=header)
    assert page.status_code in (401, 303) and "Traceback" not in page.text
    assert _counts(sqlite_env)[2] == 0


@pytest.mark.parametrize("token", ["../../etc/passwd", "%2e%2e%2f", "0" * 64, "\u202e",
                                   "1' OR '1'='1", "<script>"])
def test_forged_trial_tokens(sqlite_env: Env, token: str) -> None:
    person = Person(sqlite_env.client.app)
    person.begin()
    from urllib.parse import quote

    response = person.answer(quote(token, safe=""), 1)
    assert response.status_code in (404, 422) and len(response.json()["detail"]) > 20
    assert "<script>" not in response.text
    assert _counts(sqlite_env)[2] == 0


def test_forged_media_signatures(sqlite_env: Env) -> None:
    person = Person(sqlite_env.client.app)
    person.begin()
    url = person.trial().json()["trial"]["video"]["webm"]
    path, query = url.split("?")
    e, s = (part.split("=")[1] for part in query.split("&"))
    for forged in (f"{path}?e={e}&s={'0' * 32}", f"{path}?e={int(e) + 1}&s={s}",
                   f"{path}?e=1&s={s}", f"{path}?e=%C2%B2&s={s}", f"{path}?e={e}&s=%C3%A9",
                   f"{path}?e={e}", path):
        response = person.client.get(forged)
        assert response.status_code == 403 and response.json()["detail"] == Msg.MEDIA_FORBIDDEN
    assert person.client.get(url).status_code == 200


def test_script_in_free_text_is_escaped_everywhere(sqlite_env: Env) -> None:
    env = sqlite_env
    person = Person(env.client.app)
    person.begin()
    person.play_all()
    csrf = person.page_csrf("/questionnaire")
    too_long = SCRIPT + "x" * 2000
    again = person.post_form("/questionnaire", {"csrf_token": csrf, "a_differences": too_long})
    assert again.status_code == 422 and "please shorten it" in again.text
    pages = [again]
    assert person.questionnaire(SCRIPT).status_code == 303
    pages.append(person.follow("/done"))
    researcher = TestClient(env.client.app, raise_server_exceptions=False)
    assert sign_in(researcher, "test-researcher-token").status_code == 303
    pages += [researcher.get("/researcher"), researcher.get(f"/researcher/studies/{env.study.slug}")]
    for page in pages:
        assert "<script>alert" not in page.text and "onerror=alert(1)>" not in page.text
    assert "&lt;script&gt;alert(&#34;x&#34;)&lt;/script&gt;" in again.text
    with env.db.read() as s:
        assert s.scalar(select(Participant.questionnaire))["differences"] == SCRIPT  # stored as typed
    export = researcher.get(f"/researcher/studies/{env.study.slug}/export/participants.csv")
    assert export.headers["content-type"].startswith("text/csv")
    assert export.headers["content-disposition"].startswith("attachment")
    assert export.headers["x-content-type-options"] == "nosniff"
    assert "script-src 'self'" in export.headers["content-security-policy"]
