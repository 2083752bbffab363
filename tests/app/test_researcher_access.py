"""Access: every researcher route refuses a request without the researcher sign-in (found by walking
the app's route table, so a new route cannot be forgotten); participants cannot read each other's
data; outside development no default secret is accepted."""

from __future__ import annotations

import io
import re
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from starlette.routing import Mount, Route

from app.settings import Settings
from tests.app.flow import Person
from tests.app.research_env import roomy, simulate
from tests.app.researcher_client import sign_in
from tests.app.study_env import Env, start_refused

PUBLIC_RESEARCHER = {("/researcher/sign-in", "GET"), ("/researcher/sign-in", "POST")}
SAMPLE_PARAMS = {"slug": "test-study", "name": "trials.csv", "participant_id": "p0", "trial_index": "1"}
ABSENT_HERE = {"/researcher/studies/{slug}/probe/{participant_id}/{trial_index}.npz"}
"""Routes for an object this study lacks (it has no probe trials): signed in, 404 instead of 200;
tests/app/test_probe_exports.py downloads a real probe record."""
PARTICIPANT_PREFIX = "/study/{slug}"


@pytest.fixture
def roomy_env(tmp_path: Path, sqlite_url: str, fake_set: Path) -> Iterator[Env]:
    with roomy(tmp_path, sqlite_url, fake_set) as built:
        yield built


def routes(app) -> list[tuple[str, str]]:  # noqa: ANN001
    """(path, method) of every route, through included routers (newer FastAPI keeps them nested)."""
    found = []
    for route in app.routes:
        contexts = getattr(route, "effective_route_contexts", None)
        entries = [(c.path, c.methods) for c in contexts()] if callable(contexts) else []
        if isinstance(route, Mount):
            found.append((route.path, "MOUNT"))
        elif isinstance(route, APIRoute | Route):
            entries.append((route.path, route.methods))
        for path, methods in entries:
            found += [(path, m) for m in sorted(methods or ())]
    # The walk misses nothing the OpenAPI schema knows.
    schema = {(path, m.upper()) for path, ops in app.openapi()["paths"].items() for m in ops}
    assert schema <= set(found), schema - set(found)
    return found


def fill(path: str) -> str:
    return re.sub(r"\{(\w+)(:\w+)?\}", lambda m: SAMPLE_PARAMS.get(m.group(1), "x"), path)


def test_every_route_is_participant_static_or_guarded(roomy_env: Env) -> None:
    simulate(roomy_env, completed=2)
    app = roomy_env.client.app
    table = routes(app)
    outside = [(p, m) for p, m in table if not (
        p.startswith(PARTICIPANT_PREFIX) or p.startswith("/researcher") or p == "/static"
        or p == "/openapi.json" or p == "/favicon.ico")]  # the icon is public, as /static is
    assert outside == [], "a route outside /study/{slug}, /researcher and /static: decide its access"
    guarded = [(p, m) for p, m in table if p.startswith("/researcher") and (p, m) not in PUBLIC_RESEARCHER]
    # The walk sees the monitor and the exports (and whatever is added later).
    assert ("/researcher/studies/{slug}", "GET") in guarded
    assert ("/researcher/studies/{slug}/export/{name}", "GET") in guarded
    participant = Person(app)
    participant.begin()
    strangers = {"no cookie": TestClient(app, raise_server_exceptions=False),
                 "forged cookie": TestClient(app, raise_server_exceptions=False),
                 "participant": participant.client}
    strangers["forged cookie"].cookies.set("leaderid_researcher", "9999999999.deadbeef", path="/researcher")
    checked = 0
    for who, client in strangers.items():
        for path, method in guarded:
            response = client.request(method, fill(path), follow_redirects=False)
            assert response.status_code in (303, 401, 403), (who, method, path, response.status_code)
            if response.status_code == 303:
                assert response.headers["location"] == "/researcher/sign-in"
            assert "participant_id" not in response.text and "PNG" not in response.text[:8]
            checked += 1
    assert checked == 3 * len(guarded)
    # Signed in, the same routes answer (GETs), so the refusals above are the guard's doing.
    researcher = TestClient(app, raise_server_exceptions=False)
    assert sign_in(researcher, "test-researcher-token").status_code == 303
    for path, method in guarded:
        if method == "GET":
            assert researcher.get(fill(path)).status_code == (404 if path in ABSENT_HERE else 200), path


def test_downloads_after_sign_in(roomy_env: Env) -> None:
    simulate(roomy_env, completed=2)
    client = TestClient(roomy_env.client.app, raise_server_exceptions=False)
    sign_in(client, "test-researcher-token")
    base = "/researcher/studies/test-study/export/"
    for name in ("trials.csv", "participants.csv", "summary.csv", "condition-tests.csv",
                 "data-dictionary.csv"):
        response = client.get(base + name)
        assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
        assert f'filename="test-study-{name}"' in response.headers["content-disposition"]
        assert response.text.splitlines()[0]
    png = client.get(base + "human-study.png")
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
    archive = client.get(base + "export.zip")
    names = zipfile.ZipFile(io.BytesIO(archive.content)).namelist()
    assert "test-study/trials.csv" in names and "test-study/human-study.png" in names
    assert client.get(base + "secrets.txt").status_code == 404
    assert client.get("/researcher/studies/no-such-study").status_code == 404
    # The fake stimulus set's leaders are random: the AI comparison is refused, clearly.
    refused = client.get(base + "human-vs-ai.csv")
    assert refused.status_code == 409 and "do not re-roll" in refused.text


def test_participant_cannot_read_another(roomy_env: Env) -> None:
    app = roomy_env.client.app
    alice, bob = Person(app), Person(app)
    alice.begin()
    bob.begin()
    bob_trial = bob.trial().json()["trial"]
    alice_trial = alice.trial().json()["trial"]
    # Bob's trial token is unknown to Alice's session.
    assert alice.stop(bob_trial["token"]).status_code == 404
    assert alice.answer(bob_trial["token"], bob_trial["labels"][0]).status_code == 404
    # Bob's signed video URL does not open with Alice's cookie.
    assert alice.client.get(bob_trial["video"]["webm"]).status_code == 403
    assert bob.client.get(bob_trial["video"]["webm"]).status_code in (200, 206)
    # Alice's state is her own.
    assert alice.trial().json()["trial"]["token"] == alice_trial["token"] != bob_trial["token"]
    # No participant page of Alice's names Bob's public id.
    bob_id = re.search(r'"public_id": "(\w+)"', bob.follow("/task").text)
    assert bob_id is not None
    assert bob_id.group(1) not in alice.follow("/task").text


def test_no_default_secret_outside_development(tmp_path: Path, sqlite_url: str) -> None:
    data = tmp_path / "data"
    data.mkdir()
    (data / "researcher_token").write_text("generated-dev-token\n")  # left by a development run
    (data / "secret_key").write_text("generated-dev-secret\n")
    prod = Settings(_env_file=None, env="production", data_dir=data)
    with pytest.raises(ValueError, match="LEADERID_SECRET_KEY"):
        prod.secret()
    with pytest.raises(ValueError, match="LEADERID_RESEARCHER_TOKEN"):
        prod.researcher_secret()
    start_refused(prod, sqlite_url, "LEADERID_SECRET_KEY")
    empty = Settings(_env_file=None, env="production", data_dir=data, secret_key="s" * 32,
                     researcher_token="")
    with pytest.raises(ValueError, match="LEADERID_RESEARCHER_TOKEN"):
        empty.researcher_secret()
    # The app refuses to start (however it is started: uvicorn, gunicorn, leaderid serve) rather
    # than fail at the first sign-in.
    start_refused(empty, sqlite_url, "LEADERID_RESEARCHER_TOKEN")
    # Development keeps (and reuses) the generated ones.
    dev = Settings(_env_file=None, env="development", data_dir=data)
    assert dev.researcher_secret() == "generated-dev-token"
