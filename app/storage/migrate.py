"""Database migrations, run from the package: ``upgrade(url)`` is ``alembic upgrade head``.

The Alembic scripts live in ``migrations/`` beside the package; the configuration is built here in
code (``alembic.ini`` at the top level is only for running ``alembic`` by hand).
"""

from __future__ import annotations

from alembic import command
from alembic.config import Config

from app.paths import MIGRATIONS_DIR, require_dir

__all__ = ["alembic_config", "ensure_sqlite_folder", "upgrade"]


def ensure_sqlite_folder(url: str) -> None:
    """SQLite creates the database file but not its folder."""
    if url.startswith("sqlite:///"):
        from pathlib import Path

        Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)


def alembic_config(url: str) -> Config:
    config = Config()
    config.set_main_option("script_location", str(require_dir(MIGRATIONS_DIR, "migrations")))
    # Passed as an attribute, not an ini option, so a password with "%" needs no escaping.
    config.attributes["database_url"] = url
    return config


def upgrade(url: str, revision: str = "head") -> None:
    """Bring the database at ``url`` to ``revision`` (creating it on SQLite)."""
    ensure_sqlite_folder(url)
    command.upgrade(alembic_config(url), revision)
