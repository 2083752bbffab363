"""Backups and restores refused: a missing, truncated, altered or foreign archive; a restore over a
non-empty data folder or database, into the other kind of database, over different files outside
the data folder, or of a schema this leaderid does not know. Each stops with a message that says
what was wrong, and changes nothing. And a backup never overwrites an archive or leaves half of
one."""

from __future__ import annotations

import io
import json
import shutil
import tarfile
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text

from app import cli
from app.backup.archive import BackupError
from app.backup.create import backup
from app.backup.restore import restore
from app.settings import Settings, get_settings
from app.storage.migrate import upgrade
from tests.app.flow import complete_session
from tests.app.needs import PG_SERVER, missing, pg_admin_url
from tests.app.scratch_db import scratch_database
from tests.app.study_env import env_for_file, write_study_file


def _settings(data_dir: Path, url: str | None = None, study: Path | None = None) -> Settings:
    # DATABASE_URL is the setting's name (its alias); ``database_url=`` would be ignored.
    return Settings(_env_file=None, data_dir=data_dir, DATABASE_URL=url,
                    study_files=[study] if study else [])


@pytest.fixture
def site(tmp_path: Path, fake_set: Path) -> tuple[Settings, Path]:
    """A SQLite site with one finished participant; (its settings, its archive)."""
    data = tmp_path / "site"
    url = f"sqlite:///{data / 'leaderid.sqlite3'}"
    upgrade(url)
    study = write_study_file(tmp_path / "study.toml", fake_set)
    env = env_for_file(tmp_path, url, study, fake_set)
    with env.client:
        complete_session(env, lambda leader, role, n: leader)
    env.db.dispose()
    settings = _settings(data, None, study)
    (data / "secrets.json").write_text('{"stimulus_seeds": {"test-study": 7}}')
    archive = Path(backup(settings, tmp_path / "site.tar.gz", progress=False)["path"])
    return settings, archive


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()} if folder.exists() else {}


def _refused(settings: Settings, archive: Path, match: str, **options: bool) -> None:
    before = _tree(settings.data_dir)
    with pytest.raises(BackupError, match=match):
        restore(settings, archive, progress=False, **options)
    assert _tree(settings.data_dir) == before
    leftovers = [p.name for p in settings.data_dir.parent.glob(".*restoring*")]
    assert not leftovers, leftovers


def _rewrite(archive: Path, out: Path, change) -> Path:  # noqa: ANN001
    """A copy of ``archive`` with each member's bytes passed through ``change(name, data)``."""
    with tarfile.open(archive) as src, tarfile.open(out, "w:gz") as dst:
        for member in src.getmembers():
            data = change(member.name, src.extractfile(member).read())
            if data is None:
                continue
            info = tarfile.TarInfo(member.name)
            info.size = len(data)
            dst.addfile(info, io.BytesIO(data))
    return out


def test_the_archive_restores_with_the_participant(site, tmp_path: Path) -> None:
    _, archive = site
    target = _settings(tmp_path / "new")
    manifest = restore(target, archive, progress=False)
    assert manifest["database"]["counts"]["answers"] == 3
    assert json.loads((tmp_path / "new" / "secrets.json").read_text())["stimulus_seeds"] == {
        "test-study": 7}
    engine = create_engine(target.resolved_database_url())
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM answers")).scalar_one() == 3
        assert conn.execute(text("SELECT status FROM participants")).scalar_one() == "completed"
    engine.dispose()


def test_a_missing_archive(tmp_path: Path) -> None:
    target = _settings(tmp_path / "new")
    _refused(target, tmp_path / "nothing.tar.gz", "there is no backup archive at")
    assert not (tmp_path / "new").exists()


def test_a_truncated_archive(site, tmp_path: Path) -> None:
    _, archive = site
    cut = tmp_path / "cut.tar.gz"
    cut.write_bytes(archive.read_bytes()[: archive.stat().st_size // 2])
    _refused(_settings(tmp_path / "new"), cut, "damaged or truncated")


def test_an_altered_member(site, tmp_path: Path) -> None:
    _, archive = site
    altered = _rewrite(archive, tmp_path / "altered.tar.gz",
                       lambda name, data: b'{"stimulus_seeds": {"test-study": 8}}'
                       if name == "data/secrets.json" else data)
    _refused(_settings(tmp_path / "new"), altered,
             "the checksum of 'data/secrets.json' does not match the manifest")


def test_a_member_missing_or_added(site, tmp_path: Path) -> None:
    _, archive = site
    dropped = _rewrite(archive, tmp_path / "dropped.tar.gz",
                       lambda name, data: None if name == "data/secrets.json" else data)
    _refused(_settings(tmp_path / "new"), dropped, "lacks 'data/secrets.json'")
    added = tmp_path / "added.tar.gz"
    with tarfile.open(archive) as src, tarfile.open(added, "w:gz") as dst:
        for member in src.getmembers():
            if member.name == "manifest.json":
                extra = tarfile.TarInfo("data/planted.txt")
                extra.size = 3
                dst.addfile(extra, io.BytesIO(b"bad"))
            dst.addfile(member, src.extractfile(member))
    _refused(_settings(tmp_path / "new"), added, "holds data/planted.txt, which its manifest")
    no_manifest = _rewrite(archive, tmp_path / "no-manifest.tar.gz",
                           lambda name, data: None if name == "manifest.json" else data)
    _refused(_settings(tmp_path / "new"), no_manifest, "has no manifest.json")


def test_not_a_backup(tmp_path: Path) -> None:
    junk = tmp_path / "junk.tar.gz"
    junk.write_bytes(b"this is not a tar archive at all\n" * 20)
    _refused(_settings(tmp_path / "new"), junk, "damaged or truncated")
    foreign = tmp_path / "foreign.tar.gz"
    with tarfile.open(foreign, "w:gz") as tar:
        body = json.dumps({"format": "something-else"}).encode()
        info = tarfile.TarInfo("manifest.json")
        info.size = len(body)
        tar.addfile(info, io.BytesIO(body))
    _refused(_settings(tmp_path / "new"), foreign, "is not a leaderid backup")


def test_a_schema_this_version_does_not_know(site, tmp_path: Path) -> None:
    _, archive = site

    def newer(name: str, data: bytes) -> bytes:
        if name != "manifest.json":
            return data
        manifest = json.loads(data)
        manifest["database"]["revision"] = "9999"
        return json.dumps(manifest).encode()

    _refused(_settings(tmp_path / "new"), _rewrite(archive, tmp_path / "newer.tar.gz", newer),
             "revision '9999', which this leaderid does not know")


def test_over_a_non_empty_data_folder(site, tmp_path: Path) -> None:
    _, archive = site
    folder = tmp_path / "used"
    folder.mkdir()
    (folder / "notes.txt").write_text("keep me")
    _refused(_settings(folder), archive, "is not empty")
    assert (folder / "notes.txt").read_text() == "keep me"


def test_over_a_non_empty_sqlite_database(site, tmp_path: Path) -> None:
    settings, archive = site
    # The site's own database, from an empty data folder: refused, the database untouched.
    live = settings.resolved_database_url()
    before = (settings.data_dir / "leaderid.sqlite3").read_bytes()
    _refused(_settings(tmp_path / "new", live), archive, "exists already")
    assert (settings.data_dir / "leaderid.sqlite3").read_bytes() == before


def test_different_files_outside_the_data_folder(site, tmp_path: Path) -> None:
    settings, archive = site
    study = settings.study_files[0]
    study.write_text(study.read_text().replace('title = "Test study"', 'title = "Edited"'))
    _refused(_settings(tmp_path / "new"), archive, "exist with other content than in the backup")
    assert 'title = "Edited"' in study.read_text()
    restore(_settings(tmp_path / "new"), archive, keep_existing=True, progress=False)
    assert 'title = "Edited"' in study.read_text()
    study.unlink()
    restore(_settings(tmp_path / "newer"), archive, progress=False)
    assert 'title = "Test study"' in study.read_text()


def test_the_cli_says_what_is_wrong(site, tmp_path: Path, monkeypatch, capsys) -> None:
    _, archive = site
    monkeypatch.setenv("LEADERID_DATA_DIR", str(tmp_path / "cli"))
    monkeypatch.delenv("DATABASE_URL", raising=False)
    monkeypatch.delenv("LEADERID_DATABASE_URL", raising=False)
    get_settings.cache_clear()
    try:
        assert cli.main(["restore", str(tmp_path / "missing.tar.gz")]) == 2
        assert "there is no backup archive at" in capsys.readouterr().err
        assert cli.main(["backup", str(archive)]) == 2
        assert "already exists; a backup never overwrites one" in capsys.readouterr().err
    finally:
        get_settings.cache_clear()


def test_a_failed_backup_leaves_no_archive(tmp_path: Path, fake_set: Path) -> None:
    study = write_study_file(tmp_path / "study.toml", fake_set)
    (tmp_path / "data").mkdir()
    with pytest.raises(BackupError, match="there is no SQLite database at"):
        backup(_settings(tmp_path / "data", None, study), tmp_path / "x.tar.gz", progress=False)
    assert sorted(p.name for p in tmp_path.glob("x.tar.gz*")) == []


def _tables(url: str) -> int:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return conn.execute(text("SELECT count(*) FROM information_schema.tables "
                                     "WHERE table_schema = 'public'")).scalar_one()
    finally:
        engine.dispose()


@pytest.mark.postgres
def test_postgres_targets(site, tmp_path: Path) -> None:
    """A SQLite archive is refused by a PostgreSQL target; a PostgreSQL archive by a database
    that holds tables; both leave the database as it was."""
    settings, archive = site
    if shutil.which("pg_restore") is None:
        missing("pg_restore (PostgreSQL's client tools) is not installed")
    try:
        scratch = scratch_database(pg_admin_url(), "leaderid_restore")
        url = scratch.__enter__()
    except Exception as exc:  # noqa: BLE001
        missing(f"PostgreSQL at {PG_SERVER} is not usable: {exc}")
    try:
        _refused(_settings(tmp_path / "new", url), archive,
                 "the backup holds a sqlite database, the target is postgresql")
        assert _tables(url) == 0
        upgrade(url)
        held = _tables(url)
        _refused(_settings(tmp_path / "new", url), archive, "is not empty")
        assert _tables(url) == held
    finally:
        scratch.__exit__(None, None, None)
