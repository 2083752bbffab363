"""Fixtures of the study-site tests: a small real stimulus set, databases built by ``alembic upgrade
head`` (SQLite per test; PostgreSQL in a throw-away database per test session, emptied between
tests), the test study on a TestClient (``env``), and the site served to Chromium (``live``)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.storage.migrate import upgrade
from tests.app.chromium import AUTOPLAY, Watched, launch, playwright_api, watched_page
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.live_server import serving
from tests.app.needs import PG_SERVER, missing, pg_admin_url
from tests.app.scratch_db import create_database, drop_database, empty_database
from tests.app.study_env import Env, build_env, running_env

PG_ADMIN_URL = pg_admin_url()


@pytest.fixture(scope="session")
def fake_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("stimuli") / "set"
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=2, seconds=2.0)
    return root


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sqlite-template") / "template.sqlite3"
    upgrade(f"sqlite:///{path}")
    return path


@pytest.fixture(scope="session")
def pg_url() -> Iterator[str]:
    """A fresh PostgreSQL database for this test session, migrated, dropped at the end."""
    try:
        url = create_database(PG_ADMIN_URL, "leaderid_test")
    except Exception as exc:  # noqa: BLE001
        missing(f"PostgreSQL at {PG_SERVER} is not usable: {exc}")
    try:
        upgrade(url)
        yield url
    finally:
        drop_database(PG_ADMIN_URL, url)


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db_url(request: pytest.FixtureRequest, tmp_path: Path, sqlite_template: Path) -> str:
    if request.param == "sqlite":
        return request.getfixturevalue("sqlite_url")
    url = request.getfixturevalue("pg_url")
    empty_database(url)
    return url


@pytest.fixture
def sqlite_url(tmp_path: Path, sqlite_template: Path) -> str:
    path = tmp_path / "db.sqlite3"
    shutil.copy(sqlite_template, path)
    return f"sqlite:///{path}"


@pytest.fixture
def env(tmp_path: Path, db_url: str, fake_set: Path) -> Iterator[Env]:
    with running_env(tmp_path, db_url, fake_set) as built:
        yield built


@pytest.fixture
def sqlite_env(tmp_path: Path, sqlite_url: str, fake_set: Path) -> Iterator[Env]:
    with running_env(tmp_path, sqlite_url, fake_set) as built:
        yield built


@pytest.fixture
def live(tmp_path: Path, sqlite_url: str, fake_set: Path) -> Iterator[tuple[Env, str]]:
    """The one-condition test study served by uvicorn on a free port: (env, base URL)."""
    with serving(build_env(tmp_path, sqlite_url, fake_set, conditions='["scripted_pd"]')) as live:
        yield live


@pytest.fixture
def page() -> Iterator:
    """A Chromium page (videos play without a gesture); a JavaScript error on it fails the test."""
    with playwright_api().sync_playwright() as pw:
        browser = launch(pw, AUTOPLAY)
        context = browser.new_context()
        page = context.new_page()
        page.set_default_timeout(15_000)
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        yield page
        browser.close()
        assert not errors, f"JavaScript errors: {errors}"


@pytest.fixture
def watched() -> Iterator[Watched]:
    with watched_page() as watched:
        yield watched
