"""The per-address limit on new sessions across server processes (issue 16, item 10): the real
``leaderid serve --workers 2`` on PostgreSQL, new MTurk sessions from one address until both worker
processes have refused some (the log names each refusal's process).

Without Redis each process counts on its own, so twice the limit gets through; with
``LEADERID_REDIS_URL`` the count is shared and exactly the limit gets through. Unit tests of the
Redis limiter itself (window, retry-after, a Redis that stops answering) are below."""

from __future__ import annotations

import os
import re
import secrets
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from tests.app.conftest import _empty_pg, write_study_file
from tests.app.fakeset import free_port
from tests.app.needs import REDIS_SERVER, missing, redis_url

pytestmark = [pytest.mark.slow, pytest.mark.postgres]

ROOT = Path(__file__).resolve().parents[2]
LIMIT = 4
REFUSED = re.compile(r"\[pid (\d+)\]: refused a new session")


def _require_redis() -> str:
    url = redis_url(15)
    try:
        import redis

        redis.Redis.from_url(url, socket_connect_timeout=2, socket_timeout=2).ping()
    except Exception as exc:  # noqa: BLE001
        missing(f"Redis at {REDIS_SERVER} is not usable: {exc}")
    return url


class Served:
    """``python -m app.cli serve --workers 2`` in a subprocess."""

    def __init__(self, folder: Path, study: Path, database_url: str, redis: str | None) -> None:
        self.folder = folder
        self.port = free_port()
        env = {k: v for k, v in os.environ.items()
               if not k.startswith("LEADERID_") and k != "DATABASE_URL"}
        env.update(LEADERID_DATA_DIR=str(folder / "data"), LEADERID_SECRET_KEY="workers-test-secret",
                   LEADERID_RESEARCHER_TOKEN="workers-test-researcher", DATABASE_URL=database_url,
                   LEADERID_ENTRY_RATE_LIMIT=str(LIMIT), LEADERID_STUDY_FILES=f'["{study}"]',
                   PYTHONPATH=str(ROOT))
        if redis:
            env.update(LEADERID_REDIS_URL=redis, LEADERID_REDIS_PREFIX="t" + secrets.token_hex(6))
        self.out = (folder / "serve.out").open("w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port), "--workers", "2",
             "--study", str(study)], cwd=folder, env=env, stdout=self.out,
            stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, f"serve exited:\n{self.output()}"
            try:
                if httpx.get(f"{self.base}/static/style.css", timeout=2).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        raise AssertionError(f"serve did not answer within 120 s:\n{self.output()}")

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def output(self) -> str:
        self.out.flush()
        return (self.folder / "serve.out").read_text()

    def refusing_pids(self) -> set[str]:
        log = self.folder / "data" / "logs" / "site.log"
        return set(REFUSED.findall(log.read_text())) if log.is_file() else set()

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.out.close()


def _new_session(base: str) -> int:
    """One newcomer from MTurk, on a connection of its own (so either process may take it)."""
    worker = "W" + secrets.token_hex(6).upper()
    with httpx.Client(timeout=30) as client:
        response = client.get(f"{base}/study/test-study", params={
            "assignmentId": "A" + secrets.token_hex(6).upper(), "hitId": "HIT1",
            "workerId": worker, "turkSubmitTo": "https://workersandbox.mturk.com"})
    return response.status_code


def _until_both_processes_refused(served: Served) -> tuple[int, int]:
    """New sessions in parallel batches until both worker processes have refused at least one;
    returns (let in, refused)."""
    allowed = refused = 0
    with ThreadPoolExecutor(max_workers=8) as pool:
        for _ in range(12):  # at most 12 × 16 = 192 newcomers
            codes = list(pool.map(lambda _: _new_session(served.base), range(16)))
            assert set(codes) <= {200, 303, 429}, codes
            refused += codes.count(429)
            allowed += len(codes) - codes.count(429)
            time.sleep(0.2)  # the log line of the last refusal is written
            if len(served.refusing_pids()) >= 2:
                return allowed, refused
    raise AssertionError(f"only processes {served.refusing_pids()} refused anyone after "
                         f"{allowed + refused} newcomers:\n{served.output()}")


@pytest.mark.timeout(400)
@pytest.mark.parametrize("shared", [False, True], ids=["per-process", "redis"])
def test_new_session_limit_across_two_workers(shared: bool, tmp_path: Path, pg_url: str,
                                              fake_set: Path) -> None:
    redis = _require_redis() if shared else None
    _empty_pg(pg_url)
    study = write_study_file(tmp_path / "study.toml", fake_set)
    served = Served(tmp_path, study, pg_url, redis)
    try:
        allowed, refused = _until_both_processes_refused(served)
    finally:
        served.stop()
    assert len(served.refusing_pids()) == 2
    if shared:
        assert allowed == LIMIT, f"{allowed} new sessions got through two workers sharing a limit of {LIMIT}"
    else:
        # Each process let LIMIT through before refusing: the weakness Redis removes.
        assert allowed == 2 * LIMIT
    assert refused > 0


# --------------------------------------------------------------------------- the limiter itself

def test_shared_limiter_counts_in_redis() -> None:
    from app.web.limits import SharedRateLimiter

    url = _require_redis()
    prefix = "t" + secrets.token_hex(6)
    one = SharedRateLimiter(url, "entry", 3, 60, prefix)
    other = SharedRateLimiter(url, "entry", 3, 60, prefix)  # another process, the same Redis
    assert [one.allow("1.2.3.4"), other.allow("1.2.3.4"), one.allow("1.2.3.4")] == [True] * 3
    assert not one.allow("1.2.3.4") and not other.allow("1.2.3.4")
    assert 55 <= other.retry_after("1.2.3.4") <= 60 and 55 <= one.retry_after("1.2.3.4") <= 60
    assert one.allow("5.6.7.8")  # another address has its own count
    assert SharedRateLimiter(url, "sign-in", 3, 60, prefix).allow("1.2.3.4")  # another limit


def test_unreachable_redis_refuses_to_start_and_falls_back_while_running() -> None:
    from app.web.limits import SharedRateLimiter, make_limiter

    dead = f"redis://127.0.0.1:{free_port()}/0"
    with pytest.raises(ValueError, match="does not answer"):
        make_limiter(dead, "entry", 3, 60)
    assert make_limiter(dead, "entry", 0, 60).allow("x")  # no limit: nothing to ask Redis
    limiter = SharedRateLimiter(dead, "entry", 2, 60)  # as if Redis stopped after the start
    assert [limiter.allow("a"), limiter.allow("a"), limiter.allow("a")] == [True, True, False]
    assert limiter.retry_after("a") > 0
