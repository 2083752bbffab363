"""Benchmark of the researcher's monitor beside a live study: does watching cost the participants?

For each database (SQLite, PostgreSQL) it starts ``leaderid serve`` (one process) on a fresh data
folder, writes ``--completed`` completed participants (3 demos + 50 videos each) into the database,
then runs two phases of ``--phase-s`` seconds with ``--live`` participants taking the study at once
(``--think`` seconds per trial, as people take):

1. alone;
2. with a signed-in researcher who reloads the monitor every ``--monitor-every`` seconds and
   downloads ``export.zip`` every ``--zip-every`` seconds.

It measures the answer requests' latency in both (p50/p99, after the participants' arrival), the
monitor page's, the zip's download time and the growth of the server's memory (the server process,
and with its monitor worker process), then adds completed participants up to ``--large`` and times
the monitor page again. Targets (issue 44): answer p99 with the researcher at most 1.2 x without;
monitor page p95 <= 300 ms; the zip of ``--completed`` participants <= 10 s with peak memory growth
<= 200 MB; with ``--large`` completed participants the monitor page <= 1 s (p95).

    python benchmarks/bench_monitor.py                         # both databases, the full sizes
    python benchmarks/bench_monitor.py --short                 # a quick run (smaller, shorter)
    python benchmarks/bench_monitor.py --json benchmarks/results/monitor/results.json --docs
    python benchmarks/bench_monitor.py --render-docs           # docs/benchmarks.md from the JSON
    python benchmarks/bench_monitor.py --worker thread --backend sqlite --json \
        benchmarks/results/monitor/thread.json                 # the statistics on a server thread

``--docs`` (and ``--render-docs``) writes docs/benchmarks.md from the results file: the page is
generated, never edited by hand.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import re
import shlex
import sys
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_study import PG_ADMIN, SLUG, Participant, Stats, percentile, start_server  # noqa: E402
from monitor_fill import fill_completed  # noqa: E402
from monitor_report import RESULTS, render_docs, table  # noqa: E402

from app.storage.db import Database  # noqa: E402
from tests.app.scratch_db import scratch_database  # noqa: E402
from tests.app.study_env import write_bench_study  # noqa: E402

FORM = re.compile(r'name="form_token" value="([^"]+)"')
DEMOS, TRIALS = 3, 50


def tree_rss_mb(pid: int) -> tuple[float, float]:
    """(RSS of ``pid``, RSS of it and its descendants) in MB (Linux /proc)."""
    def rss(p: int) -> float:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
        except OSError:
            pass
        return 0.0
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent = int(Path(f"/proc/{entry.name}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(parent, []).append(int(entry.name))
    total, todo = 0.0, [pid]
    while todo:
        current = todo.pop()
        total += rss(current)
        todo += children.get(current, [])
    return rss(pid), total


class Researcher:
    def __init__(self, base: str) -> None:
        self.base = base
        self.client = httpx.AsyncClient(base_url=base, timeout=120)
        self.page_ms: list[float] = []
        self.zip_s: list[float] = []
        self.zip_bytes = 0
        self.errors: list[str] = []

    async def sign_in(self) -> None:
        form = FORM.search((await self.client.get("/researcher/sign-in")).text).group(1)
        done = await self.client.post("/researcher/sign-in", data={"form_token": form, "token": "bench"})
        if done.status_code not in (200, 303):
            raise RuntimeError(f"sign-in failed: {done.status_code}")

    async def view(self) -> httpx.Response:
        start = time.perf_counter()
        response = await self.client.get(f"/researcher/studies/{SLUG}")
        self.page_ms.append((time.perf_counter() - start) * 1000)
        if response.status_code != 200:
            self.errors.append(f"monitor {response.status_code}")
        return response

    async def download(self) -> None:
        start = time.perf_counter()
        response = await self.client.get(f"/researcher/studies/{SLUG}/export/export.zip")
        self.zip_s.append(time.perf_counter() - start)
        self.zip_bytes = len(response.content)
        if response.status_code != 200:
            self.errors.append(f"zip {response.status_code}")

    async def watch(self, seconds: float, every: float, zip_every: float) -> None:
        end = time.perf_counter() + seconds
        next_zip = time.perf_counter() + min(zip_every, seconds / 2)
        while time.perf_counter() < end:
            started = time.perf_counter()
            await self.view()
            if time.perf_counter() >= next_zip:
                await self.download()
                next_zip += zip_every
            await asyncio.sleep(max(0.0, every - (time.perf_counter() - started)))

    async def json(self) -> dict:
        return (await self.client.get(f"/researcher/api/studies/{SLUG}/monitor")).json()


async def participants_for(base: str, n: int, seconds: float, think: float, ramp: float,
                           seed: int, stats: Stats | None = None) -> Stats:
    """``n`` participants arriving over ``ramp`` s, each taking the study, stopped after ``seconds``."""
    stats = Stats() if stats is None else stats
    rng = random.Random(seed)

    async def one(i: int) -> None:
        await asyncio.sleep(ramp * i / max(n, 1))
        await Participant(base, stats, think, random.Random(rng.random())).run()

    tasks = [asyncio.create_task(one(i)) for i in range(n)]
    await asyncio.sleep(seconds)
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return stats


def answers_after(stats: Stats, warm_s: float) -> list[float]:
    return [ms for at, ms in zip(stats.answer_at, stats.answer_ms, strict=True) if at >= warm_s]


async def sample_memory(pid: int, into: list[tuple[float, float]], stop: asyncio.Event) -> None:
    while not stop.is_set():
        into.append(tree_rss_mb(pid))
        await asyncio.sleep(0.25)


async def run_phases(base: str, pid: int, args: argparse.Namespace) -> dict:
    """Alone, then watched: two cohorts of ``args.live`` participants one after the other (or,
    with ``--alternate``, one cohort and the researcher in alternate windows)."""
    if args.alternate:
        return await run_alternating(base, pid, args)
    warm = args.ramp + 2 * args.think
    alone = await participants_for(base, args.live, args.phase_s, args.think, args.ramp, args.seed)
    researcher = Researcher(base)
    await researcher.sign_in()
    await researcher.view()  # the first snapshot of the study (the page waits for it once)
    first_ms = researcher.page_ms.pop()
    memory: list[tuple[float, float]] = []
    before = tree_rss_mb(pid)
    stop = asyncio.Event()
    sampler = asyncio.create_task(sample_memory(pid, memory, stop))
    watched_task = asyncio.create_task(participants_for(
        base, args.live, args.phase_s, args.think, args.ramp, args.seed + 1))
    await asyncio.sleep(warm)
    await researcher.watch(args.phase_s - warm, args.monitor_every, args.zip_every)
    watched = await watched_task
    stop.set()
    await sampler
    return await _figures(researcher, answers_after(alone, warm), answers_after(watched, warm),
                          first_ms, memory, before, alone.errors + watched.errors)


async def run_alternating(base: str, pid: int, args: argparse.Namespace) -> dict:
    """One cohort for ``2 * phase_s`` after its warm-up; the researcher watches in every other
    window of ``args.alternate`` s (alone first). A drift of the machine's speed then falls on both
    sides alike. Answers in the first ``settle`` s of an alone window are left out (a snapshot the
    last view started may still be being built)."""
    warm = args.ramp + 2 * args.think
    researcher = Researcher(base)
    await researcher.sign_in()
    stats = Stats()
    cohort = asyncio.create_task(participants_for(base, args.live, warm + 2 * args.phase_s, args.think,
                                                  args.ramp, args.seed, stats))
    await researcher.view()  # the first snapshot, built during the warm-up
    first_ms = researcher.page_ms.pop()
    await asyncio.sleep(max(0.0, warm - (time.perf_counter() - stats.start)))
    memory: list[tuple[float, float]] = []
    before = tree_rss_mb(pid)
    stop = asyncio.Event()
    sampler = asyncio.create_task(sample_memory(pid, memory, stop))
    windows = []
    for i in range(max(2, round(2 * args.phase_s / args.alternate))):
        start = time.perf_counter() - stats.start
        if i % 2 and not args.placebo:
            await researcher.watch(args.alternate, args.monitor_every, args.zip_every)
        else:
            await asyncio.sleep(args.alternate)
        windows.append((start, time.perf_counter() - stats.start, i % 2 == 1))
    await cohort
    stop.set()
    await sampler

    def inside(watched: bool) -> list[float]:
        return [ms for at, ms in zip(stats.answer_at, stats.answer_ms, strict=True)
                if any(w == watched and a + (0 if w else args.settle) <= at < b for a, b, w in windows)]
    result = await _figures(researcher, inside(False), inside(True), first_ms, memory, before, stats.errors)
    return {"alternate_s": args.alternate, "settle_s": args.settle, "windows": len(windows),
            "placebo": args.placebo, **result}


async def _figures(researcher: Researcher, a: list[float], b: list[float], first_ms: float,
                   memory: list[tuple[float, float]], before: tuple[float, float], errors: list[str]) -> dict:
    built = (await researcher.json())["built_in_s"]
    p99_a, p99_b = percentile(a, 99), percentile(b, 99)
    result = {
        "answers_alone": len(a), "answers_watched": len(b),
        "answer_p50_alone_ms": round(percentile(a, 50), 1),
        "answer_p99_alone_ms": round(p99_a, 1),
        "answer_p50_watched_ms": round(percentile(b, 50), 1),
        "answer_p99_watched_ms": round(p99_b, 1),
        "p99_ratio": round(p99_b / p99_a, 2) if p99_a else None,
        "monitor_first_view_ms": round(first_ms, 1), "monitor_views": len(researcher.page_ms),
        "monitor_p50_ms": round(percentile(researcher.page_ms, 50), 1),
        "monitor_p95_ms": round(percentile(researcher.page_ms, 95), 1),
        "zip_downloads": len(researcher.zip_s),
        "zip_max_s": round(max(researcher.zip_s, default=float("nan")), 2),
        "zip_mb": round(researcher.zip_bytes / 1e6, 2),
        "snapshot_build_s": built,
        "server_rss_growth_mb": round(max((m[0] for m in memory), default=0) - before[0], 1),
        "server_and_worker_rss_growth_mb": round(max((m[1] for m in memory), default=0) - before[1], 1),
        "errors": len(errors) + len(researcher.errors),
        "error_examples": (errors + researcher.errors)[:5],
    }
    await researcher.client.aclose()
    return result


async def large_views(base: str, url: str, args: argparse.Namespace) -> dict:
    db = Database(url)
    try:
        await asyncio.to_thread(fill_completed, db, SLUG, args.large - args.completed, args.seed + 7)
    finally:
        db.dispose()
    researcher = Researcher(base)
    await researcher.sign_in()
    started = time.perf_counter()
    while (await researcher.json())["participants"] < args.large:
        await researcher.view()  # views meanwhile are served from the older snapshot
        await asyncio.sleep(args.monitor_every)
    waited = time.perf_counter() - started
    researcher.page_ms.clear()
    for _ in range(args.large_views):
        start = time.perf_counter()
        await researcher.view()
        await asyncio.sleep(max(0.0, args.monitor_every - (time.perf_counter() - start)))
    built = (await researcher.json())["built_in_s"]
    await researcher.client.aclose()
    return {"large_completed": args.large, "large_monitor_views": len(researcher.page_ms),
            "large_monitor_p50_ms": round(percentile(researcher.page_ms, 50), 1),
            "large_monitor_p95_ms": round(percentile(researcher.page_ms, 95), 1),
            "large_snapshot_build_s": built, "large_first_snapshot_after_s": round(waited, 1)}


def run_backend(backend: str, args: argparse.Namespace) -> dict:
    folder = Path(tempfile.mkdtemp(prefix=f"leaderid-monitor-{backend}-"))
    study = write_bench_study(folder, SLUG, "Monitor benchmark", DEMOS, TRIALS,
                              args.large + 4 * args.live)
    database = scratch_database(PG_ADMIN, "leaderid_monitor") if backend == "postgres" else nullcontext()
    with database as database_url:
        server = start_server(folder, study, database_url)
        url = database_url or f"sqlite:///{folder / 'data' / 'leaderid.sqlite3'}"
        try:
            db = Database(url)
            t0 = time.perf_counter()
            stored = fill_completed(db, SLUG, args.completed, args.seed)
            db.dispose()
            print(f"[{backend}] {args.completed} completed participants, {stored} answers written "
                  f"in {time.perf_counter() - t0:.0f} s", flush=True)
            result = {"backend": backend, "completed": args.completed, "live": args.live,
                      "think_s": args.think, "phase_s": args.phase_s,
                      "monitor_every_s": args.monitor_every, "zip_every_s": args.zip_every,
                      **asyncio.run(run_phases(server.base, server.proc.pid, args))}
            if args.large > args.completed:
                result.update(asyncio.run(large_views(server.base, url, args)))
        finally:
            server.stop()
    result["load_average"] = round(os.getloadavg()[0], 2)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=["sqlite", "postgres", "both"], default="both")
    parser.add_argument("--completed", type=int, default=1000)
    parser.add_argument("--live", type=int, default=200)
    parser.add_argument("--think", type=float, default=8.0, help="seconds per trial (people: ~8)")
    parser.add_argument("--phase-s", type=float, default=150.0, help="seconds of each phase")
    parser.add_argument("--ramp", type=float, default=16.0, help="seconds over which they arrive")
    parser.add_argument("--alternate", type=float, default=0.0, help="one cohort, and the researcher "
                        "watching in every other window of this many seconds (0: two phases, alone "
                        "then watched, each with its own cohort)")
    parser.add_argument("--settle", type=float, default=10.0, help="with --alternate: seconds left "
                        "out at the start of each alone window")
    parser.add_argument("--monitor-every", type=float, default=3.0)
    parser.add_argument("--zip-every", type=float, default=60.0)
    parser.add_argument("--large", type=int, default=5000, help="completed participants of the "
                        "last measurement (0: skip it)")
    parser.add_argument("--large-views", type=int, default=15)
    parser.add_argument("--short", action="store_true", help="a quick run: 200 completed, 50 live, "
                        "60-s phases, 1,000 for the last measurement")
    parser.add_argument("--nice", type=int, default=0, help="niceness of the benchmark and its "
                        "server (negative needs root)")
    parser.add_argument("--load", default="", help="what else the machine runs (goes in the results)")
    parser.add_argument("--worker", choices=["process", "thread"], default="process",
                        help="where the server builds the monitor's snapshots (thread: on a thread "
                        "of the server process, to measure what the GIL costs the participants)")
    parser.add_argument("--no-give-way", action="store_true",
                        help="the server's worker does not give way to the participants "
                        "(LEADERID_MONITOR_GIVE_WAY=false), to measure what that costs them")
    parser.add_argument("--placebo", action="store_true",
                        help="with --alternate: nobody watches in the researcher's windows either, "
                        "so the ratio shows what the machine's own noise gives (an A/A test)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help=f"write the results here (e.g. {RESULTS})")
    parser.add_argument("--docs", action="store_true", help="then write docs/benchmarks.md")
    parser.add_argument("--render-docs", action="store_true",
                        help=f"only write docs/benchmarks.md from {RESULTS}")
    args = parser.parse_args(argv)
    if args.render_docs:
        print(f"wrote {render_docs(json.loads((ROOT / RESULTS).read_text()))}")
        return 0
    os.environ["LEADERID_MONITOR_WORKER"] = args.worker  # the server started below reads it
    os.environ["LEADERID_MONITOR_GIVE_WAY"] = "false" if args.no_give_way else "true"
    if args.short:
        args.completed, args.live, args.phase_s, args.large, args.ramp = 200, 50, 60.0, 1000, 8.0
    if args.nice:
        os.nice(args.nice)
    backends = ["sqlite", "postgres"] if args.backend == "both" else [args.backend]
    results = [run_backend(b, args) for b in backends]
    run = {"command": shlex.join(["python", "benchmarks/bench_monitor.py", *(argv or sys.argv[1:])]),
           "cpus": os.cpu_count(), "nice": args.nice, "load": args.load, "worker": args.worker,
           "give_way": not args.no_give_way,
           "finished": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "results": results}
    print(table(run))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(run, indent=1) + "\n")
        if args.docs:
            main_run = (run if args.worker == "process" and not (args.no_give_way or args.placebo)
                        else json.loads((ROOT / RESULTS).read_text()))
            print(f"wrote {render_docs(main_run)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
