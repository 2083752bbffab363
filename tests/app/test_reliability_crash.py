"""Crashes lose nothing: ``benchmarks/crash_test.py`` SIGKILLs the real server under 100 concurrent
participants, twice, and restarts it; every acknowledged answer is stored once, every participant
resumes at the right trial and finishes with the code the database holds (SQLite and PostgreSQL)."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.crash_test import run_crash
from tests.app.needs import PG_SERVER, missing, pg_admin_url


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("backend", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_sigkill_under_load_loses_nothing(backend: str, tmp_path: Path) -> None:
    if backend == "postgres":
        from sqlalchemy import create_engine, text

        engine = create_engine(pg_admin_url())
        try:
            with engine.connect() as conn:
                conn.execute(text("SELECT 1"))
        except Exception as exc:  # noqa: BLE001
            missing(f"PostgreSQL at {PG_SERVER} is not usable: {exc}")
        finally:
            engine.dispose()
    result = run_crash(backend, participants=100, demos=1, trials=4, kills=2, think=0.2,
                       ramp=4.0, folder=tmp_path / "run")
    print(result.line())
    assert result.problems == []
    assert result.kills == 2
    assert result.expected_answers == 500
    assert result.stored == result.acknowledged == result.stored_distinct_trials == 500
    assert result.missing_after_kill == 0
    assert 0 < result.acknowledged_before_kills[0] < result.acknowledged_before_kills[1] < 500
    assert result.completed == result.codes_matching == 100
    assert result.outage_errors > 0  # the participants did meet the dead server
