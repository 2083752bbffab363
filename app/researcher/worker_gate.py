"""The monitor's worker gives way to the participants: it is paused while their requests are served.

Niceness is not enough. Where two vCPUs share a physical core, a CPU-bound process at nice 19 on
the *other* vCPU slows the server on the first: on this project's 2-vCPU machine it made a Python
loop take 1.8 times as long at one time and 1.0 times at another, as the host placed the vCPUs
(``benchmarks/sibling_cpu.py``). A snapshot worker at nice 19 may therefore still slow
every answer that arrives while it builds. So while a participant's request is being served
and the worker has a job, the worker is stopped (``SIGSTOP``), and it is continued (``SIGCONT``)
as soon as no such request is in flight. A hold lasts at most ``max_hold_s``; the worker then
runs for at least ``min_run_s`` before the next, so that a site never idle still gets its figures
(the worker keeps at least ``min_run_s / (min_run_s + max_hold_s)`` of the time while it builds).
A job that someone waits for (the first view of a study, a download that needs newer files) is
not held at all: it runs as it did before the gate, for as long as it is waited for.

Every method is called on the server's event loop or on the executor's callback thread; a lock
keeps the counts. The worker is always continued when its job ends and when the server closes,
and it dies with the server (``worker_init`` asks the kernel for that), so it can never be left
stopped.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import threading
import time

from starlette.types import ASGIApp, Receive, Scope, Send

__all__ = ["GiveWay", "WorkerGate", "die_with_parent"]

# Requests that are not a participant's: the researcher's pages (a download may wait for the
# worker) and static files.
NOT_PARTICIPANTS = ("/researcher", "/static", "/favicon.ico")


class WorkerGate:
    def __init__(self, enabled: bool = True, max_hold_s: float = 0.2, min_run_s: float = 0.05) -> None:
        self.enabled = enabled and hasattr(signal, "SIGSTOP")
        self.max_hold_s = max_hold_s
        self.min_run_s = min_run_s
        self._lock = threading.Lock()
        self._pid: int | None = None      # the worker, while it has a job
        self._in_flight = 0               # participants' requests being served
        self._held_at: float | None = None
        self._hold_serial = 0
        self._no_hold_before = 0.0
        self._waited_for = 0              # requests waiting for the worker's job
        self.holds = 0                    # how many times the worker was stopped (tests read it)
        self.held_s = 0.0                 # for how long in all

    @property
    def holding(self) -> bool:
        return self._held_at is not None

    def _signal(self, sig: int) -> bool:
        try:
            os.kill(self._pid, sig)  # type: ignore[arg-type]
        except (ProcessLookupError, PermissionError, TypeError):
            return False
        return True

    def _hold(self, loop: asyncio.AbstractEventLoop | None) -> None:
        now = time.monotonic()
        if (self._pid is None or self._held_at is not None or now < self._no_hold_before
                or self._waited_for or not self._signal(signal.SIGSTOP)):
            return
        self._held_at = now
        self._hold_serial += 1
        self.holds += 1
        if loop is not None:
            loop.call_later(self.max_hold_s, self._expire, self._hold_serial)

    def _release(self) -> None:
        if self._held_at is None:
            return
        self._signal(signal.SIGCONT)
        self.held_s += time.monotonic() - self._held_at
        self._held_at = None

    def _expire(self, serial: int) -> None:
        """The hold ``serial`` has lasted ``max_hold_s``: the worker runs for ``min_run_s``."""
        with self._lock:
            if self._held_at is not None and self._hold_serial == serial:
                self._release()
                self._no_hold_before = time.monotonic() + self.min_run_s

    # ------------------------------------------------------------------ the worker's jobs
    def busy(self, pid: int | None) -> None:
        """The worker ``pid`` began a job."""
        if not self.enabled or pid is None:
            return
        with self._lock:
            self._pid = pid
            if self._in_flight:
                self._hold(None)

    def idle(self) -> None:
        """The worker's job ended (or the server closes): it is continued, and held no more."""
        with self._lock:
            self._release()
            self._pid = None

    def waiting(self, delta: int) -> None:
        """A request begins (+1) or stops (-1) waiting for the worker's job: while any waits, the
        worker is not held."""
        with self._lock:
            self._waited_for = max(self._waited_for + delta, 0)
            if self._waited_for:
                self._release()

    # ------------------------------------------------------------------ participants' requests
    def enter(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        if not self.enabled:
            return
        with self._lock:
            self._in_flight += 1
            if self._pid is not None:
                self._hold(loop)

    def leave(self) -> None:
        if not self.enabled:
            return
        with self._lock:
            self._in_flight = max(self._in_flight - 1, 0)
            if self._in_flight == 0:
                self._release()


class GiveWay:
    """ASGI middleware: every participant's HTTP request holds the monitor's worker while it is
    served (``WorkerGate``); WebSocket connections do not (a probe trial's lasts minutes)."""

    def __init__(self, app: ASGIApp, gate: WorkerGate) -> None:
        self.app = app
        self.gate = gate

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (scope["type"] != "http" or not self.gate.enabled
                or scope.get("path", "").startswith(NOT_PARTICIPANTS)):
            await self.app(scope, receive, send)
            return
        self.gate.enter(asyncio.get_running_loop())
        try:
            await self.app(scope, receive, send)
        finally:
            self.gate.leave()


def die_with_parent() -> None:
    """Linux: the kernel kills this process when its parent dies, even while it is stopped (a
    stopped process runs no thread that could notice)."""
    with contextlib.suppress(Exception):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
