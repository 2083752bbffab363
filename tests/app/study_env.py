"""The study the site's tests (and benchmarks) run: its TOML file, the settings, and a migrated
database with the study synced and a TestClient on the app (``Env``)."""

from __future__ import annotations

import textwrap
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.settings import Settings
from app.storage.db import Database
from app.study.definition import StudyDefinition, load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import StudyContext, sync_study
from app.web.main import create_app
from tests.app.fakeset import write_fake_stimulus_set

__all__ = ["Env", "build_env", "definition_error", "env_for_file", "make_settings", "running_env", "start_refused",
           "write_bench_study", "write_study_file"]


def write_study_file(path: Path, stimuli: Path, *, per_condition: int = 3, extra: str = "",
                     **overrides: object) -> Path:
    """A study TOML for tests; keyword overrides replace top-level keys (TOML literals as str;
    None leaves the key out), ``per_condition`` is ``[assignment] participants_per_condition`` and
    ``extra`` is TOML appended at the end (``[video]``, ``[factors]``...)."""
    top = {"name": '"test-study"', "title": '"Test study"', "demos": "1", "trials": "2",
           "n_agents": "6", "conditions": '["scripted_pd", "naive"]', "stimuli": f'"{stimuli}"'}
    top.update({k: str(v) for k, v in overrides.items() if v is not None})
    top = {k: v for k, v in top.items() if overrides.get(k, "") is not None}
    head = "\n".join(f"{k} = {v}" for k, v in top.items())
    path.write_text(head + "\n" + textwrap.dedent(f"""
        [score]
        max_points = 100
        rounding = "ceil"
        grace_seconds = 1.0

        [assignment]
        participants_per_condition = {per_condition}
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
        """) + extra)
    return path


def definition_error(path: Path) -> str:
    """The message of the ValueError with which the study file at ``path`` is refused."""
    with pytest.raises(ValueError) as caught:
        load_study_definition(path)
    return str(caught.value)


def write_bench_study(folder: Path, slug: str, title: str, demos: int, trials: int,
                      participants: int) -> Path:
    """A fake two-condition stimulus set in ``folder/stimuli`` and a study file over it with room
    for ``participants`` per condition (the benchmarks' and the crash test's study)."""
    stimuli = folder / "stimuli"
    write_fake_stimulus_set(stimuli, ("scripted_pd", "naive"), demos=demos, trials=trials,
                            seconds=2.0, share_media=True)
    return write_study_file(folder / f"{slug}.toml", stimuli, per_condition=participants,
                            name=f'"{slug}"', title=f'"{title}"', demos=demos, trials=trials)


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
                    study_files=[study_file], db_pool_size=5, db_max_overflow=5,
                    # Every monitor view and download reads the database as of the request (the
                    # snapshots' ageing has its own test, tests/app/test_monitor_snapshots.py).
                    monitor_max_age_s=0, export_max_age_s=0, monitor_worker_nice=0)


def start_refused(settings: Settings, url: str, match: str) -> None:
    """Check that the app refuses to start with ``settings`` (a ValueError matching ``match``)."""
    db = Database(url)
    try:
        with pytest.raises(ValueError, match=match):
            create_app(settings, db)
    finally:
        db.dispose()


def env_for_file(tmp: Path, url: str, study_file: Path, stimuli: Path) -> Env:
    """The study of ``study_file`` over the set at ``stimuli``, synced into the database at ``url``
    (already migrated), and a TestClient on the app."""
    settings = make_settings(tmp, url, study_file)
    db = Database(url, pool_size=5, max_overflow=5)
    definition = load_study_definition(study_file)
    with db.write() as session:
        study = StudyContext.from_row(sync_study(session, definition, load_stimulus_set(stimuli)))
    client = TestClient(create_app(settings, db), raise_server_exceptions=False)
    return Env(settings, db, definition, study, client, tmp)


def build_env(tmp: Path, url: str, stimuli: Path, per_condition: int = 3,
              **overrides: object) -> Env:
    """``env_for_file`` of ``tmp/study.toml``, written by ``write_study_file`` with these options."""
    study_file = write_study_file(tmp / "study.toml", stimuli, per_condition=per_condition,
                                  **overrides)
    return env_for_file(tmp, url, study_file, stimuli)


@contextmanager
def running_env(tmp: Path, url: str, stimuli: Path, **options: object) -> Iterator[Env]:
    """``build_env`` with the app started (lifespan) for the block; the database closed after."""
    built = build_env(tmp, url, stimuli, **options)
    with built.client:
        yield built
    built.db.dispose()
