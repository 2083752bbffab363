"""The study site started for real on a free port, for the tests and benchmarks that talk to it
over the network: the app under uvicorn in a thread, or ``python -m app.cli serve`` in a
subprocess; either way started only once it answers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx

__all__ = ["ServeProcess", "free_port", "serve_environ", "serve_in_thread", "serving"]

ANSWERS_AT = "/static/style.css"  # a file every start serves, with no session or database


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextmanager
def serve_in_thread(app: Any, timeout_s: float = 20.0) -> Iterator[str]:
    """``app`` under uvicorn in a daemon thread for the block; yields its base URL."""
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.time() + timeout_s
    while not server.started and time.time() < deadline:
        time.sleep(0.05)
    assert server.started, "uvicorn did not start"
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=10)


@contextmanager
def serving(env: Any) -> Iterator[tuple[Any, str]]:
    """A test ``Env``'s app served in a thread for the block: (env, base URL); its database is
    closed after."""
    with serve_in_thread(env.client.app) as base:
        yield env, base
    env.db.dispose()


def serve_environ(data_dir: Path, **settings: str) -> dict[str, str]:
    """This process's environment without any ``LEADERID_*`` setting or ``DATABASE_URL``, then
    ``LEADERID_DATA_DIR`` and ``settings``: what a subprocess ``serve`` should see and no more."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("LEADERID_") and k != "DATABASE_URL"}
    env.update(LEADERID_DATA_DIR=str(data_dir), **settings)
    return env


class ServeProcess:
    """``python -m app.cli serve --port PORT ARGS`` in a subprocess, run from ``folder`` with the
    environment ``env``; what it prints goes to ``folder/serve-N.out`` (N counts the starts)."""

    def __init__(self, folder: Path, args: list[str], env: dict[str, str],
                 port: int | None = None) -> None:
        self.folder, self.args, self.env = folder, args, env
        self.port = port or free_port()
        self.proc: subprocess.Popen | None = None
        self.starts = 0

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 120.0) -> None:
        """Start it and return once it answers; raises RuntimeError if it exits or stays silent."""
        self.starts += 1
        with (self.folder / f"serve-{self.starts}.out").open("w") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port), *self.args],
                cwd=self.folder, env=self.env, stdout=out, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"serve exited during start-up:\n{self.output()}")
            try:
                if httpx.get(self.base + ANSWERS_AT, timeout=2).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.05)
        raise RuntimeError(f"serve did not answer within {timeout_s:.0f} s:\n{self.output()}")

    def output(self) -> str:
        """Everything the starts printed so far, in order."""
        return "".join(p.read_text() for p in sorted(self.folder.glob("serve-*.out")))

    def kill(self) -> None:
        """SIGKILL: a crash, nothing cleaned up."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=30)

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 15.0) -> None:
        """Stop it with ``sig`` (Ctrl+C), killing it if it has not exited within ``timeout_s``."""
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
