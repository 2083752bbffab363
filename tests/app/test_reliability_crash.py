"""Crashes lose nothing: ``benchmarks/crash_test.py``, run as a user runs it, SIGKILLs the real
server under 100 concurrent participants, twice, and restarts it; every acknowledged answer is
stored once, every participant resumes at the right trial and finishes with the code the database
holds (SQLite and PostgreSQL)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.app.needs import PG_SERVER, missing, pg_admin_url

ROOT = Path(__file__).resolve().parents[2]


def _require_postgres() -> None:
    from sqlalchemy import create_engine, text

    engine = create_engine(pg_admin_url())
    try:
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
    except Exception as exc:  # noqa: BLE001
        missing(f"PostgreSQL at {PG_SERVER} is not usable: {exc}")
    finally:
        engine.dispose()


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("backend", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_sigkill_under_load_loses_nothing(backend: str, tmp_path: Path) -> None:
    if backend == "postgres":
        _require_postgres()
    figures = tmp_path / "crash.json"
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "crash_test.py"), "--backend", backend,
         "--participants", "100", "--demos", "1", "--trials", "4", "--kills", "2",
         "--think", "0.2", "--ramp", "4.0", "--folder", str(tmp_path / "run"),
         "--json", str(figures)],
        cwd=ROOT, capture_output=True, text=True, timeout=290)
    print(done.stdout, done.stderr)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    (result,) = json.loads(figures.read_text())
    assert result["problems"] == [] and result["ok"]
    assert result["kills"] == 2
    assert result["expected_answers"] == 500
    assert result["stored"] == result["acknowledged"] == result["stored_distinct_trials"] == 500
    assert result["missing_after_kill"] == 0
    before = result["acknowledged_before_kills"]
    assert 0 < before[0] < before[1] < 500
    assert result["completed"] == result["codes_matching"] == 100
    assert result["outage_errors"] > 0  # the participants did meet the dead server
