"""The study a researcher's command names, looked up in the settings' database.

``open_study(slug)`` gives ``(settings, database, study context, Prolific study id)`` and disposes
of the database at the end (a probe study's records are read from the settings' data folder);
a database without studies, or without that one, is a ``ValueError``
that says what to do (the commands print it, nothing is changed).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

__all__ = ["open_study"]


@contextmanager
def open_study(slug: str) -> Iterator[tuple[Any, Any, Any, str | None]]:
    from sqlalchemy import inspect, select

    from app.settings import get_settings
    from app.storage.db import Database
    from app.storage.models import Study
    from app.study.store import StudyContext

    settings = get_settings()
    url = settings.resolved_database_url()
    where = url.split("@")[-1]
    db = Database(url, pool_size=2, max_overflow=0)
    try:
        if not inspect(db.engine).has_table("studies"):
            raise ValueError(f"the database at {where} holds no study yet; start the site with "
                             f"`leaderid serve` (or run `leaderid migrate`) and check "
                             f"LEADERID_DATA_DIR / DATABASE_URL")
        with db.read() as session:
            row = session.scalar(select(Study).where(Study.slug == slug))
            if row is None:
                names = session.scalars(select(Study.slug).order_by(Study.slug)).all()
                raise ValueError(f"no study {slug!r} in the database at {where}; it has: "
                                 f"{', '.join(names) or 'none'}")
            study, prolific_id = StudyContext.from_row(row), row.prolific_study_id
        if any(spec.mode == "probe" for spec in study.specs):
            # The probe records are where these settings' site writes them (a restored data
            # folder may sit elsewhere than the one the study was last synced with).
            study = replace(study, probe_dir=(settings.data_dir / "probe" / study.slug).resolve())
        yield settings, db, study, prolific_id
    finally:
        db.dispose()
