"""Where the monitor's cost to the participants comes from: answers split by what they overlapped.

One cohort of participants takes a study (beside ``--completed`` completed ones) while a signed-in
researcher reloads the monitor every 3 s and downloads ``export.zip`` every minute; the monitor's
JSON is polled to learn when each snapshot was built (its time and build duration). Every answer
after the warm-up is then put on one side of two splits: whether its request overlapped a monitor
view or download (in the server process), and whether it fell inside a snapshot build (in the
worker process). Prints the latency figures of each side.

    python benchmarks/monitor_overlap.py [--backend sqlite|postgres] [--duty 0.25] [--seconds 95]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from contextlib import nullcontext
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_monitor import DEMOS, TRIALS, Researcher, participants_for  # noqa: E402
from bench_study import PG_ADMIN, SLUG, Stats, percentile, start_server  # noqa: E402
from monitor_fill import fill_completed  # noqa: E402

from app.storage.db import Database  # noqa: E402
from tests.app.scratch_db import scratch_database  # noqa: E402
from tests.app.study_env import write_bench_study  # noqa: E402


class TimedResearcher(Researcher):
    """A researcher who remembers when each of its requests ran (perf_counter)."""

    def __init__(self, base: str) -> None:
        super().__init__(base)
        self.busy: list[tuple[float, float]] = []

    async def view(self):  # noqa: ANN201
        start = time.perf_counter()
        try:
            return await super().view()
        finally:
            self.busy.append((start, time.perf_counter()))

    async def download(self) -> None:
        start = time.perf_counter()
        try:
            await super().download()
        finally:
            self.busy.append((start, time.perf_counter()))


def line(name: str, values: list[float]) -> str:
    if not values:
        return f"  {name:<34} no answers"
    return (f"  {name:<34} {len(values):>5} answers  p50 {percentile(values, 50):6.1f} ms  "
            f"p99 {percentile(values, 99):6.1f} ms  max {max(values):6.1f} ms")


async def measure(base: str, args: argparse.Namespace) -> list[str]:
    stats = Stats()
    wall0 = time.time() - (time.perf_counter() - stats.start)
    warm = args.ramp + 2 * args.think
    researcher = TimedResearcher(base)
    await researcher.sign_in()
    cohort = asyncio.create_task(participants_for(base, args.live, warm + args.seconds + 5, args.think,
                                                  args.ramp, args.seed, stats))
    await researcher.view()  # the first snapshot, during the warm-up
    await asyncio.sleep(max(0.0, warm - (time.perf_counter() - stats.start)))
    builds: set[tuple[str, float]] = set()

    async def poll() -> None:
        while not cohort.done():
            state = await researcher.json()
            builds.add((state["as_of"], state["built_in_s"]))
            await asyncio.sleep(0.5)

    poller = asyncio.create_task(poll())
    since = time.perf_counter() - stats.start
    await researcher.watch(args.seconds, 3.0, 60.0)
    await cohort
    poller.cancel()
    windows = [(datetime.fromisoformat(at).timestamp() - wall0, took) for at, took in builds]
    windows = [(a, a + took) for a, took in windows]
    busy = [(a - stats.start, b - stats.start) for a, b in researcher.busy]
    answers = [(at, ms) for at, ms in zip(stats.answer_at, stats.answer_ms, strict=True) if at >= since]

    def overlaps(at: float, ms: float, spans: list[tuple[float, float]]) -> bool:
        return any(a <= at + ms / 1000 and at <= b for a, b in spans)

    near = [ms for at, ms in answers if overlaps(at, ms, busy)]
    far = [ms for at, ms in answers if not overlaps(at, ms, busy)]
    inside = [ms for at, ms in answers if overlaps(at, ms, windows)]
    outside = [ms for at, ms in answers if not overlaps(at, ms, windows)]
    took = sorted(b - a for a, b in windows)
    return [
        f"{args.backend}: {len(answers)} answers over {args.seconds:g} s watched; {len(busy)} researcher "
        f"requests; {len(windows)} snapshots built (median {percentile(took, 50):.1f} s, "
        f"monitor duty {args.duty:g})",
        line("overlapping a view or download", near), line("not", far),
        line("during a snapshot build", inside), line("not", outside), line("all", [ms for _, ms in answers]),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=["sqlite", "postgres"], default="sqlite")
    parser.add_argument("--completed", type=int, default=1000)
    parser.add_argument("--live", type=int, default=200)
    parser.add_argument("--think", type=float, default=8.0)
    parser.add_argument("--ramp", type=float, default=16.0)
    parser.add_argument("--seconds", type=float, default=95.0, help="seconds the researcher watches")
    parser.add_argument("--duty", type=float, default=0.25, help="LEADERID_MONITOR_DUTY of the server")
    parser.add_argument("--nice", type=int, default=-5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.nice:
        os.nice(args.nice)
    os.environ["LEADERID_MONITOR_DUTY"] = str(args.duty)  # the server started below reads it
    folder = Path(tempfile.mkdtemp(prefix=f"leaderid-overlap-{args.backend}-"))
    study = write_bench_study(folder, SLUG, "Monitor benchmark", DEMOS, TRIALS, args.completed + 4 * args.live)
    database = scratch_database(PG_ADMIN, "leaderid_overlap") if args.backend == "postgres" else nullcontext()
    with database as database_url:
        server = start_server(folder, study, database_url)
        try:
            db = Database(database_url or f"sqlite:///{folder / 'data' / 'leaderid.sqlite3'}")
            fill_completed(db, SLUG, args.completed, args.seed)
            db.dispose()
            print("\n".join(asyncio.run(measure(server.base, args))))
        finally:
            server.stop()
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
