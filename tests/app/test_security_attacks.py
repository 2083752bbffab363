"""The attacks of issue 19 on the participant's side, replayed over HTTP: each test first does what
the attacker did, then checks that it no longer works and that the honest participant is untouched.
(The researcher's side and the server's start: ``test_security_researcher.py``; the form-action
and cross-site cases in real Chromium: ``test_security_browser.py``.)"""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.errors import Invalid, Msg
from app.participant.entry import parse_entry
from app.settings import Settings
from app.storage.models import (
    Answer,
    Participant,
    ParticipantStatus,
    ResearcherSession,
    WorkerIdentity,
)
from app.web.main import content_security_policy
from tests.app.flow import START, Person
from tests.app.researcher_client import signed_in
from tests.app.route_table import fill, routes
from tests.app.study_env import Env

SANDBOX = "https://workersandbox.mturk.com"


def _count(env: Env, model) -> int:  # noqa: ANN001
    with env.db.read() as s:
        return s.scalar(select(func.count()).select_from(model))


def _victim_with_two_answers(env: Env, **entry: str) -> Person:
    victim = Person(env.client.app)
    if entry:
        assert victim.get("", **entry).status_code == 303
    else:
        assert victim.enter_mturk(worker="WVICTIM", assignment="AVICTIM").status_code == 303
    assert victim.consent().status_code == 303 and victim.pass_check().status_code == 303
    victim.page_csrf("/task")
    for _ in range(2):
        token = victim.trial().json()["trial"]["token"]
        assert victim.answer(token, 1).status_code == 200
    return victim


def _snapshot(env: Env) -> tuple:
    with env.db.read() as s:
        p = s.scalars(select(Participant)).one()
        i = s.scalars(select(WorkerIdentity)).one()
        return (p.session_token_hash, p.status, p.last_seen_at, i.assignment_id, i.hit_id,
                i.turk_submit_to, i.prolific_session_id)


# ---------------------------------------------------------------- 1. session takeover by worker id

def test_a_known_worker_id_with_another_assignment_does_not_take_the_session(env: Env) -> None:
    victim = _victim_with_two_answers(env)
    before = _snapshot(env)
    attacker = Person(env.client.app)  # no cookie; knows the worker id only
    attempt = attacker.get("", workerId="WVICTIM", assignmentId="ANYTHING", hitId="H",
                           turkSubmitTo=SANDBOX)
    assert attempt.status_code == 409 and "another assignment" in attempt.text
    assert "set-cookie" not in attempt.headers
    # Nothing of the victim's changed: not the session, not the stored ids.
    assert _snapshot(env) == before
    state = victim.client.get(victim.base + "/api/state")
    assert state.status_code == 200 and state.json()["answered"] == 2
    # The attacker has no session to withdraw (the victim's answers stay).
    assert attacker.post_form("/withdraw", {"csrf_token": "x"}).status_code in (401, 403)
    assert _count(env, Answer) == 2
    # The victim finishes, and the completion form carries their own assignment.
    victim.play_all()
    assert victim.questionnaire().status_code == 303
    done = victim.follow("/done").text
    assert 'name="assignmentId" value="AVICTIM"' in done


def test_a_known_prolific_id_without_its_session_id_does_not_take_the_session(env: Env) -> None:
    ids = {"PROLIFIC_PID": "PVICTIM", "STUDY_ID": "S1", "SESSION_ID": "SESSVICTIM"}
    victim = _victim_with_two_answers(env, **ids)
    before = _snapshot(env)
    for forged in ({"PROLIFIC_PID": "PVICTIM"}, {"PROLIFIC_PID": "PVICTIM", "STUDY_ID": "S1",
                                                  "SESSION_ID": "SESSOTHER"}):
        attempt = Person(env.client.app).get("", **forged)
        assert attempt.status_code == 409 and "another Prolific session" in attempt.text
        assert "set-cookie" not in attempt.headers
    assert _snapshot(env) == before
    assert victim.client.get(victim.base + "/api/state").json()["answered"] == 2


@pytest.mark.parametrize("platform", ["mturk", "prolific"])
def test_the_participant_resumes_in_another_browser_with_their_own_ids(env: Env,
                                                                       platform: str) -> None:
    ids = ({"workerId": "WOWN", "assignmentId": "AOWN", "hitId": "H1", "turkSubmitTo": SANDBOX}
           if platform == "mturk" else
           {"PROLIFIC_PID": "POWN", "STUDY_ID": "S1", "SESSION_ID": "SESSOWN"})
    first = _victim_with_two_answers(env, **ids)
    other_browser = Person(env.client.app)
    entry = other_browser.get("", **ids)
    assert entry.status_code == 303 and "/task" in entry.headers["location"]
    assert "set-cookie" in entry.headers
    other_browser.page_csrf("/task")
    assert other_browser.client.get(other_browser.base + "/api/state").json()["answered"] == 2
    # One session at a time: the browser left behind now needs the link again.
    assert first.client.get(first.base + "/api/state").status_code == 401
    other_browser.play_all()
    assert other_browser.questionnaire().status_code == 303
    assert _count(env, Participant) == 1


def test_a_reaccepted_hit_in_the_same_browser_moves_the_session_to_the_new_assignment(env: Env) -> None:
    person = Person(env.client.app)
    assert person.enter_mturk(worker="WBACK", assignment="AFIRST").status_code == 303
    # Returned the HIT and accepted it again: same browser (cookie), a new assignment.
    assert person.enter_mturk(worker="WBACK", assignment="ASECOND").status_code == 303
    with env.db.read() as s:
        assert s.scalars(select(WorkerIdentity)).one().assignment_id == "ASECOND"
    # ... and from then on only the new assignment resumes it without the cookie.
    assert Person(env.client.app).enter_mturk(worker="WBACK", assignment="AFIRST").status_code == 409
    assert Person(env.client.app).enter_mturk(worker="WBACK", assignment="ASECOND").status_code == 303


# ------------------------------------------------------------------ 2. turkSubmitTo check bypass

BYPASSES = [
    "https://evil.example\\@www.mturk.com",    # Python reads www.mturk.com, Chromium evil.example
    "https://evil.example%5C@www.mturk.com",
    "https://evil.example@www.mturk.com",
    "https://user:pass@www.mturk.com",
    "https://www.mturk.com@evil.example",
    "https://www.mturk.com.evil.example",
    "https://www.mturk.com.",
    "https://www.mturk.com:8443",
    "https://www.mturk.com/mturk/../../evil",
    "https://www.mturk.com/?x=1",
    "https://www.mturk.com#x",
    "https://www.mturk.com\t",
    "https://www.mturk.com\n.evil.example",
    " https://www.mturk.com",
    "https://www.mturk.com\x00",
    "http://www.mturk.com",
    "//www.mturk.com",
    "https:/www.mturk.com",
    "https://www.mturk.com\u3002evil.example",
    "https://xn--www-mturk.com",
    "javascript:alert(1)",
]


@pytest.mark.parametrize("value", BYPASSES)
@pytest.mark.parametrize("development", [False, True], ids=["production", "development"])
def test_turk_submit_to_accepts_only_an_allowed_https_host(value: str, development: bool) -> None:
    query = {"assignmentId": "A1", "hitId": "H1", "workerId": "W1", "turkSubmitTo": value}
    with pytest.raises(Invalid, match="turkSubmitTo"):
        parse_entry(query, allowed_turk_hosts=["www.mturk.com", "workersandbox.mturk.com"],
                    development=development)


def test_turk_submit_to_keeps_the_real_hosts() -> None:
    hosts = ["www.mturk.com", "workersandbox.mturk.com"]
    for value, mode in (("https://www.mturk.com", "live"), ("https://www.mturk.com/", "live"),
                        ("https://workersandbox.mturk.com", "sandbox")):
        params = parse_entry({"assignmentId": "A1", "hitId": "H1", "workerId": "W1",
                              "turkSubmitTo": value}, allowed_turk_hosts=hosts, development=False)
        assert params.turk_submit_to == value.rstrip("/") and params.mode == mode
    # Development also takes a local test page, and nothing else outside the list.
    local = parse_entry({"assignmentId": "A1", "hitId": "H1", "workerId": "W1",
                         "turkSubmitTo": "http://127.0.0.1:9000"}, allowed_turk_hosts=hosts,
                        development=True)
    assert local.turk_submit_to == "http://127.0.0.1:9000"
    with pytest.raises(Invalid):
        parse_entry({"assignmentId": "A1", "hitId": "H1", "workerId": "W1",
                     "turkSubmitTo": "http://127.0.0.1:9000"}, allowed_turk_hosts=hosts,
                    development=False)
    with pytest.raises(Invalid):
        parse_entry({"assignmentId": "A1", "hitId": "H1", "workerId": "W1",
                     "turkSubmitTo": "https://evil.example"}, allowed_turk_hosts=hosts,
                    development=True)


def test_the_bypass_link_is_refused_in_production_and_stores_nothing(sqlite_env: Env) -> None:
    settings = sqlite_env.client.app.state.site.settings
    settings.env = "production"
    try:
        response = Person(sqlite_env.client.app).get(
            "", assignmentId="A1", hitId="H1", workerId="W1",
            turkSubmitTo="https://evil.example\\@www.mturk.com")
    finally:
        settings.env = "development"
    assert response.status_code == 422 and "turkSubmitTo" in response.text
    assert "set-cookie" not in response.headers and _count(sqlite_env, Participant) == 0


def test_csp_limits_where_forms_may_post(sqlite_env: Env) -> None:
    production = Settings(_env_file=None, env="production")
    policy = content_security_policy(production)
    assert "form-action 'self' https://www.mturk.com https://workersandbox.mturk.com" in policy
    assert "evil" not in policy and "http:" not in policy and "*" not in policy.split("form-action")[1]
    header = Person(sqlite_env.client.app).get().headers["content-security-policy"]
    assert "form-action 'self' https://www.mturk.com https://workersandbox.mturk.com" in header


# ---------------------------------------------------------------------------- 3. answers travel
# (aliases: test_media.py; pools and flags: test_security_answers.py; labels per condition:
# tests/training/test_stimuli.py)

# ------------------------------------------------------------------- 4. cross-site POST to /start

def test_cross_site_post_to_start_does_not_replace_the_participants_cookie(sqlite_env: Env) -> None:
    env = sqlite_env
    victim = Person(env.client.app)
    victim.begin()
    before = _count(env, Participant)
    # The attacker's page holds a start token (the welcome page is public) and posts it from its
    # own origin. Over plain HTTP the victim's SameSite=Lax cookie stays behind, so the old /start
    # saw a newcomer and set a new cookie over the victim's.
    token = START.search(Person(env.client.app).get().text).group(1)
    for headers in ({"Origin": "http://evil.example"},
                    {"Origin": "null"},
                    {"Sec-Fetch-Site": "cross-site"},
                    {"Sec-Fetch-Site": "same-site", "Origin": "http://sub.testserver"}):
        forged = TestClient(env.client.app, raise_server_exceptions=False).post(
            victim.base + "/start", data={"start_token": token}, headers=headers,
            follow_redirects=False)
        assert forged.status_code == 403 and Msg.CROSS_SITE in forged.text
        assert "set-cookie" not in forged.headers
    assert _count(env, Participant) == before
    assert victim.follow("/next").url.path.endswith("/task")  # the victim is where they were
    # The site's own form (same origin, as a browser sends it) still starts a session.
    own = Person(env.client.app)
    token = START.search(own.get().text).group(1)
    started = own.client.post(own.base + "/start", data={"start_token": token},
                              headers={"Origin": "http://testserver", "Sec-Fetch-Site": "same-origin"},
                              follow_redirects=False)
    assert started.status_code == 303 and "set-cookie" in started.headers


def test_every_state_changing_route_refuses_a_cross_site_request(sqlite_env: Env) -> None:
    env = sqlite_env
    person = Person(env.client.app)
    person.begin()
    trial = person.trial().json()["trial"]["token"]
    researcher = signed_in(env.client.app)
    posts = [p for m, p in routes(env.client.app) if m in ("POST", "PUT", "PATCH", "DELETE")]
    assert len(posts) >= 9
    for path in posts:
        url = fill(path, env.study.slug).replace("0" * 16, trial)
        client = researcher if path.startswith("/researcher") else person.client
        # Even with the right CSRF token in hand, a request another site sends is refused.
        response = client.post(url, data={"csrf_token": person.csrf, "decision": "agree"},
                               headers={"Origin": "https://evil.example",
                                        "X-CSRF-Token": person.csrf or ""})
        assert response.status_code == 403, (path, response.status_code)
    with env.db.read() as s:
        assert s.scalar(select(func.count()).select_from(Answer)) == 0
        assert s.scalar(select(func.count()).select_from(ResearcherSession)) == 1
    assert researcher.get("/researcher", follow_redirects=False).status_code == 200


def test_refused_pages_name_no_participant(sqlite_env: Env) -> None:
    """The refusal of finding 1 says nothing about the session it protects."""
    victim = _victim_with_two_answers(sqlite_env)
    with sqlite_env.db.read() as s:
        public_id = s.scalars(select(Participant)).one().public_id
        assert s.scalars(select(Participant)).one().status == ParticipantStatus.IN_PROGRESS
    page = Person(sqlite_env.client.app).enter_mturk(worker="WVICTIM", assignment="AOTHER").text
    assert public_id not in page and "AVICTIM" not in page and "answered" not in page
    assert re.search(r"<h1>Session already open</h1>", page)
    assert victim.client.get(victim.base + "/api/state").status_code == 200
