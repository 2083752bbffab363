"""The database's part of a backup: a consistent snapshot of a live database, and its restoration
into an empty one.

SQLite: the online backup API (``sqlite3.Connection.backup``) copies every page in one step under
one read transaction, so the copy is the database as it was at one instant while the site's
writers go on (WAL mode lets them). PostgreSQL: ``pg_dump`` in its custom format, run on a
snapshot exported from a repeatable-read transaction in which the manifest's schema revision and
row counts are read too, so the figures describe exactly what was dumped. ``pg_restore`` loads it
in a single transaction: a restore that fails leaves the database as empty as it was.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
from pathlib import Path
from typing import Any

from sqlalchemy import create_engine, text
from sqlalchemy.engine import URL, make_url

from app.backup.archive import BackupError

__all__ = ["COUNTED", "check_empty_postgres", "database_kind", "libpq", "pg_tool",
           "restore_postgres", "snapshot_postgres", "snapshot_sqlite", "sqlite_file"]

# Tables whose row counts the manifest records (what a restore should bring back).
COUNTED = ("studies", "participants", "trials", "answers")


def database_kind(url: str) -> str:
    return "sqlite" if url.startswith("sqlite") else "postgresql"


def sqlite_file(url: str) -> Path:
    name = make_url(url).database
    if not name or name == ":memory:":
        raise BackupError(f"the SQLite database {url} is in memory; there is nothing to back up")
    return Path(name).resolve()


def _facts(rows: Any) -> dict[str, Any]:
    """The schema revision and counts from one open connection (sqlite3 cursor or SQLAlchemy)."""
    revision = rows("SELECT version_num FROM alembic_version")
    counts = {table: rows(f"SELECT count(*) FROM {table}") for table in COUNTED}
    return {"revision": revision, "counts": counts}


def snapshot_sqlite(url: str, dest: Path) -> dict[str, Any]:
    """Copy the live SQLite database of ``url`` to ``dest``; returns its revision and counts."""
    source_path = sqlite_file(url)
    if not source_path.is_file():
        raise BackupError(f"there is no SQLite database at {source_path}; check LEADERID_DATA_DIR "
                          f"(or DATABASE_URL) points at the site's data folder")
    source = sqlite3.connect(source_path, timeout=30)
    target = sqlite3.connect(dest)
    try:
        source.backup(target)  # pages=-1: one step, one read transaction, one instant
        target.execute("PRAGMA journal_mode=DELETE")  # one self-contained file
        check = target.execute("PRAGMA integrity_check").fetchone()[0]
        if check != "ok":
            raise BackupError(f"the SQLite database at {source_path} fails its integrity check "
                              f"({check}); no backup was written")
        try:
            facts = _facts(lambda sql: target.execute(sql).fetchone()[0])
        except (sqlite3.OperationalError, TypeError) as exc:
            raise BackupError(f"the SQLite database at {source_path} is not a migrated leaderid "
                              f"database ({exc}); run `leaderid migrate` or check the path") from exc
    finally:
        target.close()
        source.close()
    return {**facts, "sqlite_version": sqlite3.sqlite_version}


def pg_tool(name: str) -> str:
    found = shutil.which(name)
    if found is None:
        raise BackupError(f"{name} is not installed (it comes with PostgreSQL's client tools: "
                          f"`apt install postgresql-client` on Debian/Ubuntu); it is needed to "
                          f"back up or restore a PostgreSQL database")
    return found


def libpq(url: str) -> tuple[str, dict[str, str]]:
    """A libpq connection URI for ``url`` without its password, and the environment that carries
    the password (a password on the command line would show in the process list)."""
    parsed: URL = make_url(url)
    env = {**os.environ}
    if parsed.password:
        env["PGPASSWORD"] = str(parsed.password)
    uri = parsed.set(drivername="postgresql", password=None).render_as_string(hide_password=False)
    return uri, env


def _run(args: list[str], env: dict[str, str], what: str) -> str:
    done = subprocess.run(args, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise BackupError(f"{what} failed (exit status {done.returncode}): "
                          f"{done.stderr.strip()[-1500:]}")
    return done.stdout


def snapshot_postgres(url: str, dest: Path) -> dict[str, Any]:
    """``pg_dump --format=custom`` of the live database of ``url`` into ``dest``."""
    pg_dump = pg_tool("pg_dump")
    uri, env = libpq(url)
    engine = create_engine(url, isolation_level="REPEATABLE READ")
    try:
        with engine.connect() as conn:
            snapshot = conn.execute(text("SELECT pg_export_snapshot()")).scalar_one()
            try:
                facts = _facts(lambda sql: conn.execute(text(sql)).scalar_one())
            except Exception as exc:  # noqa: BLE001 - any failure here means "not our database"
                raise BackupError(f"the PostgreSQL database {make_url(url).database!r} is not a "
                                  f"migrated leaderid database ({str(exc).splitlines()[0]}); run "
                                  f"`leaderid migrate` or check DATABASE_URL") from exc
            # The exporting transaction stays open while pg_dump reads its snapshot.
            _run([pg_dump, "--format=custom", f"--snapshot={snapshot}", "--no-owner",
                  "--no-privileges", f"--file={dest}", f"--dbname={uri}"], env, "pg_dump")
    except BackupError:
        raise
    except Exception as exc:  # noqa: BLE001 - connection problems: say which database
        raise BackupError(f"could not read the PostgreSQL database "
                          f"{make_url(url).render_as_string(hide_password=True)}: "
                          f"{str(exc).splitlines()[0]}") from exc
    finally:
        engine.dispose()
    version = _run([pg_dump, "--version"], env, "pg_dump --version").strip()
    return {**facts, "pg_dump_version": version}


def check_empty_postgres(url: str) -> None:
    """Refuse a database that holds any table, view or sequence of its own."""
    shown = make_url(url).render_as_string(hide_password=True)
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            held = conn.execute(text(
                "SELECT n.nspname || '.' || c.relname FROM pg_class c "
                "JOIN pg_namespace n ON n.oid = c.relnamespace "
                "WHERE n.nspname NOT IN ('pg_catalog', 'information_schema') "
                "AND n.nspname NOT LIKE 'pg_toast%' AND c.relkind IN ('r', 'p', 'v', 'm', 'S', 'f') "
                "ORDER BY 1")).scalars().all()
    except Exception as exc:  # noqa: BLE001
        raise BackupError(f"could not connect to the PostgreSQL database {shown}: "
                          f"{str(exc).splitlines()[0]}; create it first (createdb) and check "
                          f"DATABASE_URL") from exc
    finally:
        engine.dispose()
    if held:
        shown_tables = ", ".join(held[:6]) + (", …" if len(held) > 6 else "")
        raise BackupError(f"the PostgreSQL database {shown} is not empty ({len(held)} tables and "
                          f"sequences: {shown_tables}); restore only into a new, empty database "
                          f"(createdb NAME, then DATABASE_URL=…/NAME); nothing was changed")


def restore_postgres(url: str, dump: Path) -> None:
    """Load ``dump`` into the (empty) database of ``url``, all or nothing."""
    pg_restore = pg_tool("pg_restore")
    uri, env = libpq(url)
    _run([pg_restore, "--exit-on-error", "--single-transaction", "--no-owner", "--no-privileges",
          f"--dbname={uri}", str(dump)], env, "pg_restore")
