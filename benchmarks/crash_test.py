"""Crash test of the study site: SIGKILL the server under load, restart it, lose nothing.

Starts ``python -m app.cli serve`` (uvicorn, one process) on a throw-away data folder and database
with a tiny stimulus set, and runs N concurrent simulated participants over HTTP through the same
JSON API the task page uses (MTurk-style entry, consent, instructions check, every trial: fetch,
a range request on the question video, the space press, the answer; questionnaire, completion
page). Each participant behaves like ``static/task.js``: a request that fails (connection refused
or reset, 5xx) is retried with backoff, an answer always with the same idempotency key, and after
an outage the participant goes on from what the server says (``/next``, ``/api/trial``).

While they run, the server is killed with SIGKILL ``--kills`` times (when 0.5/k, 1.5/k, … of the
expected answers are acknowledged, at a moment answers are on the wire) and restarted. Checked, and printed as figures:

- right after each kill, with the server dead: every answer acknowledged (2xx) before the kill is
  in the database;
- at the end: answers stored == acknowledged == participants × trials, one answer per trial, each
  with the key, choice and confidence the participant sent (a retry is never counted twice);
- every trial the server issues is the participant's next unanswered one (resume at the right
  trial), every participant finishes and sees the completion code the database holds;
- no 5xx other than the outage's, no traceback in the server's log.

    python benchmarks/crash_test.py                          # 100 participants, both databases
    python benchmarks/crash_test.py --backend sqlite --participants 200 --kills 3

Exit status 1 when any check fails. ``tests/app/test_reliability_crash.py`` runs it in CI.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import shutil
import sys
import tempfile
import time
from collections import Counter
from contextlib import nullcontext
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.crash_participant import (  # noqa: E402
    SLUG,
    CrashResult,
    GaveUp,
    Harness,
    SimParticipant,
)
from tests.app.live_server import ServeProcess, serve_environ  # noqa: E402
from tests.app.scratch_db import scratch_database  # noqa: E402
from tests.app.study_env import write_bench_study  # noqa: E402

__all__ = ["run_crash"]

PG_ADMIN = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def stored_tokens(url: str) -> set[str]:
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return {t for (t,) in conn.execute(text(
                "SELECT trials.token FROM answers JOIN trials ON trials.id = answers.trial_id"))}
    finally:
        engine.dispose()


def final_check(url: str, harness: Harness) -> None:
    from sqlalchemy import create_engine, text

    result = harness.result
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            rows = conn.execute(text(
                "SELECT trials.token, answers.idempotency_key, answers.choice_label, "
                "answers.confidence, trials.position FROM answers "
                "JOIN trials ON trials.id = answers.trial_id")).all()
            result.stored = len(rows)
            result.stored_distinct_trials = conn.execute(text(
                "SELECT count(DISTINCT trial_id) FROM answers")).scalar_one()
            codes = dict(conn.execute(text(
                "SELECT w.worker_id, p.completion_code FROM participants p "
                "JOIN worker_identities w ON w.participant_id = p.id "
                "WHERE p.status = 'completed'")).all())
            per_participant = conn.execute(text(
                "SELECT count(*) FROM answers GROUP BY participant_id")).scalars().all()
    finally:
        engine.dispose()
    result.completed = len(codes)
    result.codes_matching = sum(1 for w, c in harness.codes.items() if codes.get(w) == c)
    stored = {token: (key, choice, conf, pos) for token, key, choice, conf, pos in rows}
    for token, ack in harness.acked.items():
        found = stored.get(token)
        if found is None:
            harness.problem(f"acknowledged answer to trial {token} is not in the database")
        elif found != (ack.key, ack.choice, ack.confidence, ack.position):
            harness.problem(f"trial {token}: stored {found}, sent {ack}")
    extra = set(stored) - set(harness.acked)
    if extra:
        harness.problem(f"{len(extra)} stored answers were never acknowledged")
    if result.stored != result.stored_distinct_trials:
        harness.problem("a trial has more than one stored answer")
    per = result.expected_answers // max(result.participants, 1)
    if any(n != per for n in per_participant) or len(per_participant) != result.participants:
        harness.problem(f"answers per participant {Counter(per_participant)}, expected {per} each")
    if not (result.stored == result.acknowledged == result.expected_answers):
        harness.problem(f"stored {result.stored}, acknowledged {result.acknowledged}, expected "
                        f"{result.expected_answers}")
    if result.completed != result.participants or result.codes_matching != result.participants:
        harness.problem(f"completed {result.completed}, codes matching {result.codes_matching} of "
                        f"{result.participants}")


async def _drive(server: ServeProcess, url: str, harness: Harness, participants: int, kills: int,
                 think: float, ramp: float, seed: int) -> None:
    result = harness.result
    rng = random.Random(seed)
    base = f"http://127.0.0.1:{server.port}"

    async def one(i: int) -> None:
        await asyncio.sleep(ramp * i / max(participants, 1))
        person = SimParticipant(i, base, harness, think, random.Random(rng.random()))
        try:
            await person.run()
        except GaveUp as exc:
            harness.problem(str(exc))

    async def killer() -> None:
        for k in range(1, kills + 1):
            target = result.expected_answers * (k - 0.5) / kills  # 1 kill: at half; 2: 1/4, 3/4
            while result.acknowledged < target:
                if all(t.done() for t in people):
                    harness.problem(f"the participants finished before kill {k}")
                    return
                await asyncio.sleep(0.02)
            # Aim the kill at a moment when answers are on the wire (sent, not yet acknowledged).
            aim = time.monotonic() + 2.0
            while not harness.in_flight and time.monotonic() < aim:
                await asyncio.sleep(0.001)
            before = set(harness.acked)
            result.in_flight_at_kills += len(harness.in_flight)
            result.stages_at_kills.append(dict(Counter(harness.stage.values())))
            down = time.monotonic()
            server.kill()
            result.kills += 1
            result.acknowledged_before_kills.append(len(before))
            # The server is dead: what it acknowledged must already be in the database.
            missing = before - await asyncio.to_thread(stored_tokens, url)
            result.missing_after_kill += len(missing)
            if missing:
                harness.problem(f"kill {k}: {len(missing)} acknowledged answers are not stored")
            await asyncio.to_thread(server.start)
            result.downtime_s.append(time.monotonic() - down)

    people = [asyncio.ensure_future(one(i)) for i in range(participants)]
    await asyncio.gather(killer(), *people)


def run_crash(backend: str, *, participants: int = 100, demos: int = 1, trials: int = 6,
              kills: int = 2, think: float = 0.3, ramp: float = 6.0, seed: int = 0,
              folder: Path | None = None) -> CrashResult:
    """One crash run on ``backend`` ("sqlite" or "postgres"); see the module docstring."""
    own_folder = folder is None
    folder = Path(tempfile.mkdtemp(prefix=f"leaderid-crash-{backend}-")) if folder is None else folder
    folder.mkdir(parents=True, exist_ok=True)
    study = write_bench_study(folder, SLUG, "Crash test study", demos, trials, participants)
    result = CrashResult(backend=backend, participants=participants,
                         expected_answers=participants * (demos + trials))
    harness = Harness(result)
    database = scratch_database(PG_ADMIN, "leaderid_crash") if backend == "postgres" else nullcontext()
    with database as pg_url:
        url = pg_url or f"sqlite:///{folder / 'data' / 'leaderid.sqlite3'}"
        env = serve_environ(folder / "data", LEADERID_ENV="development",
                            LEADERID_SECRET_KEY="crash-test-secret",
                            LEADERID_RESEARCHER_TOKEN="crash-test-researcher",
                            LEADERID_ENTRY_RATE_LIMIT="0", PYTHONPATH=str(ROOT))
        if pg_url:
            env["DATABASE_URL"] = pg_url
        server = ServeProcess(folder, ["--study", str(study)], env)
        started = time.perf_counter()
        try:
            server.start()
            asyncio.run(_drive(server, url, harness, participants, kills, think, ramp, seed))
            result.wall_s = time.perf_counter() - started
            final_check(url, harness)
        finally:
            server.stop()
            log = folder / "data" / "logs" / "site.log"
            if log.is_file() and ("Traceback" in log.read_text() or " ERROR " in log.read_text()):
                harness.problem(f"the server logged errors:\n{log.read_text()[-3000:]}")
    if own_folder and result.ok:
        shutil.rmtree(folder, ignore_errors=True)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=["sqlite", "postgres", "both"], default="both")
    parser.add_argument("--participants", type=int, default=100)
    parser.add_argument("--demos", type=int, default=1)
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--kills", type=int, default=2, help="SIGKILLs during the run")
    parser.add_argument("--think", type=float, default=0.3,
                        help="mean seconds per trial spent watching and choosing")
    parser.add_argument("--ramp", type=float, default=6.0,
                        help="seconds over which the participants arrive")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    parser.add_argument("--folder", type=Path, help="keep each run's files in FOLDER/BACKEND "
                        "(default: a temporary folder, removed when the run is OK)")
    args = parser.parse_args(argv)
    backends = ["sqlite", "postgres"] if args.backend == "both" else [args.backend]
    results = []
    for backend in backends:
        print(f"[{backend}] {args.participants} participants × {args.demos}+{args.trials} trials, "
              f"{args.kills} SIGKILLs …", flush=True)
        result = run_crash(backend, participants=args.participants, demos=args.demos,
                           trials=args.trials, kills=args.kills, think=args.think, ramp=args.ramp,
                           seed=args.seed, folder=args.folder / backend if args.folder else None)
        results.append(result)
        print(result.line(), flush=True)
        print(f"  where the participants were at each kill: {result.stages_at_kills}")
        for problem in result.problems[:20]:
            print("  problem:", problem)
    if args.json:
        args.json.write_text(json.dumps([{**r.__dict__, "ok": r.ok} for r in results], indent=2))
    return 0 if all(r.ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
