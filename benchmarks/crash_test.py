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
import os
import random
import re
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.app.fakeset import free_port, write_study_file  # noqa: E402

__all__ = ["CrashResult", "run_crash"]

PG_ADMIN = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
CODE = re.compile(r'id="completion-code">([^<]+)<')
SLUG = "crash"
RETRY_DEADLINE_S = 120.0   # a participant gives up on a request after this long (the page never does)
STARTUP_TIMEOUT_S = 120.0


@dataclass
class CrashResult:
    backend: str
    participants: int
    expected_answers: int
    kills: int = 0
    acknowledged: int = 0
    acknowledged_before_kills: list[int] = field(default_factory=list)
    missing_after_kill: int = 0
    stored: int = 0
    stored_distinct_trials: int = 0
    replayed: int = 0              # answer retries the server recognised (stored before the kill)
    in_flight_at_kills: int = 0    # answer requests sent but not yet acknowledged at a kill
    completed: int = 0
    codes_matching: int = 0
    outage_errors: int = 0         # connection errors and 502/503 seen by participants (retried)
    requests: int = 0
    stages_at_kills: list[dict[str, int]] = field(default_factory=list)
    downtime_s: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def line(self) -> str:
        return (f"[{self.backend}] participants {self.participants}, completed {self.completed}, "
                f"codes matching the database {self.codes_matching}; kills survived {self.kills} "
                f"(down {', '.join(f'{d:.1f}' for d in self.downtime_s)} s); answers acknowledged "
                f"{self.acknowledged} / stored {self.stored} (distinct trials "
                f"{self.stored_distinct_trials}) / expected {self.expected_answers}; acknowledged "
                f"before each kill {self.acknowledged_before_kills}, missing after a kill "
                f"{self.missing_after_kill}; in flight at the kills {self.in_flight_at_kills}, "
                f"recognised retries {self.replayed}; outage errors retried {self.outage_errors}; "
                f"requests {self.requests}; wall {self.wall_s:.1f} s; "
                f"{'OK' if self.ok else 'PROBLEMS: ' + str(len(self.problems))}")


class GaveUp(RuntimeError):
    pass


@dataclass
class Ack:
    key: str
    choice: int
    confidence: int
    position: int


class Harness:
    """Shared state of one run: the acknowledgements, the stages, the outage counters."""

    def __init__(self, result: CrashResult) -> None:
        self.result = result
        self.acked: dict[str, Ack] = {}          # trial token -> what the participant sent
        self.in_flight: set[str] = set()         # trial tokens with an answer request outstanding
        self.stage: dict[int, str] = {}
        self.codes: dict[str, str] = {}          # worker id -> code shown on the done page

    def problem(self, text: str) -> None:
        if len(self.result.problems) < 200:
            self.result.problems.append(text)


class SimParticipant:
    def __init__(self, number: int, base: str, harness: Harness, think: float,
                 rng: random.Random) -> None:
        self.number = number
        self.root = base
        self.base = f"{base}/study/{SLUG}"
        self.h = harness
        self.think = think
        self.rng = rng
        self.worker = f"W{number:05d}{secrets.token_hex(4).upper()}"
        self.assignment = "A" + secrets.token_hex(8).upper()
        self.client = httpx.AsyncClient(timeout=20, limits=httpx.Limits(max_connections=2))
        self.csrf = ""
        self.answered = 0

    async def call(self, method: str, url: str, **kw) -> httpx.Response:  # noqa: ANN003
        """One request, retried like the page does until the server gives a non-5xx answer."""
        delay = 0.1
        deadline = time.monotonic() + RETRY_DEADLINE_S
        while True:
            self.h.result.requests += 1
            try:
                response = await self.client.request(method, url, **kw)
            except httpx.TransportError:
                self.h.result.outage_errors += 1
            else:
                if response.status_code < 500:
                    return response
                if response.status_code in (502, 503):
                    self.h.result.outage_errors += 1
                else:
                    self.h.problem(f"{method} {url}: {response.status_code} {response.text[:200]}")
            if time.monotonic() > deadline:
                raise GaveUp(f"participant {self.number}: {method} {url} failed for "
                             f"{RETRY_DEADLINE_S:.0f} s")
            await asyncio.sleep(delay * self.rng.uniform(0.7, 1.3))
            delay = min(delay * 2, 1.0)

    async def page(self, url: str) -> tuple[str, str]:
        """GET (following redirects); returns the final path and the text, remembers the CSRF."""
        response = await self.call("GET", url, follow_redirects=True)
        found = CSRF.search(response.text)
        if found:
            self.csrf = found.group(1)
        if response.status_code != 200:
            self.h.problem(f"participant {self.number}: GET {url} -> {response.status_code} "
                           f"{response.text[:200]}")
        return response.url.path, response.text

    async def form(self, path: str, data: dict[str, str]) -> None:
        response = await self.call("POST", self.base + path,
                                   data={"csrf_token": self.csrf, **data})
        if response.status_code not in (200, 303):
            self.h.problem(f"participant {self.number}: POST {path} -> {response.status_code} "
                           f"{response.text[:200]}")

    async def pause(self, mean: float) -> None:
        await asyncio.sleep(self.rng.uniform(0.5, 1.5) * mean)

    async def trials(self) -> None:
        while True:
            response = await self.call("GET", self.base + "/api/trial")
            if response.status_code != 200:
                self.h.problem(f"participant {self.number}: /api/trial -> {response.status_code}")
                return
            state = response.json()
            trial = state["trial"]
            if trial is None:
                if self.answered != state["total"]:
                    self.h.problem(f"participant {self.number}: no trial left after "
                                   f"{self.answered} of {state['total']} answers")
                return
            token = trial["token"]
            if trial["position"] != self.answered or token in self.h.acked:
                self.h.problem(f"participant {self.number}: issued position {trial['position']} "
                               f"after {self.answered} acknowledged answers")
            if state["answered"] != self.answered:
                self.h.problem(f"participant {self.number}: server counts {state['answered']} "
                               f"answers, {self.answered} were acknowledged")
            video = await self.call("GET", self.root + trial["video"]["webm"],
                                    headers={"Range": "bytes=0-1023"})
            if video.status_code != 206:
                self.h.problem(f"participant {self.number}: question video -> {video.status_code}")
            await self.pause(self.think * 0.5)
            if not trial["stopped"]:
                video_time = round(self.rng.uniform(0.1, 1.9), 3)
                stop = await self.call("POST", f"{self.base}/api/trials/{token}/stop",
                                       json={"video_time": video_time, "client_ms": 1000.0},
                                       headers={"X-CSRF-Token": self.csrf})
                if stop.status_code != 200:
                    self.h.problem(f"participant {self.number}: stop -> {stop.status_code} "
                                   f"{stop.text[:200]}")
            else:
                video_time = trial["stop_video_time"]
            await self.pause(self.think * 0.4)
            ack = Ack(key=uuid.uuid4().hex, choice=self.rng.choice(trial["labels"]),
                      confidence=self.rng.randint(0, 100), position=trial["position"])
            body = {"idempotency_key": ack.key, "choice": ack.choice, "confidence": ack.confidence,
                    "video_time": video_time, "space_ms": 1000.0, "click_ms": 1500.0,
                    "submit_ms": 2000.0}
            self.h.in_flight.add(token)
            try:
                answer = await self.call("POST", f"{self.base}/api/trials/{token}/answer",
                                         json=body, headers={"X-CSRF-Token": self.csrf})
            finally:
                self.h.in_flight.discard(token)
            if answer.status_code != 200:
                self.h.problem(f"participant {self.number}: answer -> {answer.status_code} "
                               f"{answer.text[:200]}")
                return
            data = answer.json()
            if data["choice"] != ack.choice or data["confidence"] != ack.confidence:
                self.h.problem(f"participant {self.number}: the server acknowledged another answer")
            self.h.acked[token] = ack
            self.h.result.acknowledged += 1
            self.h.result.replayed += int(data["replayed"])
            self.answered += 1
            await self.pause(self.think * 0.1)

    async def run(self) -> None:
        """Entry, then whatever step the server says the participant is at, until the end."""
        self.h.stage[self.number] = "entry"
        query = (f"?assignmentId={self.assignment}&hitId=CRASH&workerId={self.worker}"
                 f"&turkSubmitTo=https://workersandbox.mturk.com")
        async with self.client:
            path, text = await self.page(self.base + query)
            for _ in range(50):
                step = path.rsplit("/", 1)[-1]
                self.h.stage[self.number] = step
                if step == "consent":
                    await self.form("/consent", {"consent_version": "1", "decision": "agree"})
                elif step == "instructions":
                    await self.form("/instructions", {"q_stop": "0"})
                elif step == "task":
                    await self.trials()
                elif step == "questionnaire":
                    await self.pause(self.think)
                    await self.form("/questionnaire", {"a_differences": f"crash test {self.number}"})
                elif step == "done":
                    found = CODE.search(text)
                    if found is None:
                        self.h.problem(f"participant {self.number}: no completion code shown")
                    else:
                        self.h.codes[self.worker] = found.group(1).strip()
                    return
                else:
                    self.h.problem(f"participant {self.number}: unexpected page {path}")
                    return
                path, text = await self.page(self.base + "/next")
            self.h.problem(f"participant {self.number}: did not reach the end")


def write_study(folder: Path, demos: int, trials: int, participants: int) -> Path:
    return write_study_file(folder, SLUG, "Crash test study", demos, trials, participants)


class Server:
    """``python -m app.cli serve`` in a subprocess; output goes to a file in the run's folder."""

    def __init__(self, folder: Path, study: Path, database_url: str | None, port: int) -> None:
        self.folder, self.study, self.port = folder, study, port
        self.env = {k: v for k, v in os.environ.items()
                    if not k.startswith("LEADERID_") and k != "DATABASE_URL"}
        self.env.update(LEADERID_DATA_DIR=str(folder / "data"), LEADERID_ENV="development",
                        LEADERID_SECRET_KEY="crash-test-secret",
                        LEADERID_RESEARCHER_TOKEN="crash-test-researcher",
                        LEADERID_ENTRY_RATE_LIMIT="0", PYTHONPATH=str(ROOT))
        if database_url:
            self.env["DATABASE_URL"] = database_url
        self.proc: subprocess.Popen | None = None
        self.starts = 0

    def start(self) -> None:
        self.starts += 1
        log = (self.folder / f"server-{self.starts}.out").open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port), "--study",
             str(self.study)], cwd=self.folder, env=self.env, stdout=log,
            stderr=subprocess.STDOUT, text=True)
        log.close()
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the server exited during start-up:\n{self.output()}")
            try:
                httpx.get(f"http://127.0.0.1:{self.port}/static/style.css", timeout=2)
                return
            except httpx.TransportError:
                time.sleep(0.05)
        raise RuntimeError(f"the server did not answer within {STARTUP_TIMEOUT_S:.0f} s")

    def output(self) -> str:
        return "".join(p.read_text() for p in sorted(self.folder.glob("server-*.out")))

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=30)

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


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


async def _drive(server: Server, url: str, harness: Harness, participants: int, kills: int,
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
    from sqlalchemy import create_engine, text

    own_folder = folder is None
    folder = Path(tempfile.mkdtemp(prefix=f"leaderid-crash-{backend}-")) if folder is None else folder
    folder.mkdir(parents=True, exist_ok=True)
    study = write_study(folder, demos, trials, participants)
    result = CrashResult(backend=backend, participants=participants,
                         expected_answers=participants * (demos + trials))
    harness = Harness(result)
    admin = name = None
    if backend == "postgres":
        name = f"leaderid_crash_{uuid.uuid4().hex[:10]}"
        admin = create_engine(PG_ADMIN, isolation_level="AUTOCOMMIT")
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
        url = f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    else:
        url = f"sqlite:///{folder / 'data' / 'leaderid.sqlite3'}"
    server = Server(folder, study, url if backend == "postgres" else None, free_port())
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
        if admin is not None:
            with admin.connect() as conn:
                conn.execute(text("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                                  f"WHERE datname = '{name}'"))
                conn.execute(text(f'DROP DATABASE IF EXISTS "{name}"'))
            admin.dispose()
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
    args = parser.parse_args(argv)
    backends = ["sqlite", "postgres"] if args.backend == "both" else [args.backend]
    results = []
    for backend in backends:
        print(f"[{backend}] {args.participants} participants × {args.demos}+{args.trials} trials, "
              f"{args.kills} SIGKILLs …", flush=True)
        result = run_crash(backend, participants=args.participants, demos=args.demos,
                           trials=args.trials, kills=args.kills, think=args.think, ramp=args.ramp,
                           seed=args.seed)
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
