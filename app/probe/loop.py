"""The one loop per server process that steps every running probe trial, 10 steps a second.

Every tick the engine steps all running runs as one batch (``ProbeEngine.step``), then each run's
frame is handed to its connection's sender, a task of its own with a queue of one: a slow
browser gets the newest frame (older ones are replaced, never queued up) and can never hold up
the loop or another participant. A run whose connection drops is paused where it is and saved;
a connection for the same trial (a reload, another process) resumes it at that step.

A failure inside a tick is logged and that tick's runs are paused and saved, so one bad trial
cannot stop the loop; the loop itself restarts on the next connection if it ever ends.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections import deque
from collections.abc import Callable
from datetime import datetime
from pathlib import Path

import numpy as np

from app.probe.engine import (
    ENDED,
    PAUSED,
    RUNNING,
    STOPPED,
    ProbeEngine,
    ProbeRun,
    new_run,
    replay_into,
)
from app.probe.storage import load_record, record_path, save_run

__all__ = ["Connection", "ProbeLoop"]

log = logging.getLogger("leaderid.probe")
DT = 0.1


class Connection:
    """One browser's socket for one run: the sender task and its one-frame mailbox."""

    def __init__(self, websocket, on_late: Callable[[float], None]) -> None:  # noqa: ANN001
        self.websocket = websocket
        self._mailbox: asyncio.Queue[tuple[str, float]] = asyncio.Queue(maxsize=1)
        self._on_late = on_late
        self.closed = False
        self.task = asyncio.get_running_loop().create_task(self._send_all())

    def push(self, text: str, stamp: float, *, keep: bool = False) -> None:
        """Hand a message over; a frame not sent yet is replaced (``keep``: control messages,
        which wait their turn instead)."""
        if self.closed:
            return
        if not keep and self._mailbox.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                self._mailbox.get_nowait()
        if self._mailbox.full():
            asyncio.get_running_loop().create_task(self._mailbox.put((text, stamp)))
        else:
            self._mailbox.put_nowait((text, stamp))

    async def _send_all(self) -> None:
        try:
            while True:
                text, stamp = await self._mailbox.get()
                await self.websocket.send_text(text)
                if stamp:
                    self._on_late(time.monotonic() - stamp)
        except Exception:  # the socket is gone; the handler sees it too and pauses the run
            self.closed = True

    async def close(self, code: int = 1000, reason: str = "") -> None:
        self.closed = True
        self.task.cancel()
        with contextlib.suppress(Exception):
            await self.websocket.close(code=code, reason=reason)


class ProbeLoop:
    """The engine, the connections and the ticking task of this process."""

    def __init__(self, data_dir: Path, rate_hz: float = 10.0) -> None:
        self.data_dir = Path(data_dir)
        self.rate_hz = rate_hz   # wall-clock steps per second (the physics' dt stays 0.1 s)
        self.engine = ProbeEngine()
        self.slugs: dict[str, str] = {}
        self.connections: dict[str, Connection] = {}
        self.task: asyncio.Task | None = None
        self.tick_ms: deque[float] = deque(maxlen=100_000)   # engine step durations
        self.tick_runs: deque[int] = deque(maxlen=100_000)   # runs stepped in each
        self.frame_delay_ms: deque[float] = deque(maxlen=1_000_000)  # step done -> frame sent
        self.ticks = 0

    # ---- runs ---------------------------------------------------------------------------
    def open_run(self, slug: str, token: str, algorithm: str, n_agents: int, seed: int,
                 seconds: float, labels_by_slot: list[int], leader_label: int) -> ProbeRun:
        """The trial's run: the live one, else the saved one re-simulated to its step (also when
        this process holds it paused but another process of the site has run it on since), else new."""
        run = self.engine.get(token)
        if run is not None and run.state == RUNNING:
            return run
        saved = load_record(record_path(self.data_dir, slug, token))
        if run is not None and (saved is None or len(saved["targets"]) == run.step):
            return run  # paused here, and no other process has run it on since
        steps = max(1, int(round(seconds / DT)))
        run = new_run(token, algorithm, n_agents, seed, steps, labels_by_slot, leader_label)
        if saved is not None:
            replay_into(run, saved["targets"])
            run.pauses = saved["pauses"]
            run.state = saved["state"] if saved["state"] in (STOPPED, ENDED) else PAUSED
            run.stopped_step = None if saved["stopped_step"] < 0 else saved["stopped_step"]
        self.slugs[token] = slug
        return self.engine.add(run)

    def save(self, run: ProbeRun) -> None:
        try:
            save_run(self.data_dir, self.slugs[run.token], run)
        except Exception:
            log.exception("probe trial %s: its record could not be saved", run.token)

    def resume(self, run: ProbeRun, now: datetime) -> None:
        if run.done:
            return
        if run.pauses and run.pauses[-1].get("resumed_at") is None:
            run.pauses[-1]["resumed_at"] = now.isoformat()
        run.state = RUNNING
        self.ensure_started()

    def pause(self, run: ProbeRun, now: datetime) -> None:
        if run.state == RUNNING:
            run.state = PAUSED
            run.pauses.append({"step": run.step, "paused_at": now.isoformat(), "resumed_at": None})
            self.save(run)

    def stop(self, run: ProbeRun) -> None:
        """The participant's stop: the run freezes at its step for good."""
        if not run.done:
            run.state = STOPPED
            run.stopped_step = run.step
        self.save(run)

    def forget(self, token: str) -> None:
        """After the answer: the record is on disk and the run leaves memory."""
        run = self.engine.get(token)
        if run is not None:
            if not run.done:
                self.stop(run)
            self.engine.drop(token)
        self.slugs.pop(token, None)
        conn = self.connections.pop(token, None)
        if conn is not None:
            asyncio.get_running_loop().create_task(conn.close(1000, "answered"))

    # ---- connections --------------------------------------------------------------------
    async def attach(self, token: str, conn: Connection) -> None:
        old = self.connections.get(token)
        self.connections[token] = conn
        if old is not None and old is not conn:
            await old.close(4409, "this trial was opened in another window")

    def detach(self, token: str, conn: Connection, now: datetime) -> None:
        if self.connections.get(token) is conn:
            del self.connections[token]
            run = self.engine.get(token)
            if run is not None:
                self.pause(run, now)

    def message(self, run: ProbeRun, kind: str, **extra: object) -> str:
        robots, probe = run.frame()
        return json.dumps({"type": kind, "step": run.step, "robots": robots, "probe": probe,
                           **extra}, separators=(",", ":"))

    # ---- the ticking task ---------------------------------------------------------------
    def ensure_started(self) -> None:
        if self.task is None or self.task.done():
            self.task = asyncio.get_running_loop().create_task(self._run())

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        due = loop.time()
        while True:
            period = 1.0 / self.rate_hz
            due += period
            delay = due - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            elif delay < -period:  # fell behind (a blocked process): skip, never burst
                due = loop.time()
            if not self.engine.running():
                continue
            self.tick()

    def tick(self) -> None:
        started = time.perf_counter()
        try:
            runs = self.engine.step()
        except Exception:
            log.exception("probe loop: a step failed; its runs are paused")
            for run in self.engine.running():
                run.state = PAUSED
                self.save(run)
            return
        self.tick_ms.append((time.perf_counter() - started) * 1000.0)
        self.tick_runs.append(len(runs))
        self.ticks += 1
        stamp = time.monotonic()
        for run in runs:
            conn = self.connections.get(run.token)
            if run.state == ENDED:
                self.save(run)
            if conn is not None:
                conn.push(self.message(run, "ended" if run.state == ENDED else "frame"), stamp,
                          keep=run.state == ENDED)

    def stats(self, min_runs: int = 0) -> dict[str, float | int]:
        """Step durations (over the ticks that stepped at least ``min_runs`` runs) and the share
        of frames sent more than 150 ms after their step, for the operator and the benchmark."""
        ticks = np.asarray(self.tick_ms, dtype=np.float64)
        ticks = ticks[np.asarray(self.tick_runs, dtype=np.int64) >= min_runs] if ticks.size else ticks
        late = np.asarray(self.frame_delay_ms, dtype=np.float64)
        return {"ticks": int(ticks.size), "running": len(self.engine.running()),
                "tick_p50_ms": float(np.percentile(ticks, 50)) if ticks.size else 0.0,
                "tick_p99_ms": float(np.percentile(ticks, 99)) if ticks.size else 0.0,
                "tick_max_ms": float(ticks.max()) if ticks.size else 0.0, "frames": int(late.size),
                "frame_delay_p99_ms": float(np.percentile(late, 99)) if late.size else 0.0,
                "frames_late_share": float((late > 150.0).mean()) if late.size else 0.0,
                "process_cpu_s": time.process_time()}

    def late(self, seconds: float) -> None:
        self.frame_delay_ms.append(seconds * 1000.0)
