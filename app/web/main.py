"""``create_app()``: the FastAPI application of the study site.

Routers: participant pages (``pages``), the participant API (``api``), stimulus files (``media``),
researcher pages (``researcher``). ``uvicorn --factory app.web.main:create_app`` reads the settings
from the environment; ``leaderid serve`` migrates and syncs the studies first.
"""

from __future__ import annotations

import time

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.participant import api, media, pages
from app.participant.entry import DEV_SUBMIT_HOSTS, submit_hosts
from app.paths import STATIC_DIR, require_dir
from app.probe import downloads as probe_downloads
from app.probe import socket as probe_socket
from app.probe.loop import ProbeLoop
from app.researcher import landing as researcher
from app.researcher import study_pages as research
from app.researcher.worker_gate import GiveWay
from app.settings import Settings, get_settings
from app.storage.db import Database
from app.web import errors
from app.web.limits import BodySizeLimit, SameOriginWrites
from app.web.site import Site

__all__ = ["content_security_policy", "create_app"]

CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "media-src 'self'; connect-src 'self'; object-src 'none'; base-uri 'none'; "
       "frame-ancestors 'self' https://*.mturk.com")


def content_security_policy(settings: Settings) -> str:
    """The CSP of every response: forms may go to this site and to the MTurk hosts the completion
    form may be posted to (``form-action``), nowhere else."""
    targets = []
    for host in submit_hosts(settings.turk_submit_hosts, settings.is_development):
        targets.append(f"https://{host}")
        if host in DEV_SUBMIT_HOSTS:
            targets += [f"https://{host}:*", f"http://{host}", f"http://{host}:*"]
    return f"{CSP}; form-action 'self' {' '.join(targets)}"


class SecurityHeaders:
    """Headers for every response; dynamic responses are never cached by the browser or a proxy.
    ``Server-Timing`` says how long the server took (load tests separate it from client delays)."""

    def __init__(self, app: ASGIApp, csp: str = CSP) -> None:
        self.app = app
        self.csp = csp.encode()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        started = time.perf_counter()

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                took = (time.perf_counter() - started) * 1000
                headers.append((b"server-timing", f"app;dur={took:.1f}".encode()))
                names = {k.lower() for k, _ in headers}
                extra = [(b"x-content-type-options", b"nosniff"),
                         (b"referrer-policy", b"same-origin"),
                         (b"content-security-policy", self.csp)]
                if b"cache-control" not in names:
                    extra.append((b"cache-control", b"no-store"))
                headers += [(k, v) for k, v in extra if k not in names]
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)


def create_app(settings: Settings | None = None, db: Database | None = None) -> FastAPI:
    settings = settings or get_settings()
    own_process = db is None  # uvicorn --factory / --workers: a serving process of its own
    if own_process:
        from app.logs import setup_logging

        setup_logging(settings)
    db = db or Database(settings.resolved_database_url(), pool_size=settings.db_pool_size,
                        max_overflow=settings.db_max_overflow)
    app = FastAPI(title="leaderid study site", docs_url=None, redoc_url=None,
                  openapi_url="/openapi.json" if settings.is_development else None)
    app.state.site = Site.create(settings, db)
    # The monitor's worker process (app/researcher/monitor_cache.py) ends with the app.
    app.router.on_shutdown.append(app.state.site.monitor.close)
    errors.install(app)
    app.include_router(pages.router)
    app.include_router(api.router)
    app.include_router(media.router)
    app.include_router(researcher.router)
    app.include_router(research.router)  # study monitor and exports (sign-in required)
    app.state.researcher_help = lambda base: researcher.help_text(app.state.site, base)
    app.include_router(probe_downloads.router)  # a probe trial's record (researchers only)
    static = require_dir(STATIC_DIR, "static")
    app.include_router(probe_socket.router)  # probe trials' socket and review replay
    app.state.probe = ProbeLoop(settings.data_dir)  # this process's loop of live probe trials
    app.mount("/static", StaticFiles(directory=str(static)), name="static")

    @app.get("/favicon.ico", include_in_schema=False)
    async def favicon() -> FileResponse:
        # Pages name /static/favicon.svg; this answers browsers (and tabs) that ask here anyway.
        return FileResponse(static / "favicon.svg", media_type="image/svg+xml",
                            headers={"Cache-Control": "public, max-age=86400"})

    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(SameOriginWrites, public_url=settings.public_url)
    app.add_middleware(SecurityHeaders, csp=content_security_policy(settings))
    # Outermost: the monitor's worker is paused for the whole of a participant's request.
    app.add_middleware(GiveWay, gate=app.state.site.monitor.gate)
    if own_process:
        from app.logs import freeze_startup_objects

        freeze_startup_objects()
    return app
