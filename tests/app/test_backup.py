"""``leaderid backup`` in the middle of a study and ``leaderid restore`` into a fresh site: the real
server runs in a subprocess with 20 participants answering over HTTP in threads; the backup is
taken while they answer; the archive is restored into a new data folder (and, on PostgreSQL, a new
database) and served again. Every answer acknowledged before the backup started is there, with
what the participant sent, and every participant's session goes on on the restored site to its
completion code (SQLite and PostgreSQL)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import time
from contextlib import ExitStack
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text

from tests.app.backup_site import Ledger, RemotePerson, answer_trials, write_site
from tests.app.live_server import ServeProcess, serve_environ
from tests.app.needs import PG_SERVER, missing, pg_admin_url
from tests.app.scratch_db import scratch_database

PEOPLE = 20
TRIALS = 20           # scored trials per participant (plus one practice video)
BEFORE_BACKUP = 2     # answers every participant has acknowledged when the backup starts
LEFT_FOR_RESTORED = 3  # answers every participant keeps for the restored site
THINK_S = 1.0


def _cli(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=240)


def _stored(url: str) -> dict[str, tuple[str, int, int]]:
    """Per trial token: the stored answer's idempotency key, choice and confidence."""
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            rows = conn.execute(text(
                "SELECT trials.token, answers.idempotency_key, answers.choice_label, "
                "answers.confidence FROM answers JOIN trials ON trials.id = answers.trial_id"))
            return {token: (key, choice, confidence) for token, key, choice, confidence in rows}
    finally:
        engine.dispose()


def _completed(url: str) -> int:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return conn.execute(text(
                "SELECT count(*) FROM participants WHERE status = 'completed'")).scalar_one()
    finally:
        engine.dispose()


def _run_people(target, people: list[RemotePerson], *args) -> list[threading.Thread]:  # noqa: ANN001
    threads = [threading.Thread(target=target, args=(i, p, *args), daemon=True)
               for i, p in enumerate(people)]
    for thread in threads:
        thread.start()
    return threads


def _join(threads: list[threading.Thread]) -> None:
    for thread in threads:
        thread.join(timeout=180)
        assert not thread.is_alive(), "a participant thread hung"


@pytest.mark.slow
@pytest.mark.timeout(420)
@pytest.mark.parametrize("backend", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_backup_mid_study_restores_every_acknowledged_answer_and_sessions_go_on(
        backend: str, tmp_path: Path) -> None:
    with ExitStack() as stack:
        urls: dict[str, str] = {}
        if backend == "postgres":
            if shutil.which("pg_dump") is None or shutil.which("pg_restore") is None:
                missing("pg_dump / pg_restore (PostgreSQL's client tools) are not installed")
            try:
                for side in ("a", "b"):
                    urls[side] = stack.enter_context(
                        scratch_database(pg_admin_url(), f"leaderid_backup_{side}"))
            except Exception as exc:  # noqa: BLE001
                missing(f"PostgreSQL at {PG_SERVER} is not usable: {exc}")
        site_a, site_b = tmp_path / "site-a", tmp_path / "site-b"
        site_a.mkdir()
        site_b.mkdir()
        data_a, data_b = site_a / "data", site_b / "data"
        study_file = write_site(tmp_path, data_a, participants=PEOPLE, trials=TRIALS)
        db = {side: {"DATABASE_URL": url} for side, url in urls.items()}
        env_a = serve_environ(data_a, **db.get("a", {}))
        env_b = serve_environ(data_b, **db.get("b", {}))
        url_a = urls.get("a", f"sqlite:///{data_a / 'leaderid.sqlite3'}")
        url_b = urls.get("b", f"sqlite:///{data_b / 'leaderid.sqlite3'}")

        server_a = ServeProcess(site_a, ["--study", str(study_file)], env_a)
        server_a.start()
        stack.callback(server_a.stop)
        ledger, stop = Ledger(), threading.Event()
        people = [RemotePerson(server_a.base) for _ in range(PEOPLE)]
        at_most = 1 + TRIALS - LEFT_FOR_RESTORED

        def first_part(number: int, person: RemotePerson) -> None:
            try:
                person.begin()
                answer_trials(number, person, ledger, stop, THINK_S, at_most)
            except Exception as exc:  # noqa: BLE001 - reported by the main thread
                ledger.errors.append(f"participant {number}: {exc!r}")

        threads = _run_people(first_part, people)
        while min(ledger.per_person(PEOPLE)) < BEFORE_BACKUP and not ledger.errors:
            threading.Event().wait(0.05)
        assert not ledger.errors, ledger.errors
        # Acknowledged before the backup starts: these must all be in the archive.
        before = ledger.acknowledged()
        done = _cli(["backup", str(tmp_path / "site.tar.gz"), "--study", str(study_file)], env_a,
                    site_a)
        during = ledger.acknowledged()[len(before):]
        # Answers acknowledged after the backup returned are certainly after its snapshot: wait for
        # some, so that the check below does not hang on how fast the snapshot was taken.
        returned, deadline = len(ledger.acknowledged()), time.monotonic() + 60
        while (len(ledger.acknowledged()) < returned + PEOPLE // 2 and not ledger.errors
               and time.monotonic() < deadline):
            threading.Event().wait(0.05)
        stop.set()
        _join(threads)
        assert done.returncode == 0, done.stdout + done.stderr
        assert not ledger.errors, ledger.errors
        assert during, "no participant answered while the backup ran"
        server_a.stop()
        # The new machine has neither the data folder nor the study file: both come back.
        study_file.unlink()
        restored = _cli(["restore", str(tmp_path / "site.tar.gz")], env_b, site_b)
        assert restored.returncode == 0, restored.stdout + restored.stderr
        assert study_file.is_file()
        assert (data_b / "secret_key").is_file()

        stored = _stored(url_b)
        for ack in before:
            assert stored.get(ack.token) == (ack.key, ack.choice, ack.confidence), ack
        # Nothing appears that no participant sent.
        assert set(stored) <= ledger.sent
        # The snapshot fell in the middle: answers went on being acknowledged after it.
        assert len(before) <= len(stored) < len(ledger.acknowledged())

        server_b = ServeProcess(site_b, ["--study", str(study_file)], env_b)
        server_b.start()
        stack.callback(server_b.stop)
        resumed: list[int] = [0] * PEOPLE
        finished: list[int] = [0] * PEOPLE

        def second_part(number: int, person: RemotePerson) -> None:
            try:
                person.move_to(server_b.base)
                resumed[number] = answer_trials(number, person, ledger, threading.Event(), 0.0)
                finished[number] = person.questionnaire().status_code
            except Exception as exc:  # noqa: BLE001
                ledger.errors.append(f"participant {number}: {exc!r}")

        _join(_run_people(second_part, people))
        assert not ledger.errors, ledger.errors
        # Each session went on where the restored database left it, on the old cookie and token.
        assert min(resumed) >= LEFT_FOR_RESTORED
        assert finished == [303] * PEOPLE
        final = _stored(url_b)
        assert len(final) == PEOPLE * (1 + TRIALS)
        for ack in before:
            assert final[ack.token] == (ack.key, ack.choice, ack.confidence)
        assert _completed(url_b) == PEOPLE
        assert "Traceback" not in server_b.output()
        print(f"[{backend}] acknowledged before the backup {len(before)}, while it ran "
              f"{len(during)}, in the archive {len(stored)}; answered on the restored site "
              f"{sum(resumed)}")
        assert url_a != url_b
