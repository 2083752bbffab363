"""The monitor's snapshots, per server process: built in a worker process, served from the last one.

A view of the monitor never runs the export itself. It gets the last snapshot of the study
(``app.researcher.snapshot``) with its age, and when that is older than ``monitor_refresh_s`` (and
than its own build time over ``monitor_duty``) it starts a refresh in the background; a view waits only when there is no snapshot yet or the last
is older than ``monitor_max_age_s``. Downloads wait for one no older than ``export_max_age_s``.
At most one snapshot is built at a time per server process (a single worker process, niced, and
paused while a participant's request is served: ``app.researcher.worker_gate``), and views that
need the same refresh share it.

Why a process: the statistics are pure Python and numpy under the GIL. Run on a thread of the
server they hold the GIL for seconds in slices, and every answer request waits for them (measured
in benchmarks/bench_monitor.py); statsmodels' Holm step even runs a full garbage collection.

Downloads run ``download_concurrency`` at a time; one more gets 503 with ``Retry-After``.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import shutil
import threading
import time
import weakref
from collections.abc import AsyncIterator
from datetime import datetime, timedelta
from pathlib import Path

from app.researcher.snapshot import MonitorSnapshot, build_snapshot, human_vs_ai_bytes, worker_init
from app.researcher.worker_gate import WorkerGate
from app.storage.models import utcnow

__all__ = ["Busy", "MonitorCache"]

CHUNK = 256 * 1024
KEEP = 2  # snapshot folders kept per study (a download may still read the one before)


class Busy(Exception):
    """Every download place is taken."""


class MonitorCache:
    def __init__(self, database_url: str, secret: str, folder: Path, *, refresh_s: float,
                 max_age_s: float, export_max_age_s: float, downloads: int, nice: int = 19,
                 in_thread: bool = False, duty: float = 1.0, give_way: bool = True) -> None:
        self.database_url = database_url
        self.secret = secret
        self.folder = folder
        self.refresh_s = refresh_s
        self.duty = duty
        self.max_age_s = max_age_s
        self.export_max_age_s = export_max_age_s
        self.nice = nice
        self.in_thread = in_thread
        self._pool: cf.Executor | None = None
        self.gate = WorkerGate(enabled=give_way and not in_thread)
        self._jobs = 0  # jobs submitted to the worker and not finished
        self._jobs_lock = threading.Lock()  # not self._lock: _start runs with that one held
        self._lock = threading.Lock()
        self._latest: dict[str, MonitorSnapshot] = {}
        self._running: dict[str, tuple[datetime, cf.Future]] = {}
        self._serial = 0
        self._downloads = threading.BoundedSemaphore(max(downloads, 1))
        self.refreshes = 0  # snapshots built by this process (the tests and the benchmark read it)
        self.power: dict[tuple, object] = {}  # the power planning per (snapshot, form), see study_pages

    # ------------------------------------------------------------------ the worker process
    def _executor(self) -> cf.Executor:
        if self._pool is None and self.in_thread:
            self._pool = cf.ThreadPoolExecutor(1, thread_name_prefix="monitor")
        if self._pool is None:
            # spawn: a fork of a threaded server with open database connections is unsafe. The
            # worker is started by the thread that submits first; when that is the main thread
            # (the server's event loop) the kernel may tie the worker's life to it.
            main = threading.current_thread() is threading.main_thread()
            self._pool = cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                                initializer=worker_init,
                                                initargs=(self.nice, os.getpid(), main))
        return self._pool

    def _submit(self, fn: object, *args: object) -> cf.Future:
        """``fn(*args)`` in the worker; while it runs the worker gives way to the participants."""
        future = self._executor().submit(fn, *args)  # type: ignore[arg-type]
        with self._jobs_lock:
            self._jobs += 1
        pids = list(getattr(self._pool, "_processes", None) or {})
        self.gate.busy(pids[0] if pids else None)
        future.add_done_callback(self._job_done)
        return future

    def _job_done(self, _: cf.Future) -> None:
        with self._jobs_lock:
            self._jobs -= 1
            done = self._jobs <= 0
        if done:
            self.gate.idle()

    def close(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        self.gate.idle()  # a stopped worker would not hear the end below
        if pool is not None:
            # A snapshot being built is not waited for: its worker process is ended with the pool.
            workers = list(getattr(pool, "_processes", {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for process in workers:
                with contextlib.suppress(Exception):
                    process.terminate()

    # ------------------------------------------------------------------ snapshots
    def _start(self, slug: str) -> tuple[datetime, cf.Future]:
        """The refresh of ``slug`` in flight, or a new one (called with the lock held)."""
        running = self._running.get(slug)
        if running is not None:
            return running
        self._serial += 1
        folder = self.folder / slug / f"{time.strftime('%Y%m%dT%H%M%S')}-{self._serial}"
        started = utcnow()
        future = self._submit(build_snapshot, self.database_url, self.secret, slug, str(folder))
        self._running[slug] = (started, future)
        future.add_done_callback(lambda done: self._finished(slug, done))
        return started, future

    def _finished(self, slug: str, future: cf.Future) -> None:
        with self._lock:
            self._running.pop(slug, None)
            if future.cancelled() or future.exception() is not None:
                return
            snapshot = future.result()
            current = self._latest.get(slug)
            if current is None or snapshot.created_at >= current.created_at:
                self._latest[slug] = snapshot
            self.refreshes += 1
        self._prune(slug)

    def _prune(self, slug: str) -> None:
        folders = sorted((p for p in (self.folder / slug).glob("*") if p.is_dir()),
                         key=lambda p: p.stat().st_mtime)
        with self._lock:
            keep = {Path(self._latest[slug].folder)} if slug in self._latest else set()
        for old in folders[:-KEEP]:
            if old not in keep:
                shutil.rmtree(old, ignore_errors=True)

    async def snapshot(self, slug: str, max_age_s: float | None = None) -> MonitorSnapshot:
        """The last snapshot of ``slug`` if it is at most ``max_age_s`` old at the call (default:
        the monitor's), else the next one; a stale one (over ``refresh_s``) starts a refresh."""
        limit = self.max_age_s if max_age_s is None else max_age_s
        asked = utcnow()
        while True:
            with self._lock:
                latest = self._latest.get(slug)
                if latest is not None and latest.created_at >= asked - timedelta(seconds=limit):
                    if latest.age_s(asked) >= self.refresh_after(latest):
                        self._start(slug)
                    return latest
                _, future = self._start(slug)
            self.gate.waiting(+1)  # someone waits: the worker is not held meanwhile
            try:
                # Then look again: a refresh that had begun before the window is followed by one more.
                await asyncio.wrap_future(future)
            except cf.CancelledError:
                raise RuntimeError("the monitor's worker was shut down") from None
            finally:
                self.gate.waiting(-1)

    def refresh_after(self, snapshot: MonitorSnapshot) -> float:
        """The age at which a view of ``snapshot`` starts the next one: ``refresh_s``, or later so
        that building takes at most ``duty`` of the time (a study slow to read is read less often)."""
        return max(self.refresh_s, snapshot.took_s / self.duty)

    def last(self, slug: str) -> MonitorSnapshot | None:
        with self._lock:
            return self._latest.get(slug)

    async def human_vs_ai(self, slug: str, name: str) -> tuple[bytes, str]:
        future = self._submit(human_vs_ai_bytes, self.database_url, self.secret, slug, name)
        self.gate.waiting(+1)
        try:
            return await asyncio.wrap_future(future)
        finally:
            self.gate.waiting(-1)

    # ------------------------------------------------------------------ downloads
    def take_download(self) -> None:
        if not self._downloads.acquire(blocking=False):
            raise Busy

    def give_download(self) -> None:
        self._downloads.release()

    def stream(self, path: Path) -> AsyncIterator[bytes]:
        """The file in chunks; the download's place is given back when it ends, is cut, or is
        dropped before it began (a client gone before the first byte)."""
        given = threading.Event()

        def give_once() -> None:
            if not given.is_set():
                given.set()
                self.give_download()

        async def chunks() -> AsyncIterator[bytes]:
            try:
                with path.open("rb") as f:
                    while True:
                        chunk = await asyncio.to_thread(f.read, CHUNK)
                        if not chunk:
                            break
                        yield chunk
            finally:
                give_once()

        body = chunks()
        weakref.finalize(body, give_once)
        return body
