"""A scripted participant for the HTTP tests: one TestClient (one cookie jar) per person, and a
whole session of one answered from the database's own leaders."""

from __future__ import annotations

import re
import secrets
from collections.abc import Callable
from typing import Any

from fastapi.testclient import TestClient
from httpx import Response

CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
START = re.compile(r'name="start_token" value="([^"]+)"')


def media_file(url: str, secret: str = "test-secret-key", slug: str = "test-study") -> str:
    """The stimulus file (``<16-hex token>.<ext>``) behind a participant's media URL: what the
    server maps the participant's own alias to."""
    from app.security import media_file_token

    name = url.split("?", 1)[0].rsplit("/", 1)[1]
    alias, ext = name.split(".")
    return f"{media_file_token(secret, slug, alias)}.{ext}"


class Person:
    def __init__(self, app: Any, slug: str = "test-study") -> None:
        self.client = TestClient(app, raise_server_exceptions=False)
        self.slug = slug
        self.base = f"/study/{slug}"
        self.csrf: str | None = None

    # -- pages -----------------------------------------------------------------------------------
    def get(self, path: str = "", **params: str) -> Response:
        return self.client.get(self.base + path, params=params, follow_redirects=False)

    def follow(self, path: str = "", **params: str) -> Response:
        return self.client.get(self.base + path, params=params, follow_redirects=True)

    def page_csrf(self, path: str) -> str:
        page = self.follow(path)
        found = CSRF.search(page.text)
        assert found, f"no CSRF token on {path}: {page.status_code} {page.text[:300]}"
        self.csrf = found.group(1)
        return self.csrf

    def post_form(self, path: str, data: dict[str, str]) -> Response:
        return self.client.post(self.base + path, data=data, follow_redirects=False)

    def start_direct(self) -> Response:
        page = self.get()
        token = START.search(page.text).group(1)
        return self.post_form("/start", {"start_token": token})

    def enter_mturk(self, worker: str | None = None, assignment: str | None = None,
                    submit: str = "https://workersandbox.mturk.com") -> Response:
        return self.get("", assignmentId=assignment or "A" + secrets.token_hex(6).upper(),
                        hitId="HIT1", workerId=worker or "W" + secrets.token_hex(6).upper(),
                        turkSubmitTo=submit)

    def consent(self, version: str = "v1") -> Response:
        csrf = self.page_csrf("/consent")
        return self.post_form("/consent", {"csrf_token": csrf, "consent_version": version,
                                           "decision": "agree"})

    def pass_check(self, answer: str = "0") -> Response:
        csrf = self.page_csrf("/instructions")
        return self.post_form("/instructions", {"csrf_token": csrf, "q_stop": answer})

    def begin(self) -> None:
        """Direct link → consent → check: ready for the trials."""
        assert self.start_direct().status_code == 303
        assert self.consent().status_code == 303
        assert self.pass_check().status_code == 303
        self.page_csrf("/task")

    # -- API -------------------------------------------------------------------------------------
    def api_headers(self) -> dict[str, str]:
        return {"X-CSRF-Token": self.csrf or ""}

    def trial(self) -> Response:
        return self.client.get(self.base + "/api/trial")

    def stop(self, token: str, video_time: float = 0.5) -> Response:
        return self.client.post(f"{self.base}/api/trials/{token}/stop",
                                json={"video_time": video_time, "client_ms": 1000.0},
                                headers=self.api_headers())

    def answer(self, token: str, choice: int, confidence: int = 70, key: str | None = None,
               video_time: float | None = 0.5, **extra: Any) -> Response:
        body = {"idempotency_key": key or secrets.token_hex(8), "choice": choice,
                "confidence": confidence, "video_time": video_time, "loaded_ms": 10.0,
                "play_ms": 50.0, "space_ms": 550.0, "click_ms": 1300.0, "submit_ms": 2000.0,
                "replays": 0, **extra}
        return self.client.post(f"{self.base}/api/trials/{token}/answer", json=body,
                                headers=self.api_headers())

    def play_all(self, choice: int = 1) -> list[dict]:
        """Answer every trial (stop at 0.5 s, pick ``choice``); returns the answer responses."""
        results = []
        while True:
            state = self.trial().json()
            if state["trial"] is None:
                return results
            token = state["trial"]["token"]
            assert self.stop(token).status_code == 200
            response = self.answer(token, choice)
            assert response.status_code == 200, response.text
            results.append(response.json())

    def questionnaire(self, text: str = "The leader moved first.") -> Response:
        csrf = self.page_csrf("/questionnaire")
        return self.post_form("/questionnaire", {"csrf_token": csrf, "a_differences": text})


def wrong_label(leader: int) -> int:
    """A robot that is not the leader."""
    return 1 if leader != 1 else 2


def leaders(env: Any) -> dict[str, tuple[int, str]]:
    """Per trial token: (true leader, stimulus role), read from the database (the test's oracle)."""
    from sqlalchemy import select

    from app.storage.models import Stimulus, Trial

    with env.db.read() as s:
        rows = s.execute(select(Trial.token, Stimulus.leader_label, Stimulus.role)
                         .join(Stimulus, Trial.stimulus_id == Stimulus.id)).all()
    return {token: (leader, role) for token, leader, role in rows}


def complete_session(env: Any, choose: Callable[[int, str, int], int]) -> None:
    """One new participant through a whole session; ``choose(leader, role, n)`` is the answer to the
    n-th trial (0-based) given its true leader and stimulus role."""
    person = Person(env.client.app)
    person.begin()
    known = leaders(env)
    n = 0
    while (trial := person.trial().json()["trial"]) is not None:
        leader, role = known[trial["token"]]
        assert person.stop(trial["token"]).status_code == 200
        assert person.answer(trial["token"], choose(leader, role, n)).status_code == 200
        n += 1
    assert person.questionnaire().status_code == 303
