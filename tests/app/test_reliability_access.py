"""Access: every route that is not explicitly public refuses a request without the researcher's
sign-in (the test walks the app's route table, so a route added later cannot be forgotten); every
state-changing request needs its CSRF token; cookies are HttpOnly and SameSite, Secure behind HTTPS;
new sessions are rate-limited per address, and oversized bodies are refused."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from starlette.websockets import WebSocketDisconnect
from uvicorn.middleware.proxy_headers import ProxyHeadersMiddleware

from app.errors import Msg
from app.storage.models import Answer, Participant
from app.web.limits import RateLimiter, address_key
from tests.app.flow import Person
from tests.app.researcher_client import signed_in
from tests.app.route_table import ABSENT_HERE, PATH_VALUES, fill, routes
from tests.app.study_env import Env

# (method, path) a person may open without the researcher's sign-in. A new route is refused by
# the test below until it is listed here, or it asks for the sign-in.
PARTICIPANT_PREFIX = "/study/{slug}"
PUBLIC = {("GET", "/researcher/sign-in"), ("POST", "/researcher/sign-in"),
          ("GET", "/openapi.json"), ("HEAD", "/openapi.json"),
          ("GET", "/favicon.ico")}  # the site's icon, as public as /static
def refused(response) -> bool:  # noqa: ANN001
    if response.status_code in (401, 403):
        return True
    return response.status_code == 303 and response.headers["location"] == "/researcher/sign-in"


def test_every_non_public_route_needs_the_researcher_sign_in(sqlite_env: Env) -> None:
    env = sqlite_env
    app = env.client.app
    slug = env.study.slug
    participant = Person(app)
    participant.begin()
    researcher = signed_in(app)
    checked = []
    for method, path in routes(app):
        if path.startswith(PARTICIPANT_PREFIX) or path == "/static" or (method, path) in PUBLIC:
            continue
        url = fill(path, slug)
        checked.append((method, path))
        for who, client in (("nobody", TestClient(app, raise_server_exceptions=False)),
                            ("a participant", participant.client)):
            response = client.request(method, url, follow_redirects=False)
            assert refused(response), f"{method} {path} answered {response.status_code} to {who}"
            assert "true_leader" not in response.text and "trials.csv" not in response.text
        if method == "GET":
            # The same request signed in works: the refusal was the sign-in's.
            response = researcher.get(url, follow_redirects=False)
            expected = 404 if path in ABSENT_HERE else 200
            assert response.status_code == expected, f"{method} {path}: {response.status_code}"
    exports = [p for _, p in checked if "export" in p]
    assert exports and ("GET", "/researcher") in checked and len(checked) >= 4
    # Every export file, not only the one the route table walk used.
    from app.researcher.study_pages import FILES

    for name in FILES:
        if name.startswith("human-vs-ai"):
            continue  # needs the bundled observer; the same route and dependency as the others
        url = f"/researcher/studies/{slug}/export/{name}"
        assert refused(TestClient(app, raise_server_exceptions=False).get(url, follow_redirects=False))
        assert refused(participant.client.get(url, follow_redirects=False))


def test_participant_api_needs_the_participant_session(sqlite_env: Env) -> None:
    app = sqlite_env.client.app
    nobody = TestClient(app, raise_server_exceptions=False)
    api = [(m, p) for m, p in routes(app) if p.startswith(PARTICIPANT_PREFIX + "/api/")]
    assert len(api) >= 4
    for method, path in api:
        if method == "WEBSOCKET":  # a socket without the session is closed before anything is sent
            url = fill(path, sqlite_env.study.slug)
            with (nobody.websocket_connect(url, headers={"origin": "http://testserver"}) as socket,
                  pytest.raises(WebSocketDisconnect) as closed):
                socket.receive_json()
            assert closed.value.code == 4401, (path, closed.value.code)
            continue
        response = nobody.request(method, fill(path, sqlite_env.study.slug), json={})
        assert response.status_code in (401, 403, 422), (method, path, response.status_code)
        if response.status_code != 422:
            assert response.json()["detail"] == Msg.NO_SESSION


def _counts(env: Env) -> tuple[int, int]:
    with env.db.read() as s:
        return (s.scalar(select(func.count()).select_from(Participant)),
                s.scalar(select(func.count()).select_from(Answer)))


def test_every_state_changing_request_needs_its_csrf_token(sqlite_env: Env) -> None:
    env = sqlite_env
    app = env.client.app
    slug = env.study.slug
    person = Person(app)
    person.begin()
    token = person.trial().json()["trial"]["token"]
    PATH_VALUES["trial_token"] = token
    researcher = signed_in(app)
    before = _counts(env)
    posts = [p for m, p in routes(app) if m in ("POST", "PUT", "PATCH", "DELETE")]
    assert len(posts) >= 9
    try:
        for path in posts:
            url = fill(path, slug)
            client = researcher if path.startswith("/researcher") else person.client
            # A forged form with the cookie but not the page's token. (No Origin header: a
            # browser that names another site is refused before the token is even read, see
            # test_security_attacks.py; this is what a client sending no Origin meets.)
            for fields in ({}, {"csrf_token": "forged", "start_token": "1.forged",
                                "form_token": "1.forged", "decision": "agree",
                                "consent_version": "v1", "q_stop": "0", "a_differences": "x",
                                "token": "test-researcher-token"}):
                response = client.post(url, data=fields, follow_redirects=False)
                assert response.status_code in (403, 422), (path, fields, response.status_code)
                if response.status_code == 422:  # the JSON API: a form is not even its body
                    body = ({"video_time": 0.5} if path.endswith("/stop") else
                            {"idempotency_key": "k" * 10, "choice": 1, "confidence": 5})
                    forged = client.post(url, json=body, headers={"X-CSRF-Token": "forged"})
                    assert forged.status_code == 403 and forged.json()["detail"] == Msg.BAD_CSRF
    finally:
        PATH_VALUES["trial_token"] = "0" * 16
    assert _counts(env) == before
    assert person.answer(token, 1).status_code == 200  # with its token the same request works


def _cookie(response, name: str) -> str:  # noqa: ANN001
    found = [c for c in response.headers.get_list("set-cookie") if c.startswith(name + "=")]
    assert found, response.headers
    return found[0].lower()


def test_cookies_httponly_samesite_and_secure_behind_https(sqlite_env: Env) -> None:
    app = sqlite_env.client.app
    plain = Person(app).enter_mturk()
    cookie = _cookie(plain, "leaderid_session")
    assert "httponly" in cookie and "samesite=lax" in cookie and "secure" not in cookie
    # Behind a TLS proxy: serve runs uvicorn with proxy headers, which rewrites the scheme.
    proxied = TestClient(ProxyHeadersMiddleware(app, trusted_hosts="*"),
                         raise_server_exceptions=False)
    entry = proxied.get("/study/test-study", follow_redirects=False, params={
        "assignmentId": "A1", "hitId": "H1", "workerId": "WPROXY1",
        "turkSubmitTo": "https://workersandbox.mturk.com"}, headers={"X-Forwarded-Proto": "https"})
    cookie = _cookie(entry, "leaderid_session")
    # SameSite=None so that it works inside MTurk's iframe; every change needs a CSRF token.
    assert "httponly" in cookie and "secure" in cookie and "samesite=none" in cookie
    assert "partitioned" in cookie
    form = re.search(r'name="form_token" value="([^"]+)"', proxied.get(
        "/researcher/sign-in", headers={"X-Forwarded-Proto": "https"}).text).group(1)
    signed = proxied.post("/researcher/sign-in", data={"form_token": form,
                          "token": "test-researcher-token"}, follow_redirects=False,
                          headers={"X-Forwarded-Proto": "https"})
    cookie = _cookie(signed, "leaderid_researcher")
    assert "httponly" in cookie and "samesite=strict" in cookie and "secure" in cookie
    sqlite_env.client.app.state.site.settings.cookie_secure = True  # forced by the settings
    try:
        assert "secure" in _cookie(Person(app).enter_mturk(), "leaderid_session")
    finally:
        sqlite_env.client.app.state.site.settings.cookie_secure = None


def test_new_sessions_are_rate_limited_per_address(sqlite_env: Env) -> None:
    env = sqlite_env
    app = env.client.app
    site = app.state.site
    site.entry_limiter = RateLimiter(3, 3600)
    workers = [f"WRATE{i}" for i in range(3)]
    for worker in workers:
        assert Person(app).enter_mturk(worker=worker, assignment="A" + worker).status_code == 303
    flood = Person(app).enter_mturk(worker="WRATE-BOT")
    assert flood.status_code == 429
    assert "Too many new sessions" in flood.text and "minutes" in flood.text
    assert "set-cookie" not in flood.headers
    direct = Person(app)
    assert direct.start_direct().status_code == 429
    assert _counts(env)[0] == 3  # the refused ones stored nothing
    # A returning worker (another browser, no cookie, the same assignment) is not a new session.
    assert Person(app).enter_mturk(worker=workers[0], assignment="A" + workers[0]).status_code == 303
    # Another address has its own allowance.
    other = Person(app)
    other.client = TestClient(app, raise_server_exceptions=False, client=("203.0.113.7", 4000))
    assert other.enter_mturk(worker="WRATE-OTHER").status_code == 303
    assert _counts(env)[0] == 4


def test_rate_limiter_window_and_address_buckets() -> None:
    limiter = RateLimiter(2, 60)
    assert limiter.allow("a", now=0) and limiter.allow("a", now=1)
    assert not limiter.allow("a", now=2) and limiter.retry_after("a", now=2) == 58
    assert limiter.allow("b", now=2)
    assert limiter.allow("a", now=60.5)  # the first one left the window
    assert RateLimiter(0, 60).allow("a")  # 0: no limit
    assert address_key("2001:db8::1") == address_key("2001:db8::ffff") == "2001:db8::/64"
    assert address_key("::ffff:192.0.2.1") == "192.0.2.1" and address_key(None) == "unknown"


@pytest.mark.parametrize("streamed", [False, True], ids=["content-length", "chunked"])
def test_oversized_bodies_are_refused(sqlite_env: Env, streamed: bool) -> None:
    env = sqlite_env
    person = Person(env.client.app)
    person.begin()
    token = person.trial().json()["trial"]["token"]
    limit = env.settings.max_body_bytes
    huge = b'{"idempotency_key": "' + b"k" * (limit + 10) + b'", "choice": 1, "confidence": 5}'
    url = f"{person.base}/api/trials/{token}/answer"
    body = iter([huge[i:i + 4096] for i in range(0, len(huge), 4096)]) if streamed else huge
    response = person.client.post(url, content=body, headers={
        **person.api_headers(), "Content-Type": "application/json"})
    assert response.status_code == 413
    assert "too large" in response.json()["detail"] and str(limit) in response.json()["detail"]
    page = person.client.post(person.base + "/questionnaire",
                              data={"csrf_token": person.csrf, "a_differences": "x" * (limit + 1)})
    assert page.status_code == 413 and "too large" in page.text and "<h1>" in page.text
    assert _counts(env)[1] == 0
    assert person.answer(token, 1).status_code == 200  # a normal body still goes through
