"""Fixtures of the study-site tests: a small real stimulus set, study files, databases built by
``alembic upgrade head`` (SQLite per test; PostgreSQL in a throw-away database per test session,
emptied between tests), and a TestClient on the app."""

from __future__ import annotations

import shutil
import textwrap
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from app.settings import Settings
from app.storage.db import Database
from app.storage.migrate import upgrade
from app.storage.models import Base
from app.study.definition import StudyDefinition, load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import StudyContext, sync_study
from app.web.main import create_app
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.needs import PG_SERVER, missing, pg_admin_url, pg_database_url

PG_ADMIN_URL = pg_admin_url()


@pytest.fixture(scope="session")
def fake_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("stimuli") / "set"
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=2, seconds=2.0)
    return root


def write_study_file(path: Path, stimuli: Path, **overrides: object) -> Path:
    """A study TOML for tests; keyword overrides replace top-level keys (TOML literals as str;
    None leaves the key out)."""
    top = {"name": '"test-study"', "title": '"Test study"', "demos": "1", "trials": "2",
           "n_agents": "6", "conditions": '["scripted_pd", "naive"]', "stimuli": f'"{stimuli}"'}
    top.update({k: str(v) for k, v in overrides.items() if v is not None})
    top = {k: v for k, v in top.items() if overrides.get(k, "") is not None}
    head = "\n".join(f"{k} = {v}" for k, v in top.items())
    path.write_text(head + "\n" + textwrap.dedent("""
        [score]
        max_points = 100
        rounding = "ceil"
        grace_seconds = 1.0

        [assignment]
        participants_per_condition = 3
        active_minutes = 30

        [consent]
        version = "v1"
        text = "Test consent <b>text</b>."

        [[comprehension]]
        key = "stop"
        question = "How do you stop the video?"
        options = ["Space", "Close the window"]
        answer = 0

        [[questionnaire]]
        key = "differences"
        question = "What differences did you observe between the leader and the others?"

        [completion]
        prefix = "T-"
        length = 8
        prolific_code = "PROCODE1"
        """))
    return path


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sqlite-template") / "template.sqlite3"
    upgrade(f"sqlite:///{path}")
    return path


@pytest.fixture(scope="session")
def pg_url() -> Iterator[str]:
    """A fresh PostgreSQL database for this test session, migrated, dropped at the end."""
    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    name = f"leaderid_test_{uuid.uuid4().hex[:10]}"
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
    except Exception as exc:  # noqa: BLE001
        admin.dispose()
        missing(f"PostgreSQL at {PG_SERVER} is not usable: {exc}")
    url = pg_database_url(name)
    try:
        upgrade(url)
        yield url
    finally:
        with admin.connect() as conn:
            conn.execute(text(f"SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = '{name}'"))
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}"'))
        admin.dispose()


def _empty_pg(url: str) -> None:
    engine = create_engine(url)
    tables = ", ".join(t.name for t in Base.metadata.sorted_tables)
    with engine.begin() as conn:
        conn.execute(text(f"TRUNCATE {tables} RESTART IDENTITY CASCADE"))
    engine.dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db_url(request: pytest.FixtureRequest, tmp_path: Path, sqlite_template: Path) -> str:
    if request.param == "sqlite":
        path = tmp_path / "db.sqlite3"
        shutil.copy(sqlite_template, path)
        return f"sqlite:///{path}"
    url = request.getfixturevalue("pg_url")
    _empty_pg(url)
    return url


@pytest.fixture
def sqlite_url(tmp_path: Path, sqlite_template: Path) -> str:
    path = tmp_path / "db.sqlite3"
    shutil.copy(sqlite_template, path)
    return f"sqlite:///{path}"


@dataclass
class Env:
    settings: Settings
    db: Database
    definition: StudyDefinition
    study: StudyContext
    client: TestClient
    tmp: Path


def make_settings(tmp: Path, url: str, study_file: Path) -> Settings:
    return Settings(_env_file=None, env="development", data_dir=tmp / "data", database_url=url,
                    secret_key="test-secret-key", researcher_token="test-researcher-token",
                    study_files=[study_file], db_pool_size=5, db_max_overflow=5)


def build_env(tmp: Path, url: str, fake_set: Path, **overrides: object) -> Env:
    study_file = write_study_file(tmp / "study.toml", fake_set, **overrides)
    settings = make_settings(tmp, url, study_file)
    db = Database(url, pool_size=5, max_overflow=5)
    definition = load_study_definition(study_file)
    with db.write() as session:
        row = sync_study(session, definition, load_stimulus_set(fake_set))
        study = StudyContext.from_row(row)
    client = TestClient(create_app(settings, db), raise_server_exceptions=False)
    return Env(settings, db, definition, study, client, tmp)


@pytest.fixture
def env(tmp_path: Path, db_url: str, fake_set: Path) -> Iterator[Env]:
    built = build_env(tmp_path, db_url, fake_set)
    with built.client:
        yield built
    built.db.dispose()


@pytest.fixture
def sqlite_env(tmp_path: Path, sqlite_url: str, fake_set: Path) -> Iterator[Env]:
    built = build_env(tmp_path, sqlite_url, fake_set)
    with built.client:
        yield built
    built.db.dispose()
