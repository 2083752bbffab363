"""``leaderid doctor``: each problem of a production configuration fails it with a fix, and a good
configuration passes (on SQLite with one process here; on PostgreSQL and Redis with two workers
below, and in test_deploy_stack.py on the whole documented stack)."""

from __future__ import annotations

import re
import secrets
from pathlib import Path

import pytest

from app.cli import main
from app.doctor import check
from app.storage.migrate import upgrade
from tests.app.live_server import free_port
from tests.app.needs import REDIS_SERVER, missing, pg_admin_url, redis_url
from tests.app.scratch_db import scratch_database
from tests.app.study_env import write_study_file


@pytest.fixture
def good(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fake_set: Path) -> Path:
    """A production configuration that passes on SQLite with one process: the environment set,
    the database migrated, the study's videos in place. Returns the data folder."""
    monkeypatch.chdir(tmp_path)  # no stray .env
    for name in ("LEADERID_REDIS_URL", "DATABASE_URL", "LEADERID_DATABASE_URL", "LEADERID_COOKIE_SECURE"):
        monkeypatch.delenv(name, raising=False)
    data = tmp_path / "data"
    data.mkdir()
    study = write_study_file(tmp_path / "study.toml", fake_set)
    monkeypatch.setenv("LEADERID_ENV", "production")
    monkeypatch.setenv("LEADERID_SECRET_KEY", secrets.token_urlsafe(32))
    monkeypatch.setenv("LEADERID_RESEARCHER_TOKEN", secrets.token_urlsafe(32))
    monkeypatch.setenv("LEADERID_PUBLIC_URL", "https://study.leaderid.test")
    monkeypatch.setenv("LEADERID_DATA_DIR", str(data))
    monkeypatch.setenv("LEADERID_STUDY_FILES", str(study))
    upgrade(f"sqlite:///{data / 'leaderid.sqlite3'}")
    return data


def _problems(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str]:
    status = main(["doctor", *args])
    return status, capsys.readouterr().out


def test_a_good_configuration_passes(good: Path, capsys: pytest.CaptureFixture) -> None:
    status, out = _problems(capsys)
    assert status == 0, out
    assert "FAIL" not in out and out.rstrip().endswith("ready for production.")
    assert "LEADERID_SECRET_KEY: set, 43 characters" in out
    assert "study 'test-study': 6 stimuli ready" in out


@pytest.mark.parametrize("name", ["LEADERID_SECRET_KEY", "LEADERID_RESEARCHER_TOKEN"])
def test_a_short_or_missing_secret_fails(name: str, good: Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setenv(name, "x" * 31)
    status, out = _problems(capsys)
    assert status == 1
    assert f"FAIL  {name}: 31 characters, fewer than 32" in out
    assert "secrets.token_urlsafe(32)" in out and "1 problem: fix it" in out
    monkeypatch.setenv(name, "")
    status, out = _problems(capsys)
    assert status == 1 and f"FAIL  {name}: not set" in out


def test_the_same_value_for_both_secrets_fails(good: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LEADERID_RESEARCHER_TOKEN", "y" * 40)
    monkeypatch.setenv("LEADERID_SECRET_KEY", "y" * 40)
    assert [f.detail for f in check() if not f.ok] == [
        "the secret key and the researcher token are the same"]


@pytest.mark.parametrize("url, says", [
    ("http://study.leaderid.test", "is not an https:// address"),
    ("https://study.example.org", "the template's example name"),
    ("", "not set"),
])
def test_the_public_url_must_be_https_and_yours(url: str, says: str, good: Path,
                                                 monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setenv("LEADERID_PUBLIC_URL", url)
    status, out = _problems(capsys)
    assert status == 1 and f"FAIL  LEADERID_PUBLIC_URL: {url}".rstrip() in out and says in out


def test_development_mode_fails(good: Path, monkeypatch: pytest.MonkeyPatch,
                                capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setenv("LEADERID_ENV", "development")
    status, out = _problems(capsys)
    assert status == 1 and "FAIL  mode: LEADERID_ENV is development" in out


def test_a_trailing_comment_is_named(good: Path, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture) -> None:
    """What systemd makes of ``LEADERID_ENTRY_RATE_LIMIT=30   # an hour``: the settings do not
    load, and doctor says which line is the cause."""
    monkeypatch.setenv("LEADERID_ENTRY_RATE_LIMIT", "30   # new sessions an hour")
    status, out = _problems(capsys)
    assert status == 1
    assert "FAIL  settings: they do not load" in out and "entry_rate_limit" in out
    assert ("FAIL  LEADERID_ENTRY_RATE_LIMIT: the value ends in what looks like a comment: "
            "'# new sessions an hour'") in out


def test_an_unreachable_database_fails(good: Path, monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setenv("DATABASE_URL", f"postgresql://leaderid:pw@127.0.0.1:{free_port()}/leaderid")
    status, out = _problems(capsys)
    assert status == 1
    assert "FAIL  database: 127.0.0.1:" in out and "is not reachable" in out
    assert "check DATABASE_URL" in out


def test_an_unmigrated_sqlite_database_fails(good: Path, capsys: pytest.CaptureFixture) -> None:
    (good / "leaderid.sqlite3").unlink()
    status, out = _problems(capsys)
    assert status == 1 and "does not exist yet" in out and "leaderid migrate" in out
    (good / "leaderid.sqlite3").write_bytes(b"")  # a file, but no schema
    status, out = _problems(capsys)
    assert status == 1 and "is reachable but not migrated" in out


def test_videos_not_built_fail_and_say_prepare_only(good: Path, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture) -> None:
    study = write_study_file(tmp_path / "unbuilt.toml", tmp_path / "nothing-here", name='"unbuilt"')
    monkeypatch.setenv("LEADERID_STUDY_FILES", f"{tmp_path / 'study.toml'},{study}")
    status, out = _problems(capsys)
    assert status == 1 and "ok    study 'test-study'" in out
    assert "FAIL  study 'unbuilt': its videos are not built" in out
    assert "run leaderid serve --prepare-only" in out


def test_a_set_without_the_studys_conditions_fails(good: Path, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   fake_set: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    study = write_study_file(tmp_path / "other.toml", fake_set, conditions='["ours"]')
    monkeypatch.setenv("LEADERID_STUDY_FILES", str(study))
    status, out = _problems(capsys)
    assert status == 1 and "FAIL  study 'test-study': its stimulus set does not fit it" in out
    assert "has no videos for ours" in out


def test_several_workers_need_postgres_and_redis(good: Path, monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture) -> None:
    status, out = _problems(capsys, "--workers", "2")
    assert status == 1
    assert "FAIL  database: SQLite" in out and "with --workers 2" in out
    assert "FAIL  LEADERID_REDIS_URL: not set, with --workers 2" in out
    monkeypatch.setenv("LEADERID_REDIS_URL", f"redis://127.0.0.1:{free_port()}/0")
    status, out = _problems(capsys)
    assert status == 1 and "does not answer" in out


def test_too_little_free_disk_fails(good: Path, capsys: pytest.CaptureFixture) -> None:
    status, out = _problems(capsys, "--min-free-gb", "1e9")  # a billion GB
    assert status == 1 and "FAIL  disk:" in out and "less than 1e+09 GB" in out


def _require_redis() -> str:
    url = redis_url(15)
    try:
        import redis

        redis.Redis.from_url(url, socket_connect_timeout=2).ping()
    except Exception as exc:  # noqa: BLE001
        missing(f"Redis at {REDIS_SERVER} is not usable: {exc}")
    return url


@pytest.mark.postgres
def test_postgres_two_workers_redis_and_the_clock(good: Path, monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture) -> None:
    """Unmigrated fails; migrated with Redis passes and says how far the clocks are apart; a
    clock 100 s off fails."""
    import time

    monkeypatch.setenv("LEADERID_REDIS_URL", _require_redis())
    try:
        scratch = scratch_database(pg_admin_url(), "leaderid_doctor")
        url = scratch.__enter__()
    except Exception as exc:  # noqa: BLE001
        missing(f"PostgreSQL is not usable: {exc}")
    try:
        monkeypatch.setenv("DATABASE_URL", url)
        status, out = _problems(capsys, "--workers", "2")
        assert status == 1 and "is reachable but not migrated" in out
        upgrade(url)
        status, out = _problems(capsys, "--workers", "2")
        assert status == 0, out
        assert "reachable, at the latest revision" in out and "answers" in out
        assert "this machine's clock and the database server's are " in out
        late = [f for f in check(workers=2, now=lambda: time.time() - 100) if not f.ok]
        assert len(late) == 1 and late[0].name == "clock" and "more than 2 s" in late[0].detail
        apart = re.match(r"this machine's clock and the database server's are ([0-9.]+) s apart "
                         r"\(this one behind\)", late[0].detail)
        assert apart and 99 < float(apart.group(1)) < 101, late[0].detail
    finally:
        scratch.__exit__(None, None, None)
