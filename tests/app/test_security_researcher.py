"""The attacks of issue 19 on the researcher's side and on the server's start, replayed: sign-in
throttling, cookie revocation (sign-out, a new token), secrets too short for production, and
development mode refused on an exposed address."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr
from sqlalchemy import func, select

from app.settings import Settings
from app.storage.models import ResearcherSession
from tests.app.live_server import serve_environ
from tests.app.researcher_client import FORM, sign_in
from tests.app.study_env import Env, start_refused

# ------------------------------------------------------------- 5. researcher sign-in throttling

def test_wrong_researcher_tokens_are_limited_per_address(sqlite_env: Env) -> None:
    app = sqlite_env.client.app
    guesser = TestClient(app, raise_server_exceptions=False)
    limit = sqlite_env.settings.sign_in_limit
    assert limit == 10
    codes = [sign_in(guesser, f"guess-{i}").status_code for i in range(limit)]
    assert codes == [401] * limit
    # From now on this address is refused, the right token included.
    blocked = sign_in(guesser, "test-researcher-token")
    assert blocked.status_code == 429 and "Too many wrong researcher tokens" in blocked.text
    assert "set-cookie" not in blocked.headers
    # Another address signs in as usual.
    elsewhere = TestClient(app, raise_server_exceptions=False, client=("203.0.113.9", 5000))
    assert sign_in(elsewhere, "test-researcher-token").status_code == 303


def test_short_secrets_are_refused_in_production(tmp_path: Path, sqlite_url: str) -> None:
    from app.storage.db import Database
    from app.web.main import create_app

    good = "r" * 32
    for secret, token, name in (("s" * 32, "short-token", "LEADERID_RESEARCHER_TOKEN"),
                                ("short-secret", good, "LEADERID_SECRET_KEY")):
        settings = Settings(_env_file=None, env="production", data_dir=tmp_path, secret_key=secret,
                            researcher_token=token)
        start_refused(settings, sqlite_url, f"{name} is \\d+ characters long.*at least 32")
    db = Database(sqlite_url)
    create_app(Settings(_env_file=None, env="production", data_dir=tmp_path, secret_key="s" * 32,
                        researcher_token=good), db)
    db.dispose()


# ----------------------------------------------------------- 6. researcher cookie revocation

def _signed_in_cookie(client: TestClient) -> str:
    assert sign_in(client, "test-researcher-token").status_code == 303
    return client.cookies.get("leaderid_researcher")


def _with_cookie(app, value: str) -> TestClient:  # noqa: ANN001
    client = TestClient(app, raise_server_exceptions=False)
    client.cookies.set("leaderid_researcher", value, path="/researcher")
    return client


def test_sign_out_revokes_the_cookie(sqlite_env: Env) -> None:
    app = sqlite_env.client.app
    client = TestClient(app, raise_server_exceptions=False)
    cookie = _signed_in_cookie(client)
    copy = _with_cookie(app, cookie)  # the same cookie, kept by whoever copied it
    export = f"/researcher/studies/{sqlite_env.study.slug}/export/participants.csv"
    assert copy.get(export).status_code == 200
    form = FORM.search(client.get("/researcher").text).group(1)
    out = client.post("/researcher/sign-out", data={"form_token": form}, follow_redirects=False)
    assert out.status_code == 303 and out.headers["location"] == "/researcher/sign-in"
    assert copy.get(export).status_code == 401
    assert copy.get("/researcher", follow_redirects=False).headers["location"] == "/researcher/sign-in"
    with sqlite_env.db.read() as s:
        assert s.scalar(select(func.count()).select_from(ResearcherSession)) == 0


def test_changing_the_researcher_token_revokes_every_cookie(sqlite_env: Env) -> None:
    app = sqlite_env.client.app
    cookie = _signed_in_cookie(TestClient(app, raise_server_exceptions=False))
    export = f"/researcher/studies/{sqlite_env.study.slug}/export/trials.csv"
    assert _with_cookie(app, cookie).get(export).status_code == 200
    settings = app.state.site.settings
    settings.researcher_token = SecretStr("a-new-researcher-token-of-32-characters")
    try:
        assert _with_cookie(app, cookie).get(export).status_code == 401
        fresh = TestClient(app, raise_server_exceptions=False)
        assert sign_in(fresh, "test-researcher-token").status_code == 401
        assert sign_in(fresh, "a-new-researcher-token-of-32-characters").status_code == 303
        assert fresh.get(export).status_code == 200
    finally:
        settings.researcher_token = SecretStr("test-researcher-token")
    # Back to the old token: the sign-in made with the new one is refused in turn.
    assert fresh.get(export).status_code == 401


def test_sign_out_needs_a_token_bound_to_the_sign_in(sqlite_env: Env) -> None:
    app = sqlite_env.client.app
    client = TestClient(app, raise_server_exceptions=False)
    _signed_in_cookie(client)
    home = "/researcher"
    # The public sign-in page's form token (what a cross-site page can fetch) does not sign out.
    public = FORM.search(TestClient(app).get("/researcher/sign-in").text).group(1)
    for token in (public, "", "1.forged"):
        refused = client.post("/researcher/sign-out", data={"form_token": token},
                              follow_redirects=False)
        assert refused.status_code == 403 and "set-cookie" not in refused.headers
    # A cross-site post (SameSite=Strict: without the cookie) changes nothing either.
    bare = TestClient(app, raise_server_exceptions=False)
    nothing = bare.post("/researcher/sign-out", data={"form_token": public}, follow_redirects=False)
    assert nothing.status_code == 303 and "set-cookie" not in nothing.headers
    assert client.get(home, follow_redirects=False).status_code == 200  # still signed in
    # The stateless cookie of before (time stamp + HMAC) opens nothing.
    import hashlib
    import hmac
    import time

    stamp = str(int(time.time()))
    old = hmac.new(b"test-secret-key", f"researcher:{stamp}".encode(), hashlib.sha256).hexdigest()
    assert _with_cookie(app, f"{stamp}.{old}").get(home, follow_redirects=False).status_code == 303


# ---------------------------------------------------------------- 7. development is the default

def test_development_mode_is_refused_on_an_exposed_address(tmp_path: Path) -> None:
    from app.server import check_exposure

    dev = Settings(_env_file=None, env="development", data_dir=tmp_path)
    for host in ("127.0.0.1", "localhost", "::1", "127.0.0.5"):
        assert check_exposure(dev, host, allow_dev=False) is None
    for host in ("0.0.0.0", "::", "", "192.0.2.10", "study.example.org"):
        with pytest.raises(ValueError, match="refusing to serve development mode.*--dev"):
            check_exposure(dev, host, allow_dev=False)
        warning = check_exposure(dev, host, allow_dev=True)
        assert "WARNING" in warning and "DEVELOPMENT" in warning and "LEADERID_ENV=production" in warning
    prod = Settings(_env_file=None, env="production", data_dir=tmp_path)
    assert check_exposure(prod, "0.0.0.0", allow_dev=False) is None


def test_leaderid_serve_refuses_a_public_host_in_development(tmp_path: Path) -> None:
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "app.cli", "serve", "--host", "0.0.0.0"],
                          cwd=tmp_path, env=serve_environ(tmp_path / "data"), capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "refusing to serve development mode on 0.0.0.0" in done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "data" / "leaderid.sqlite3").exists()


def test_serve_with_dev_on_a_public_host_warns_loudly(tmp_path: Path, fake_set: Path,
                                                      monkeypatch, capsys) -> None:  # noqa: ANN001
    import uvicorn

    from app.server import serve
    from tests.app.study_env import make_settings, write_study_file

    ran = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: ran.append(kw))
    study = write_study_file(tmp_path / "s.toml", fake_set)
    settings = make_settings(tmp_path, f"sqlite:///{tmp_path / 'db.sqlite3'}", study)
    assert serve(settings, "0.0.0.0", 8123, [study], allow_dev=True) == 0
    assert ran and ran[0]["host"] == "0.0.0.0"
    err = capsys.readouterr().err
    assert "WARNING: the study site is in DEVELOPMENT mode and listens on 0.0.0.0" in err


def test_production_serves_no_api_schema(tmp_path: Path, sqlite_url: str) -> None:
    from app.storage.db import Database
    from app.web.main import create_app

    db = Database(sqlite_url)
    app = create_app(Settings(_env_file=None, env="production", data_dir=tmp_path,
                              secret_key="s" * 32, researcher_token="r" * 32), db)
    assert TestClient(app).get("/openapi.json").status_code == 404
    db.dispose()
