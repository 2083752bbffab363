"""Failures never show a traceback: a friendly page for people, JSON for the API, 503 while the
database is away."""

from __future__ import annotations

from sqlalchemy.exc import OperationalError

from app.participant import trials as T
from app.web import errors
from tests.app.flow import Person
from tests.app.study_env import Env


def test_unexpected_error_gives_a_friendly_page_and_json(sqlite_env: Env, monkeypatch) -> None:  # noqa: ANN001
    person = Person(sqlite_env.client.app)
    person.begin()

    def broken(*_a, **_k):  # noqa: ANN002, ANN003, ANN202
        raise RuntimeError("boom in the service")

    monkeypatch.setattr(T, "current_trial", broken)
    api = person.trial()
    assert api.status_code == 500 and api.json() == {"detail": errors.INTERNAL}
    monkeypatch.setattr("app.participant.journey.stage", broken)
    page = person.get("/task")
    assert page.status_code == 500 and "Something went wrong on our side" in page.text
    assert "Traceback" not in page.text and "boom" not in page.text


def test_database_away_gives_503_with_retry(sqlite_env: Env, monkeypatch) -> None:  # noqa: ANN001
    person = Person(sqlite_env.client.app)
    person.begin()
    site = sqlite_env.client.app.state.site

    async def down(_fn):  # noqa: ANN001, ANN202
        raise OperationalError("SELECT 1", {}, Exception("could not connect to server"))

    monkeypatch.setattr(site, "write", down)
    api = person.trial()
    assert api.status_code == 503 and api.headers["retry-after"] == "5"
    assert api.json()["detail"] == errors.DB_DOWN
    page = person.get("/task")
    assert page.status_code == 503 and 'http-equiv="refresh"' in page.text
    monkeypatch.undo()
    assert person.trial().status_code == 200  # and it carries on when the database is back


def test_unknown_routes_and_methods(sqlite_env: Env) -> None:
    client = sqlite_env.client
    assert client.get("/nowhere").status_code == 404
    assert "nothing at this address" in client.get("/nowhere").text
    api = client.get("/study/test-study/api/nowhere")
    assert api.status_code == 404 and api.json()["detail"]
    assert client.delete("/study/test-study/api/trial").status_code == 405
