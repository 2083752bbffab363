"""The per-address limit on new sessions across server processes (issue 16, item 10): the real
``leaderid serve --workers 2`` on PostgreSQL, new MTurk sessions from one address until both worker
processes have refused some (the log names each refusal's process).

Without Redis each process counts on its own, so twice the limit gets through; with
``LEADERID_REDIS_URL`` the count is shared and exactly the limit gets through. Unit tests of the
Redis limiter itself (window, retry-after, a Redis that stops answering) are below."""

from __future__ import annotations

import re
import secrets
import signal
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from tests.app.live_server import ServeProcess, free_port, serve_environ
from tests.app.needs import REDIS_SERVER, missing, redis_url
from tests.app.scratch_db import empty_database
from tests.app.study_env import write_study_file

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


class Served(ServeProcess):
    """``python -m app.cli serve --workers 2`` on PostgreSQL with the limit ``LIMIT``, started."""

    def __init__(self, folder: Path, study: Path, database_url: str, redis: str | None) -> None:
        env = serve_environ(folder / "data", LEADERID_SECRET_KEY="workers-test-secret",
                            LEADERID_RESEARCHER_TOKEN="workers-test-researcher",
                            DATABASE_URL=database_url, LEADERID_ENTRY_RATE_LIMIT=str(LIMIT),
                            LEADERID_STUDY_FILES=f'["{study}"]', PYTHONPATH=str(ROOT))
        if redis:
            env.update(LEADERID_REDIS_URL=redis, LEADERID_REDIS_PREFIX="t" + secrets.token_hex(6))
        super().__init__(folder, ["--workers", "2", "--study", str(study)], env)
        self.start()

    def refusing_pids(self) -> set[str]:
        log = self.folder / "data" / "logs" / "site.log"
        return set(REFUSED.findall(log.read_text())) if log.is_file() else set()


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
    empty_database(pg_url)
    study = write_study_file(tmp_path / "study.toml", fake_set)
    served = Served(tmp_path, study, pg_url, redis)
    try:
        allowed, refused = _until_both_processes_refused(served)
    finally:
        served.stop(signal.SIGTERM, timeout_s=30)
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
