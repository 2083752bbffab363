"""The monitor's worker process ends with its server: a server killed while a snapshot is being
built (SIGKILL: no shutdown runs) leaves no worker behind, nor does one closed mid-snapshot."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from app.paths import PROJECT_DIR

PARENT = textwrap.dedent("""
    import concurrent.futures as cf, multiprocessing, os, signal, sys, time
    from app.researcher.snapshot import worker_init

    pool = cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=worker_init, initargs=(19, os.getpid()))
    worker = pool.submit(os.getpid).result()  # the worker is up, past its initializer
    busy = pool.submit(time.sleep, 120)  # a snapshot that takes its time
    time.sleep(0.5)
    print(worker, flush=True)
    if sys.argv[1] == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    from app.researcher.monitor_cache import MonitorCache
    cache = MonitorCache("sqlite://", "k", __import__("pathlib").Path("."), refresh_s=5, max_age_s=5,
                         export_max_age_s=5, downloads=1)
    cache._pool = pool
    cache.close()
    print("closed", flush=True)
""")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _worker_outlives(how: str) -> bool:
    proc = subprocess.Popen([sys.executable, "-c", PARENT, how], cwd=PROJECT_DIR, stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(PROJECT_DIR)})
    worker = int(proc.stdout.readline())  # it was running (it answered with its pid)
    proc.wait(timeout=60)
    deadline = time.monotonic() + 10
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    outlives = _alive(worker)
    if outlives:
        os.kill(worker, 9)
    return outlives


def test_a_killed_server_leaves_no_worker() -> None:
    assert not _worker_outlives("kill")


def test_closing_mid_snapshot_ends_the_worker() -> None:
    assert not _worker_outlives("close")
