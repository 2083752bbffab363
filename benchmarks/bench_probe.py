"""Probe trials under load: N simulated participants probing at once against one server process.

Each participant enters a probe study (``mode = "probe"``) through the pages as a browser does,
opens its trial's WebSocket and sends a target 20 times a second (a slow wander over the arena)
for ``--seconds``, then stops and answers. One ``leaderid serve`` process (one worker) on
SQLite and on PostgreSQL; the figures come from the server's own probe loop
(``/researcher/probe/stats``: the duration of each batched step, the delay from a step to its
frame being sent) and from the clients (stop and answer latencies).

Targets (issue 45): step-loop duration p99 <= 20 ms; frames sent more than 150 ms after their
step <= 1 %. Also printed: server CPU per probing participant (share of one core).

    python benchmarks/bench_probe.py --participants 200 --seconds 30 [--backends sqlite,postgres]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import random
import shlex
import sys
import tempfile
import time
import uuid
from contextlib import nullcontext
from pathlib import Path

import httpx
import websockets

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.bench_study import CSRF, PG_ADMIN, cpu_seconds, percentile, start_server  # noqa: E402
from tests.app.fakeset import write_fake_stimulus_set  # noqa: E402
from tests.app.scratch_db import scratch_database  # noqa: E402
from tests.app.study_env import write_study_file  # noqa: E402

SLUG = "bench"
SEND_HZ = 20.0


class Prober:
    def __init__(self, base: str, rng: random.Random, out: dict) -> None:
        self.base, self.study = base, f"{base}/study/{SLUG}"
        self.rng, self.out = rng, out
        self.client = httpx.AsyncClient(timeout=60)
        self.csrf = ""

    async def page(self, path: str) -> None:
        found = CSRF.search((await self.client.get(self.study + path, follow_redirects=True)).text)
        self.csrf = found.group(1) if found else self.csrf

    async def form(self, path: str, data: dict) -> None:
        await self.client.post(self.study + path, data={"csrf_token": self.csrf, **data}, follow_redirects=True)

    async def enter(self) -> dict:
        await self.page(f"?assignmentId=A{uuid.uuid4().hex[:10]}&hitId=B&workerId=W{uuid.uuid4().hex[:10]}"
                        "&turkSubmitTo=https://workersandbox.mturk.com")
        await self.form("/consent", {"consent_version": "v1", "decision": "agree"})
        await self.page("/instructions")
        await self.form("/instructions", {"q_stop": "0"})
        await self.page("/task")
        return (await self.client.get(self.study + "/api/trial")).json()["trial"]

    async def probe(self, trial: dict, seconds: float, go: asyncio.Event) -> None:
        cookie = "; ".join(f"{k}={v}" for k, v in self.client.cookies.items())
        url = self.base.replace("http", "ws", 1) + trial["probe"]["socket"]
        async with websockets.connect(url, additional_headers={"Cookie": cookie, "Origin": self.base},
                                      max_queue=None) as ws:
            await ws.recv()  # start
            await go.wait()
            x, y = self.rng.uniform(-0.5, 0.5), self.rng.uniform(-0.8, 0.2)
            receiver = asyncio.create_task(self._receive(ws))
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                x = max(-0.9, min(0.9, x + self.rng.uniform(-0.05, 0.05)))
                y = max(-0.9, min(0.9, y + self.rng.uniform(-0.05, 0.05)))
                await ws.send(json.dumps({"t": "target", "x": round(x, 4), "y": round(y, 4)}))
                await asyncio.sleep(1.0 / SEND_HZ)
            self.stopped = asyncio.get_running_loop().create_future()
            self._stop_started = time.perf_counter()
            await ws.send(json.dumps({"t": "stop", "client_ms": 1.0}))
            await asyncio.wait_for(self.stopped, 30)
            receiver.cancel()
        body = {"idempotency_key": uuid.uuid4().hex, "choice": self.rng.choice(trial["labels"]),
                "confidence": 50, "video_time": None}
        started = time.perf_counter()
        answer = await self.client.post(f"{self.study}/api/trials/{trial['token']}/answer", json=body,
                                        headers={"X-CSRF-Token": self.csrf})
        self.out["answer_ms"].append((time.perf_counter() - started) * 1000)
        if answer.status_code != 200:
            self.out["errors"].append(f"answer {answer.status_code} {answer.text[:100]}")
        await self.client.aclose()

    async def _receive(self, ws) -> None:  # noqa: ANN001
        async for text in ws:
            msg = json.loads(text)
            self.out["frames"] += msg["type"] == "frame"
            if msg["type"] == "stopped":
                self.out["stop_ms"].append((time.perf_counter() - self._stop_started) * 1000)
                self.stopped.set_result(True)


async def drive(base: str, n: int, seconds: float, seed: int, pid: int) -> dict:
    out: dict = {"answer_ms": [], "stop_ms": [], "errors": [], "frames": 0, "pid": pid}
    rng = random.Random(seed)
    probers = [Prober(base, random.Random(rng.random()), out) for _ in range(n)]
    gate = asyncio.Semaphore(8)

    async def enter(p: Prober) -> dict:
        async with gate:
            return await p.enter()
    trials = await asyncio.gather(*(enter(p) for p in probers))
    researcher = httpx.AsyncClient(base_url=base, timeout=30)
    form = (await researcher.get("/researcher/sign-in")).text
    token = form.split('name="form_token" value="', 1)[1].split('"', 1)[0]
    await researcher.post("/researcher/sign-in", data={"form_token": token, "token": "bench"})
    go = asyncio.Event()
    tasks = [asyncio.create_task(p.probe(t, seconds, go)) for p, t in zip(probers, trials, strict=True)]
    await asyncio.sleep(2.0)  # every socket open and waiting
    go.set()
    await asyncio.sleep(min(2.0, seconds / 4))
    out["stats_before"] = (await researcher.get("/researcher/probe/stats")).json()
    cpu0, t0 = cpu_seconds(out["pid"]), time.monotonic()
    await asyncio.sleep(max(seconds - 2 * min(2.0, seconds / 4), 1.0))
    out["window_cpu_s"], out["window_s"] = cpu_seconds(out["pid"]) - cpu0, time.monotonic() - t0
    out["stats"] = (await researcher.get("/researcher/probe/stats", params={"min_runs": int(0.9 * n)})).json()
    results = await asyncio.gather(*tasks, return_exceptions=True)
    out["errors"] += [repr(r) for r in results if isinstance(r, BaseException)]
    await researcher.aclose()
    return out


def run_backend(backend: str, args: argparse.Namespace) -> dict:
    folder = Path(tempfile.mkdtemp(prefix=f"leaderid-bench-probe-{backend}-"))
    stimuli = folder / "stimuli"
    write_fake_stimulus_set(stimuli, ("scripted_pd", "naive"), demos=0, trials=1,
                            seconds=args.seconds + 10, fps=2, size=64, formats=("mp4",))
    study = write_study_file(folder / "bench.toml", stimuli, per_condition=args.participants,
                             name=f'"{SLUG}"', title='"Probe benchmark"', demos=0, trials=1,
                             mode='"probe"')
    database = scratch_database(PG_ADMIN, "leaderid_bench") if backend == "postgres" else nullcontext()
    with database as database_url:
        server = start_server(folder, study, database_url, 1)
        try:
            out = asyncio.run(drive(server.base, args.participants, args.seconds, args.seed,
                                    server.proc.pid))
        finally:
            server.stop()
    stats, n = out["stats"], args.participants
    return {
        "backend": backend, "participants": n, "probing_s": args.seconds,
        "ticks_measured": stats["ticks"], "step_p50_ms": round(stats["tick_p50_ms"], 2),
        "step_p99_ms": round(stats["tick_p99_ms"], 2), "step_max_ms": round(stats["tick_max_ms"], 2),
        "frames_sent": stats["frames"], "frame_delay_p99_ms": round(stats["frame_delay_p99_ms"], 1),
        "frames_late_share": round(stats["frames_late_share"], 5),
        "server_cpu_core_share": round(out["window_cpu_s"] / out["window_s"], 3),
        "server_cpu_ms_per_participant_s": round(1000 * out["window_cpu_s"] / out["window_s"] / n, 3),
        "stop_p50_ms": round(percentile(out["stop_ms"], 50), 1),
        "stop_p99_ms": round(percentile(out["stop_ms"], 99), 1),
        "answer_p50_ms": round(percentile(out["answer_ms"], 50), 1),
        "answer_p99_ms": round(percentile(out["answer_ms"], 99), 1),
        "answers": len(out["answer_ms"]), "errors": len(out["errors"]), "error_examples": out["errors"][:3],
        "load_average": round(os.getloadavg()[0], 2),
        "targets_met": bool(stats["tick_p99_ms"] <= 20.0 and stats["frames_late_share"] <= 0.01),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--participants", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=30.0, help="probing time of each participant")
    parser.add_argument("--backends", default="sqlite,postgres")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="also write the figures here (JSON)")
    parser.add_argument("--load", default="", help="what else the machine runs (goes in the results)")
    args = parser.parse_args(argv)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} before the run; "
          f"what else runs: {args.load or 'not stated (--load)'}", flush=True)
    results = []
    for backend in args.backends.split(","):
        result = run_backend(backend, args)
        results.append(result)
        print(json.dumps(result), flush=True)
    if args.out:
        command = "python benchmarks/bench_probe.py " + shlex.join(argv if argv is not None else sys.argv[1:])
        record = {"command": command, "cpus": os.cpu_count(), "load": args.load,
                  "finished": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "results": results}
        args.out.write_text(json.dumps(record, indent=2) + "\n")
    return 0 if all(r["targets_met"] and not r["errors"] and not math.isnan(r["answer_p50_ms"])
                    for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
