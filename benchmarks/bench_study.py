"""Load benchmark of the study site: many simulated participants through whole sessions over HTTP.

Starts ``leaderid serve`` (one uvicorn process) on a throw-away data folder and database, runs N
concurrent participants (httpx, asyncio) from MTurk-style entry through consent, the instructions
check, every demo and scored trial (trial fetch, a video range request, the space press, the answer),
the questionnaire and the completion page, then compares what the server acknowledged with what the
database holds. Prints answers/s, answer-request latency (p50/p95/p99/max), errors, answers stored
vs acknowledged, on SQLite and on PostgreSQL.

    python benchmarks/bench_study.py                       # 200 participants, both databases
    python benchmarks/bench_study.py --backend sqlite --participants 300 --trials 20

Participants think between steps (``--think`` seconds per trial on average, spread over watching
and choosing), which is faster than people (about 8 s per trial) so that the run stays short.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import os
import random
import re
import secrets
import statistics
import sys
import tempfile
import time
import uuid
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.app.live_server import ServeProcess  # noqa: E402
from tests.app.scratch_db import scratch_database  # noqa: E402
from tests.app.study_env import write_bench_study  # noqa: E402

PG_ADMIN = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
SLUG = "bench"


@dataclass
class Stats:
    start: float = field(default_factory=time.perf_counter)
    answer_at: list[float] = field(default_factory=list)
    answer_ms: list[float] = field(default_factory=list)
    answer_server_ms: list[float] = field(default_factory=list)
    request_ms: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    acknowledged: set[str] = field(default_factory=set)
    completed: int = 0
    first_answer: float | None = None
    last_answer: float | None = None


class Participant:
    def __init__(self, base: str, stats: Stats, think: float, rng: random.Random) -> None:
        self.base = f"{base}/study/{SLUG}"
        self.stats = stats
        self.think = think
        self.rng = rng
        self.client = httpx.AsyncClient(timeout=30, limits=httpx.Limits(max_connections=2))
        self.csrf = ""

    async def request(self, method: str, url: str, **kw) -> httpx.Response | None:  # noqa: ANN003
        start = time.perf_counter()
        try:
            response = await self.client.request(method, url, **kw)
        except httpx.HTTPError as exc:
            self.stats.errors.append(f"{method} {url}: {type(exc).__name__}")
            return None
        self.stats.request_ms.append((time.perf_counter() - start) * 1000)
        if response.status_code >= 400:
            self.stats.errors.append(f"{method} {url}: {response.status_code} {response.text[:120]}")
        return response

    async def page(self, path: str) -> str:
        response = await self.request("GET", self.base + path, follow_redirects=True)
        found = CSRF.search(response.text) if response is not None else None
        if found:
            self.csrf = found.group(1)
        return response.text if response is not None else ""

    async def form(self, path: str, data: dict[str, str]) -> None:
        await self.request("POST", self.base + path, data={"csrf_token": self.csrf, **data},
                           follow_redirects=True)

    async def pause(self, mean: float) -> None:
        await asyncio.sleep(self.rng.uniform(0.5, 1.5) * mean)

    async def answer(self, token: str, body: dict) -> None:
        for _ in range(5):  # retry with the same idempotency key, as the page does
            start = time.perf_counter()
            try:
                response = await self.client.post(f"{self.base}/api/trials/{token}/answer",
                                                   json=body, headers={"X-CSRF-Token": self.csrf})
            except httpx.HTTPError as exc:
                self.stats.errors.append(f"answer: {type(exc).__name__}")
                continue
            elapsed = (time.perf_counter() - start) * 1000
            self.stats.answer_ms.append(elapsed)
            self.stats.answer_at.append(start - self.stats.start)
            self.stats.request_ms.append(elapsed)
            now = time.perf_counter()
            self.stats.first_answer = self.stats.first_answer or now
            self.stats.last_answer = now
            timing = response.headers.get("server-timing", "")
            if "dur=" in timing:
                self.stats.answer_server_ms.append(float(timing.split("dur=", 1)[1]))
            if response.status_code == 200:
                self.stats.acknowledged.add(token)
                return
            self.stats.errors.append(f"answer: {response.status_code} {response.text[:120]}")
            if response.status_code < 500:
                return

    async def run(self) -> None:
        async with self.client:
            query = (f"?assignmentId=A{secrets.token_hex(6).upper()}&hitId=BENCH&workerId="
                     f"W{secrets.token_hex(6).upper()}&turkSubmitTo=https://workersandbox.mturk.com")
            await self.page(query)
            await self.form("/consent", {"consent_version": "v1", "decision": "agree"})
            await self.page("/instructions")
            await self.form("/instructions", {"q_stop": "0"})
            await self.page("/task")
            while True:
                response = await self.request("GET", self.base + "/api/trial")
                if response is None or response.status_code != 200:
                    return
                trial = response.json()["trial"]
                if trial is None:
                    break
                await self.request("GET", self.base.rsplit("/study", 1)[0] + trial["video"]["webm"],
                                   headers={"Range": "bytes=0-"})
                await self.pause(self.think * 0.5)
                video_time = round(self.rng.uniform(0.1, 1.9), 3)
                await self.request("POST", f"{self.base}/api/trials/{trial['token']}/stop",
                                   json={"video_time": video_time, "client_ms": 1000.0},
                                   headers={"X-CSRF-Token": self.csrf})
                await self.pause(self.think * 0.4)
                await self.answer(trial["token"], {
                    "idempotency_key": uuid.uuid4().hex, "choice": self.rng.choice(trial["labels"]),
                    "confidence": self.rng.randint(0, 100), "video_time": video_time,
                    "space_ms": 1000.0, "click_ms": 1500.0, "submit_ms": 2000.0})
                await self.pause(self.think * 0.1)
            await self.page("/questionnaire")
            await self.form("/questionnaire", {"a_differences": "benchmark"})
            done = await self.page("/done")
            if 'id="completion-code"' in done:
                self.stats.completed += 1


def start_server(folder: Path, study: Path, database_url: str | None,
                 workers: int = 1) -> ServeProcess:
    """``leaderid serve`` of the study on a free port, once it answers."""
    env = {**os.environ, "LEADERID_DATA_DIR": str(folder / "data"), "LEADERID_ENV": "development",
           "LEADERID_SECRET_KEY": "bench", "LEADERID_RESEARCHER_TOKEN": "bench",
           "LEADERID_ENTRY_RATE_LIMIT": "0"}  # every simulated participant comes from 127.0.0.1
    env.pop("DATABASE_URL", None)
    if database_url:
        env["DATABASE_URL"] = database_url
    server = ServeProcess(folder, ["--study", str(study), "--workers", str(workers)], env)
    server.start()
    return server


def _stat(pid: int) -> list[str]:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process and its live descendants (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                children.setdefault(int(_stat(int(entry.name))[1]), []).append(int(entry.name))
            except (OSError, IndexError):
                continue
    total, todo = 0.0, [pid]
    while todo:
        current = todo.pop()
        try:
            fields = _stat(current)
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        todo += children.get(current, [])
    return total


def stored_answers(url: str) -> tuple[int, int, int]:
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    with engine.connect() as conn:
        answers = conn.execute(text("SELECT count(*) FROM answers")).scalar_one()
        distinct = conn.execute(text("SELECT count(DISTINCT trial_id) FROM answers")).scalar_one()
        completed = conn.execute(text("SELECT count(*) FROM participants WHERE status = 'completed'")).scalar_one()
    engine.dispose()
    return answers, distinct, completed


def percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q / 100 * (len(ordered) - 1))))]


async def drive(base: str, n: int, think: float, seed: int, ramp: float) -> tuple[Stats, float]:
    # The client's own garbage collection would pause every request in flight at once and show as
    # server latency; collect rarely.
    gc.collect()
    gc.freeze()
    gc.set_threshold(200_000, 50, 100)
    stats = Stats()
    rng = random.Random(seed)

    async def one(i: int) -> None:
        await asyncio.sleep(ramp * i / max(n, 1))
        await Participant(base, stats, think, random.Random(rng.random())).run()

    await asyncio.gather(*(one(i) for i in range(n)))
    return stats, time.perf_counter() - stats.start


def run_backend(backend: str, args: argparse.Namespace) -> dict:
    folder = Path(tempfile.mkdtemp(prefix=f"leaderid-bench-{backend}-"))
    study = write_bench_study(folder, SLUG, "Benchmark study", args.demos, args.trials,
                              args.participants)
    workers = args.workers if backend == "postgres" else 1
    database = scratch_database(PG_ADMIN, "leaderid_bench") if backend == "postgres" else nullcontext()
    with database as database_url:
        server = start_server(folder, study, database_url, workers)
        try:
            pid = server.proc.pid
            cpu_before, client_before = cpu_seconds(pid), time.process_time()
            stats, wall = asyncio.run(drive(server.base, args.participants, args.think,
                                            args.seed, args.ramp))
            server_cpu = cpu_seconds(pid) - cpu_before
            client_cpu = time.process_time() - client_before
        finally:
            server.stop()
        url = database_url or f"sqlite:///{folder / 'data' / 'leaderid.sqlite3'}"
        stored, distinct, completed = stored_answers(url)
    if args.plot:
        plot(stats, backend, args.plot.with_name(f"{args.plot.stem}_{backend}{args.plot.suffix}"))
    span = (stats.last_answer or 0) - (stats.first_answer or 0)
    expected = args.participants * (args.demos + args.trials)
    return {
        "backend": backend, "workers": workers, "think_s": args.think, "nice": args.nice,
        "participants": args.participants, "completed": completed,
        "expected_answers": expected, "acknowledged": len(stats.acknowledged), "stored": stored,
        "stored_distinct_trials": distinct, "answer_requests": len(stats.answer_ms),
        "answers_per_s": round(len(stats.acknowledged) / span, 1) if span > 0 else None,
        "requests": len(stats.request_ms),
        "requests_per_s": round(len(stats.request_ms) / wall, 1),
        "answer_p50_ms": round(percentile(stats.answer_ms, 50), 1),
        "answer_p95_ms": round(percentile(stats.answer_ms, 95), 1),
        "answer_p99_ms": round(percentile(stats.answer_ms, 99), 1),
        "answer_max_ms": round(max(stats.answer_ms, default=float("nan")), 1),
        "answer_server_p50_ms": round(percentile(stats.answer_server_ms, 50), 1),
        "answer_server_p99_ms": round(percentile(stats.answer_server_ms, 99), 1),
        "mean_answer_ms": round(statistics.fmean(stats.answer_ms), 1) if stats.answer_ms else None,
        "all_requests_p99_ms": round(percentile(stats.request_ms, 99), 1),
        "server_cpu_ms_per_request": round(server_cpu * 1000 / max(len(stats.request_ms), 1), 2),
        "server_cpu_s": round(server_cpu, 1), "client_cpu_s": round(client_cpu, 1),
        "load_average": round(os.getloadavg()[0], 2),
        "errors": len(stats.errors), "error_examples": stats.errors[:5],
        "wall_s": round(wall, 1),
    }


def plot(stats: Stats, backend: str, path: Path) -> None:
    """Answer latency over the run (each answer a dot) and its distribution, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    left.scatter(stats.answer_at, stats.answer_ms, s=2, alpha=0.4)
    left.set(xlabel="time since start (s)", ylabel="answer latency (ms)", yscale="log",
             title=f"{backend}: answer requests")
    right.hist(stats.answer_ms, bins=60)
    right.set(xlabel="answer latency (ms)", ylabel="answers", yscale="log",
              title=f"p50 {percentile(stats.answer_ms, 50):.0f} ms, p99 {percentile(stats.answer_ms, 99):.0f} ms")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"[{backend}] plot: {path}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=["sqlite", "postgres", "both"], default="both")
    parser.add_argument("--participants", type=int, default=200)
    parser.add_argument("--demos", type=int, default=3)
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--think", type=float, default=1.0,
                        help="mean seconds per trial spent watching and choosing (people: ~8)")
    parser.add_argument("--ramp", type=float, default=5.0,
                        help="seconds over which the participants arrive")
    parser.add_argument("--workers", type=int, default=1,
                        help="server processes for PostgreSQL (SQLite always runs one)")
    parser.add_argument("--nice", type=int, default=0,
                        help="niceness of the benchmark and its server (negative needs root): on a "
                             "shared machine it keeps other jobs' CPU bursts out of the figures")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="also write the results to this file")
    parser.add_argument("--plot", type=Path, help="PNG of answer latency (one file per database: "
                        "NAME_sqlite.png, NAME_postgres.png)")
    args = parser.parse_args(argv)
    if args.nice:
        os.nice(args.nice)  # the server, started below, inherits it
    backends = ["sqlite", "postgres"] if args.backend == "both" else [args.backend]
    results = []
    for backend in backends:
        print(f"[{backend}] {args.participants} participants × {args.demos}+{args.trials} trials, "
              f"think {args.think} s per trial …",
              flush=True)
        result = run_backend(backend, args)
        results.append(result)
        ok = (result["errors"] == 0 and result["stored"] == result["acknowledged"]
              == result["expected_answers"])
        print(f"[{backend}] answers/s {result['answers_per_s']}  answer latency p50 "
              f"{result['answer_p50_ms']} ms, p95 {result['answer_p95_ms']} ms, p99 "
              f"{result['answer_p99_ms']} ms, max {result['answer_max_ms']} ms (inside the server: "
              f"p50 {result['answer_server_p50_ms']} ms, p99 {result['answer_server_p99_ms']} ms)  errors "
              f"{result['errors']}  stored {result['stored']} / acknowledged "
              f"{result['acknowledged']} / expected {result['expected_answers']}  completed "
              f"{result['completed']}/{result['participants']}  requests/s "
              f"{result['requests_per_s']}  wall {result['wall_s']} s  server CPU "
              f"{result['server_cpu_ms_per_request']} ms/request (client {result['client_cpu_s']} s, "
              f"server {result['server_cpu_s']} s, load avg {result['load_average']}, nice "
              f"{args.nice})  "
              f"{'OK' if ok else 'PROBLEM'}", flush=True)
        if result["error_examples"]:
            print("  errors, first few:", *result["error_examples"], sep="\n    ")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
