"""The researcher's side as the tests (and a benchmark) drive it: sign in, download exports as CSV
rows, run ``leaderid export``."""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

__all__ = ["FORM", "TOKEN", "export_command", "export_csvs", "sign_in", "signed_in"]

FORM = re.compile(r'name="form_token" value="([^"]+)"')
TOKEN = "test-researcher-token"  # study_env.make_settings's researcher token


def sign_in(client: TestClient, token: str):  # noqa: ANN201
    """Post ``token`` to the sign-in form (with the page's form token); returns the response."""
    form = FORM.search(client.get("/researcher/sign-in").text).group(1)
    return client.post("/researcher/sign-in", data={"form_token": form, "token": token},
                       follow_redirects=False)


def signed_in(app: Any, token: str = TOKEN) -> TestClient:
    """A client of its own (its own cookie jar) on ``app``, signed in as the researcher."""
    client = TestClient(app, raise_server_exceptions=False)
    assert sign_in(client, token).status_code == 303
    return client


def export_csvs(client: TestClient, *names: str, slug: str = "test-study") -> dict[str, list[dict]]:
    """Each named export file of the study, downloaded by a signed-in ``client``, as CSV rows."""
    files = {}
    for name in names:
        response = client.get(f"/researcher/studies/{slug}/export/{name}")
        assert response.status_code == 200, (name, response.status_code, _said(response.text))
        files[name] = list(csv.DictReader(io.StringIO(response.text)))
    return files


def export_command(env: Any, monkeypatch: pytest.MonkeyPatch, out: Path) -> None:
    """`leaderid export --study test-study --out OUT --no-ai` against the env's database; disposes it."""
    from app.cli import main
    from app.settings import get_settings

    monkeypatch.setenv("LEADERID_DATA_DIR", str(env.settings.data_dir))
    monkeypatch.setenv("DATABASE_URL", env.db.url)
    monkeypatch.setenv("LEADERID_SECRET_KEY", "test-secret-key")
    get_settings.cache_clear()
    try:
        assert main(["export", "--study", "test-study", "--out", str(out), "--no-ai"]) == 0
    finally:
        get_settings.cache_clear()
        env.db.dispose()


def _said(page: str) -> str:
    """What an error page or a JSON error says, without the page's head."""
    start = page.find("<main")
    return page[start:start + 600] if start >= 0 else page[:600]
