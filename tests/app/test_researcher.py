"""The researcher landing page: only after sign-in, and its counts are the database's."""

from __future__ import annotations

import re

from fastapi.testclient import TestClient

from tests.app.flow import Person
from tests.app.researcher_client import FORM, sign_in
from tests.app.study_env import Env


def test_researcher_page_needs_sign_in(sqlite_env: Env) -> None:
    client = TestClient(sqlite_env.client.app)
    assert client.get("/researcher", follow_redirects=False).headers["location"] == "/researcher/sign-in"
    wrong = sign_in(client, "guess")
    assert wrong.status_code == 401 and "not right" in wrong.text
    assert client.get("/researcher", follow_redirects=False).status_code == 303
    forged = client.post("/researcher/sign-in", data={"form_token": "1.x", "token": "test-researcher-token"})
    assert forged.status_code == 403
    client.cookies.set("leaderid_researcher", "9999999999.deadbeef", path="/researcher")
    assert client.get("/researcher", follow_redirects=False).status_code == 303


def test_researcher_page_counts(env: Env) -> None:
    done = Person(env.client.app)
    done.begin()
    done.play_all()
    done.questionnaire()
    busy = Person(env.client.app)
    busy.begin()
    Person(env.client.app).start_direct()  # entered, not consented
    client = TestClient(env.client.app)
    response = sign_in(client, "test-researcher-token")
    assert response.status_code == 303
    assert "httponly" in response.headers["set-cookie"].lower()
    assert "samesite=strict" in response.headers["set-cookie"].lower()
    page = client.get("/researcher").text
    assert "entered, not consented: 1" in page
    rows = re.findall(r"<tr><td>(\w+)</td><td>(\d+)</td><td>(\d+)</td><td>(\d+)</td><td>(\d+)</td><td>(\d+)</td></tr>", page)
    totals = [sum(int(r[i]) for r in rows) for i in range(1, 6)]
    assert totals == [1, 1, 0, 0, 3]  # completed, in progress, abandoned, withdrawn, answers
    form = FORM.search(page).group(1)
    client.post("/researcher/sign-out", data={"form_token": form})
    assert client.get("/researcher", follow_redirects=False).status_code == 303
    # A participant's session opens no researcher page.
    assert done.client.get("/researcher", follow_redirects=False).status_code == 303
