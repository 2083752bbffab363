"""The monitor's worker process ends with its server: a server killed while a snapshot is being
built (SIGKILL: no shutdown runs) leaves no worker behind, nor does one closed mid-snapshot, and
neither does either while the worker is stopped for a participant's request (worker_gate)."""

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
    from pathlib import Path
    from app.researcher.monitor_cache import MonitorCache
    from app.researcher.snapshot import worker_init

    how = sys.argv[1]
    held = how.endswith("-held")
    # As MonitorCache starts it from the server's main thread (tied to it when held is tested).
    pool = cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=worker_init, initargs=(19, os.getpid(), held))
    worker = pool.submit(os.getpid).result()  # the worker is up, past its initializer
    busy = pool.submit(time.sleep, 120)  # a snapshot that takes its time
    time.sleep(0.5)
    cache = MonitorCache("sqlite://", "k", Path("."), refresh_s=5, max_age_s=5,
                         export_max_age_s=5, downloads=1)
    cache._pool = pool
    if held:  # a participant's request is being served: the worker is stopped
        cache.gate.busy(worker)
        cache.gate.enter()
        for _ in range(100):  # the signal takes effect soon after kill() returns
            state = Path(f"/proc/{worker}/stat").read_text().rsplit(")", 1)[1].split()[0]
            if state == "T":
                break
            time.sleep(0.01)
        else:
            sys.exit(f"the worker was not stopped (state {state})")
    print(worker, flush=True)
    if how.startswith("kill"):
        os.kill(os.getpid(), signal.SIGKILL)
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
    assert proc.returncode == (-9 if how.startswith("kill") else 0)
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


def test_a_server_killed_while_its_worker_is_stopped_leaves_no_worker() -> None:
    # A stopped worker runs no thread that could notice its server is gone: the kernel ends it.
    assert not _worker_outlives("kill-held")


def test_closing_while_the_worker_is_stopped_ends_it() -> None:
    assert not _worker_outlives("close-held")
