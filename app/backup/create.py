"""``leaderid backup OUT``: one archive of a site that may be serving right now.

What goes in, and why:

- the database, as a consistent snapshot (``app.backup.database``);
- the data folder (``LEADERID_DATA_DIR``) but for the live database files and the logs:
  ``secrets.json`` holds the secret seeds the stimulus sets were built with, the development
  ``secret_key`` / ``researcher_token`` sign the participants' sessions (without them no session
  could continue after a restore), and the stimulus sets under ``stimuli/`` are the videos the
  stored trials point at;
- every study file, and every stimulus set kept outside the data folder, with its absolute path
  (restored there).

The database is snapshotted first: files written after it (a new study's seed) can only be newer
than what the database refers to, never older.
"""

from __future__ import annotations

import platform
import tempfile
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

from app.backup.archive import FORMAT, FORMAT_VERSION, ArchiveWriter, BackupError
from app.backup.database import database_kind, snapshot_postgres, snapshot_sqlite, sqlite_file
from app.settings import Settings

__all__ = ["DATABASE_MEMBER", "backup", "backup_path", "data_files"]

DATABASE_MEMBER = {"sqlite": "database/leaderid.sqlite3", "postgresql": "database/leaderid.pgdump"}
# Left out of the data folder's copy: the live database (its snapshot goes in instead), the logs,
# and half-written files of other writers.
SKIPPED_DIRS = ("logs",)
SKIPPED_SUFFIXES = (".tmp", ".partial", "-wal", "-shm", "-journal")


def backup_path(out: Path, now: datetime) -> Path:
    """``OUT`` itself, or a new time-stamped name inside it when it is a folder (for cron)."""
    if out.is_dir():
        return out / f"leaderid-backup-{now.strftime('%Y%m%dT%H%M%SZ')}.tar.gz"
    return out


def _inside(path: Path, folder: Path) -> bool:
    return path.resolve().is_relative_to(folder.resolve())


def data_files(data_dir: Path, skip: set[Path]) -> list[Path]:
    """The data folder's files to archive, in a stable order."""
    found = []
    for path in sorted(data_dir.rglob("*")):
        relative = path.relative_to(data_dir)
        if relative.parts[0] in SKIPPED_DIRS or not path.is_file():
            continue
        if path.name.endswith(SKIPPED_SUFFIXES) or path.resolve() in skip:
            continue
        found.append(path)
    return found


def _outside_files(settings: Settings, study_files: list[Path]) -> tuple[list[dict[str, str]], list[Path]]:
    """The studies (name, file) and the files outside the data folder that they need."""
    from app.study.definition import load_study_definition

    studies, outside = [], []
    for file in study_files:
        definition = load_study_definition(file)
        studies.append({"name": definition.name, "file": str(file.resolve())})
        outside.append(file.resolve())
        root = definition.stimuli_dir(settings.stimuli_dir())
        if root.is_dir() and not _inside(root, settings.data_dir):
            outside.extend(p.resolve() for p in sorted(root.rglob("*")) if p.is_file())
    unique = list(dict.fromkeys(p for p in outside if not _inside(p, settings.data_dir)))
    return studies, unique


def backup(settings: Settings, out: Path, study_files: list[Path] | None = None,
           progress: bool = True) -> dict[str, Any]:
    """Write the archive; returns its manifest (without the member list) and path."""
    now = datetime.now(UTC)
    target = backup_path(out, now)
    if target.exists():
        raise BackupError(f"{target} already exists; a backup never overwrites one: give a new "
                          f"file name, or a folder to put a time-stamped archive in")
    if not target.parent.is_dir():
        raise BackupError(f"the folder {target.parent} does not exist; create it first")
    data_dir = settings.data_dir
    if not data_dir.is_dir():
        raise BackupError(f"the data folder {data_dir.resolve()} does not exist; set "
                          f"LEADERID_DATA_DIR to the site's data folder")
    url = settings.resolved_database_url()
    kind = database_kind(url)
    studies, outside = _outside_files(settings, list(study_files or settings.study_files))
    skip = {target.resolve()}
    if kind == "sqlite":
        live = sqlite_file(url)
        skip |= {live, Path(f"{live}-wal"), Path(f"{live}-shm"), Path(f"{live}-journal")}
    say = print if progress else (lambda *a, **k: None)
    writer = ArchiveWriter(target)
    try:
        with tempfile.TemporaryDirectory(prefix="leaderid-backup-") as tmp:
            dump = Path(tmp) / "database"
            facts = (snapshot_sqlite(url, dump) if kind == "sqlite" else snapshot_postgres(url, dump))
            say(f"database ({kind}) snapshot taken: revision {facts['revision']}, "
                + ", ".join(f"{n} {t}" for t, n in facts["counts"].items()), flush=True)
            writer.add_file(DATABASE_MEMBER[kind], dump, role="database")
        files = data_files(data_dir, skip)
        for path in files:
            relative = path.relative_to(data_dir).as_posix()
            writer.add_file(f"data/{relative}", path, role="data", relative=relative,
                            mode=path.stat().st_mode & 0o777)
        for number, path in enumerate(outside):
            writer.add_file(f"outside/{number:05d}-{path.name}", path, role="outside",
                            path=str(path))
        manifest = {
            "format": FORMAT, "format_version": FORMAT_VERSION,
            "created_at": now.isoformat(timespec="seconds"),
            "leaderid_version": metadata.version("leaderid"),
            "python": platform.python_version(),
            "database": {"kind": kind, "member": DATABASE_MEMBER[kind], **facts},
            "data_dir": str(data_dir.resolve()),
            "studies": studies,
        }
        writer.finish(manifest)
    except BaseException:
        writer.abandon()
        raise
    say(f"backup written to {target} ({target.stat().st_size / 1e6:.1f} MB): the database, "
        f"{len(files)} files of the data folder, {len(outside)} study and stimulus files from "
        f"outside it; restore with `leaderid restore {target}` into an empty data folder and "
        f"database")
    return {**manifest, "path": str(target)}
