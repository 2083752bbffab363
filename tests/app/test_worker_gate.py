"""Issue 44: the monitor's worker gives way to the participants. While the worker has a job and a
participant's request is being served, the worker is stopped; it is continued when no such request
is in flight, when a hold has lasted ``max_hold_s`` (then it runs ``min_run_s`` before the next),
and when its job ends. Researchers' requests, static files and WebSockets do not hold it."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.applications import Starlette
from starlette.responses import PlainTextResponse
from starlette.routing import Route, WebSocketRoute

from app.researcher.worker_gate import GiveWay, WorkerGate
from tests.app.study_env import Env


def state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


def settled(pid: int, stopped: bool) -> bool:
    """Whether ``pid`` reaches the stopped (or a running) state within a second."""
    for _ in range(100):
        if (state(pid) == "T") == stopped:
            return True
        time.sleep(0.01)
    return False


@pytest.fixture
def worker() -> Iterator[int]:
    """A stand-in for the worker: a process that sleeps in short steps."""
    proc = subprocess.Popen([sys.executable, "-c", "import time\nwhile True: time.sleep(0.01)"])
    yield proc.pid
    proc.kill()
    proc.wait()


def test_a_request_holds_the_busy_worker_until_the_last_one_ends(worker: int) -> None:
    gate = WorkerGate()
    gate.enter()
    gate.leave()
    assert gate.holds == 0  # no job: nothing to hold
    gate.busy(worker)
    gate.enter()
    assert settled(worker, stopped=True) and gate.holding
    gate.enter()  # a second request at once
    gate.leave()
    assert settled(worker, stopped=True)
    gate.leave()
    assert settled(worker, stopped=False) and not gate.holding
    assert gate.holds == 1 and gate.held_s > 0
    # A job that begins while a request is in flight is held at once.
    gate.idle()
    gate.enter()
    gate.busy(worker)
    assert settled(worker, stopped=True)
    # Its end continues the worker, and later requests leave it alone.
    gate.idle()
    assert settled(worker, stopped=False)
    gate.enter()
    assert settled(worker, stopped=False) and gate.holds == 2
    gate.leave()


def test_a_long_hold_ends_and_the_worker_gets_its_turn(worker: int) -> None:
    gate = WorkerGate(max_hold_s=0.1, min_run_s=0.3)

    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        gate.busy(worker)
        gate.enter(loop)  # a request that lasts
        assert settled(worker, stopped=True)
        await asyncio.sleep(0.2)
        assert state(worker) != "T"  # the hold ended after max_hold_s
        gate.enter(loop)  # within min_run_s: the worker keeps running
        await asyncio.sleep(0.05)
        assert state(worker) != "T" and gate.holds == 1
        gate.leave()
        gate.leave()
        await asyncio.sleep(0.3)
        gate.enter(loop)  # min_run_s later: held again
        assert settled(worker, stopped=True) and gate.holds == 2
        gate.leave()
        assert settled(worker, stopped=False)

    asyncio.run(scenario())


def test_a_disabled_gate_never_stops_the_worker(worker: int) -> None:
    gate = WorkerGate(enabled=False)
    gate.busy(worker)
    gate.enter()
    time.sleep(0.05)
    assert state(worker) != "T" and gate.holds == 0


def test_only_participants_requests_hold_the_worker(worker: int) -> None:
    gate = WorkerGate()
    seen: list[bool] = []  # whether the worker was stopped while each request was served

    async def page(request):  # noqa: ANN001, ANN202
        seen.append(settled(worker, stopped=True))
        return PlainTextResponse("ok")

    async def socket(ws):  # noqa: ANN001, ANN202
        await ws.accept()
        seen.append(settled(worker, stopped=True))
        await ws.close()

    app = Starlette(routes=[Route("/study/s", page), Route("/api/x", page, methods=["POST"]),
                            Route("/researcher/studies/s", page), Route("/static/a.css", page),
                            WebSocketRoute("/study/s/probe", socket)])
    client = TestClient(GiveWay(app, gate))
    gate.busy(worker)
    for _ in range(100):  # the stand-in is up before the first request
        if state(worker) in "SR":
            break
        time.sleep(0.01)
    assert client.get("/study/s").status_code == 200
    assert client.post("/api/x").status_code == 200
    assert seen == [True, True] and gate.holds == 2
    assert settled(worker, stopped=False)
    seen.clear()
    assert client.get("/researcher/studies/s").status_code == 200
    assert client.get("/static/a.css").status_code == 200
    with client.websocket_connect("/study/s/probe"):
        pass
    assert seen == [False, False, False] and gate.holds == 2


def test_the_site_holds_its_worker_for_a_participants_page(env: Env, worker: int) -> None:
    gate = env.client.app.state.site.monitor.gate
    assert gate.enabled
    gate.busy(worker)  # as if a snapshot were being built
    try:
        assert env.client.get("/study/test-study").status_code == 200
        assert gate.holds == 1 and settled(worker, stopped=False)
        assert env.client.get("/researcher/sign-in").status_code == 200
        assert gate.holds == 1
    finally:
        gate.idle()


def test_a_job_someone_waits_for_is_not_held(worker: int) -> None:
    gate = WorkerGate()
    gate.busy(worker)
    gate.enter()
    assert settled(worker, stopped=True)
    gate.waiting(+1)  # the first view of a study, or a download that needs newer files
    assert settled(worker, stopped=False)
    gate.enter()  # participants' requests meanwhile do not hold it
    assert state(worker) != "T" and gate.holds == 1
    gate.leave()
    gate.leave()
    gate.waiting(-1)  # nobody waits any more: held again by the next request
    gate.enter()
    assert settled(worker, stopped=True) and gate.holds == 2
    gate.leave()
    assert settled(worker, stopped=False)
