"""``leaderid restore ARCHIVE``: a backup back into an empty data folder and an empty database.

Everything that can be wrong is checked before anything is written: the target data folder must be
missing or empty and the database empty (a restore never merges into, or replaces, a site's data);
the archive is unpacked into a staging folder beside the data folder and verified whole (checksums,
truncation); its database kind must be the target's; its schema revision must be one this leaderid
knows; a study or stimulus file outside the data folder may exist already only with the same
content. Then the database is loaded (PostgreSQL in one transaction), the staged data folder is
renamed into place, and the outside files are written where they were.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from app.backup.archive import BackupError, read_archive
from app.backup.database import (
    check_empty_postgres,
    database_kind,
    pg_tool,
    restore_postgres,
    sqlite_file,
)
from app.settings import Settings

__all__ = ["restore"]


def _sha256(path: Path) -> str:
    sha = hashlib.sha256()
    with path.open("rb") as handle:
        while chunk := handle.read(1 << 20):
            sha.update(chunk)
    return sha.hexdigest()


def _check_data_dir(data_dir: Path) -> None:
    if data_dir.exists() and not data_dir.is_dir():
        raise BackupError(f"the data folder {data_dir} is a file; set LEADERID_DATA_DIR to a new "
                          f"folder")
    if data_dir.is_dir():
        held = sorted(p.name for p in data_dir.iterdir())
        if held:
            shown = ", ".join(held[:6]) + (", …" if len(held) > 6 else "")
            raise BackupError(f"the data folder {data_dir} is not empty ({shown}); restore only "
                              f"into a new or empty folder (set LEADERID_DATA_DIR to one); "
                              f"nothing was changed")


def _check_revision(url: str, revision: str) -> None:
    from alembic.script import ScriptDirectory
    from alembic.util import CommandError

    from app.storage.migrate import alembic_config

    try:
        found = ScriptDirectory.from_config(alembic_config(url)).get_revision(revision)
    except CommandError:
        found = None
    if found is None:
        raise BackupError(f"the backup's database is at schema revision {revision!r}, which this "
                          f"leaderid does not know (the backup was made by a newer version); "
                          f"install that version (or newer) to restore it")


def _outside_plan(members: dict[str, Any], staged: Path,
                  keep_existing: bool) -> tuple[list[tuple[Path, Path]], list[Path]]:
    """(archive file, target) pairs to write, and the targets kept as they are."""
    writes, kept, conflicts = [], [], []
    for name, meta in members.items():
        if meta.get("role") != "outside":
            continue
        target = Path(meta["path"])
        if not target.exists():
            writes.append((staged / name, target))
        elif keep_existing or (target.is_file() and _sha256(target) == meta["sha256"]):
            kept.append(target)
        else:
            conflicts.append(target)
    if conflicts:
        shown = ", ".join(str(p) for p in conflicts[:5]) + (", …" if len(conflicts) > 5 else "")
        raise BackupError(f"{len(conflicts)} study or stimulus files outside the data folder exist "
                          f"with other content than in the backup ({shown}); move them away, or "
                          f"pass --keep-existing-files to keep them as they are; nothing was "
                          f"changed")
    return writes, kept


def restore(settings: Settings, archive: Path, keep_existing: bool = False,
            progress: bool = True) -> dict[str, Any]:
    """Restore ``archive`` into the settings' data folder and database; returns the manifest."""
    say = print if progress else (lambda *a, **k: None)
    data_dir = settings.data_dir.resolve()
    url = settings.resolved_database_url()
    kind = database_kind(url)
    _check_data_dir(data_dir)
    if kind == "sqlite":
        db_file = sqlite_file(url)
        if db_file.exists() and db_file.stat().st_size > 0:
            raise BackupError(f"the SQLite database {db_file} exists already; restore only into "
                              f"a new database (move it away or point DATABASE_URL elsewhere); "
                              f"nothing was changed")
    else:
        pg_tool("pg_restore")
        check_empty_postgres(url)
    data_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{data_dir.name}.restoring-", dir=data_dir.parent))
    try:
        unpacked = staging / "archive"
        unpacked.mkdir()
        say(f"reading and checking {archive} …", flush=True)
        manifest = read_archive(archive, unpacked)
        database = manifest["database"]
        if database["kind"] != kind:
            hint = ("unset DATABASE_URL to restore into SQLite" if database["kind"] == "sqlite"
                    else "set DATABASE_URL to an empty PostgreSQL database")
            raise BackupError(f"the backup holds a {database['kind']} database, the target is "
                              f"{kind}; {hint}; nothing was changed")
        _check_revision(url, database["revision"])
        writes, kept = _outside_plan(manifest["members"], unpacked, keep_existing)
        # The new data folder, complete, beside the target; renamed into place once the database
        # is in.
        new_data = staging / "data"
        new_data.mkdir(mode=0o700)
        for name, meta in manifest["members"].items():
            if meta.get("role") == "data":
                target = new_data / meta["relative"]
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(unpacked / name, target)
                target.chmod(meta.get("mode", 0o600))
        dump = unpacked / database["member"]
        placed_db: Path | None = None
        if kind == "sqlite":
            if db_file.is_relative_to(data_dir):
                placed_db = new_data / db_file.relative_to(data_dir)
                placed_db.parent.mkdir(parents=True, exist_ok=True)
                os.replace(dump, placed_db)
            else:
                db_file.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(dump, db_file)
        else:
            say("loading the database with pg_restore …", flush=True)
            restore_postgres(url, dump)
        if data_dir.is_dir():
            data_dir.rmdir()  # checked empty above
        os.replace(new_data, data_dir)
        for source, target in writes:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    counts = ", ".join(f"{n} {t}" for t, n in database["counts"].items())
    say(f"restored the backup of {manifest['created_at']} ({database['kind']}, revision "
        f"{database['revision']}: {counts}) into {data_dir}; {len(writes)} files written outside "
        f"the data folder, {len(kept)} already there")
    files = " ".join(f"--study {s['file']}" for s in manifest.get("studies", []))
    say(f"start the site with: leaderid serve {files}".rstrip())
    return manifest
