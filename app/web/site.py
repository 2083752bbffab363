"""The running site's shared state (settings, database, study cache, templates) and request helpers."""

from __future__ import annotations

import asyncio
import hashlib
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, TypeVar

from fastapi import Request
from fastapi.templating import Jinja2Templates
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response

from app.errors import Msg, NotFound
from app.paths import STATIC_DIR, TEMPLATES_DIR
from app.researcher.monitor_cache import MonitorCache
from app.settings import Settings
from app.storage.db import Database
from app.storage.models import utcnow
from app.study.store import StudyContext, StudyRegistry
from app.web.limits import RateLimiter, SharedRateLimiter, make_limiter

__all__ = ["COOKIE_NAME", "Site", "get_site"]

T = TypeVar("T")
COOKIE_NAME = "leaderid_session"
COOKIE_MAX_AGE_S = 60 * 24 * 3600
WRITE_ATTEMPTS = 3


def _static_version() -> str:
    digest = hashlib.sha256()
    for path in sorted(STATIC_DIR.glob("*")):
        if path.is_file():
            digest.update(path.name.encode())
            digest.update(str(path.stat().st_mtime_ns).encode())
    return digest.hexdigest()[:10]


@dataclass
class Site:
    settings: Settings
    db: Database
    registry: StudyRegistry
    templates: Jinja2Templates
    secret: str
    entry_limiter: RateLimiter | SharedRateLimiter
    sign_in_limiter: RateLimiter | SharedRateLimiter
    monitor: MonitorCache
    # SQLite has one writer at a time: writers queue here, in arrival order, before taking a
    # thread (a thread lock wakes waiters in no particular order, which starved some for seconds).
    # On PostgreSQL every transaction queues at a gate of ``settings.db_concurrency`` places.
    # (One gate per event loop: a TestClient runs each client on a loop of its own.)
    _write_gates: dict[int, asyncio.Lock] = field(default_factory=dict, repr=False)
    _db_gates: dict[int, asyncio.Semaphore] = field(default_factory=dict, repr=False)

    @staticmethod
    def create(settings: Settings, db: Database) -> Site:
        templates = Jinja2Templates(directory=str(TEMPLATES_DIR))
        templates.env.globals["static_version"] = _static_version()
        secret = settings.secret()
        settings.researcher_secret()  # outside development: refuse to start without the token
        return Site(settings=settings, db=db, registry=StudyRegistry(), templates=templates,
                    secret=secret,
                    entry_limiter=make_limiter(settings.redis_url, "entry",
                                               settings.entry_rate_limit,
                                               settings.entry_rate_window_s, settings.redis_prefix),
                    sign_in_limiter=make_limiter(settings.redis_url, "sign-in", settings.sign_in_limit,
                                                 settings.sign_in_window_s, settings.redis_prefix),
                    monitor=MonitorCache(db.url, secret, settings.data_dir / "monitor",
                                         refresh_s=settings.monitor_refresh_s,
                                         duty=settings.monitor_duty,
                                         max_age_s=settings.monitor_max_age_s,
                                         export_max_age_s=settings.export_max_age_s,
                                         downloads=settings.download_concurrency,
                                         nice=settings.monitor_worker_nice,
                                         in_thread=settings.monitor_worker == "thread",
                                         give_way=settings.monitor_give_way))

    @staticmethod
    def now() -> datetime:
        return utcnow()

    async def write(self, fn: Callable[[Session], T]) -> T:
        """Run ``fn`` in a write transaction off the event loop; a unique-constraint race (two
        copies of one request at once) is retried so the second sees what the first stored."""
        async with self._gate(writing=True):
            return await run_in_threadpool(self._run, self.db.write, fn, WRITE_ATTEMPTS, True)

    async def read(self, fn: Callable[[Session], T]) -> T:
        async with self._gate(writing=False):
            return await run_in_threadpool(self._run, self.db.read, fn, 2, False)

    @staticmethod
    def _run(begin: Callable, fn: Callable[[Session], T], attempts: int, retry_integrity: bool) -> T:
        for attempt in range(attempts):
            last = attempt == attempts - 1
            try:
                with begin() as session:
                    return fn(session)
            except IntegrityError:
                if last or not retry_integrity:
                    raise
            except DBAPIError as exc:
                # A pooled connection that died (database restarted): the pool is renewed; try
                # again on a fresh one. Every write here is safe to repeat (idempotency keys,
                # first-stop-counts, issue-or-return the current trial).
                if last or not exc.connection_invalidated:
                    raise
        raise AssertionError("unreachable")

    def _gate(self, writing: bool) -> asyncio.Lock | asyncio.Semaphore | nullcontext:
        loop = id(asyncio.get_running_loop())
        if self.db.is_sqlite:
            return self._write_gates.setdefault(loop, asyncio.Lock()) if writing else nullcontext()
        places = self.settings.db_concurrency
        return self._db_gates.setdefault(loop, asyncio.Semaphore(places)) if places > 0 else nullcontext()

    def study(self, session: Session, slug: str) -> StudyContext:
        found = self.registry.get(session, slug)
        if found is None:
            raise NotFound(Msg.UNKNOWN_STUDY)
        return found

    def cookie_secure(self, request: Request) -> bool:
        if self.settings.cookie_secure is not None:
            return self.settings.cookie_secure
        return request.url.scheme == "https"

    def set_session_cookie(self, request: Request, response: Response, slug: str, token: str) -> None:
        secure = self.cookie_secure(request)
        # Over HTTPS the cookie must also work inside MTurk's cross-site iframe (SameSite=None,
        # partitioned); every state-changing request carries a CSRF token, so that is safe.
        response.set_cookie(COOKIE_NAME, token, max_age=COOKIE_MAX_AGE_S, path=f"/study/{slug}",
                            httponly=True, secure=secure, samesite="none" if secure else "lax")
        if secure:
            # Starlette's partitioned=True raises before Python 3.14; add the attribute ourselves.
            name, value = response.raw_headers[-1]
            if name == b"set-cookie" and value.startswith(COOKIE_NAME.encode() + b"="):
                response.raw_headers[-1] = (name, value + b"; Partitioned")

    def render(self, request: Request, name: str, context: dict[str, Any],
               status_code: int = 200) -> Response:
        return self.templates.TemplateResponse(request, name, context, status_code=status_code)


async def get_site(request: Request) -> Site:
    # async on purpose: FastAPI runs a plain-def dependency in the thread pool, a needless hop.
    return request.app.state.site
