"""Error responses: JSON ``{"detail": ...}`` for the API, a friendly page for people; never a
traceback. A database that cannot be reached gives 503 with Retry-After (the page retries itself)."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError, OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response

from app.errors import ServiceError

log = logging.getLogger("leaderid.web")

RETRY_AFTER_S = 5
DB_DOWN = "The study's database is not reachable for the moment; your answers so far are safe. Retrying…"
INTERNAL = ("Something went wrong on our side. Your answers so far are saved; please reload the "
            "page in a moment.")
HTTP_MESSAGES = {404: "There is nothing at this address; check the link you were given.",
                 405: "This address does not accept that kind of request.",
                 413: "The request is too large."}


def _wants_json(request: Request) -> bool:
    path = request.url.path
    return "/api/" in path or "/media/" in path or path.startswith("/researcher/api")


def _page(request: Request, status: int, heading: str, message: str, retry: bool = False) -> Response:
    site = getattr(request.app.state, "site", None)
    headers = {"Retry-After": str(RETRY_AFTER_S)} if retry else None
    if site is None:
        return Response(message, status_code=status, media_type="text/plain", headers=headers)
    response = site.templates.TemplateResponse(
        request, "error.html", {"heading": heading, "message": message, "retry": retry,
                                "retry_after": RETRY_AFTER_S, "participant": None},
        status_code=status, headers=headers)
    return response


def respond(request: Request, status: int, message: str, heading: str = "Sorry",
            retry: bool = False) -> Response:
    if _wants_json(request):
        headers = {"Retry-After": str(RETRY_AFTER_S)} if retry else None
        return JSONResponse({"detail": message}, status_code=status, headers=headers)
    return _page(request, status, heading, message, retry)


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = [str(p) for p in err.get("loc", ()) if p not in ("body", "query", "path", "header")]
        where = ".".join(loc) or "request body"
        message = err.get("msg", "invalid")
        if "input" in err and err.get("type") not in ("missing", "json_invalid"):
            given = repr(err["input"])
            message += f" (got {given[:60]})"
        parts.append(f"{where}: {message}")
    return "; ".join(parts) or "the request is not valid"


def install(app: FastAPI) -> None:
    @app.exception_handler(ServiceError)
    async def _service(request: Request, exc: ServiceError) -> Response:
        return respond(request, exc.status_code, exc.message)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> Response:
        return respond(request, 422, _validation_message(exc), "Please check your answer")

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> Response:
        message = HTTP_MESSAGES.get(exc.status_code) or str(exc.detail)
        return respond(request, exc.status_code, message)

    @app.exception_handler(OperationalError)
    async def _db_down(request: Request, exc: OperationalError) -> Response:
        log.warning("database unavailable: %s", exc.orig)
        return respond(request, 503, DB_DOWN, "Please wait", retry=True)

    @app.exception_handler(DBAPIError)
    async def _db_error(request: Request, exc: DBAPIError) -> Response:
        if exc.connection_invalidated:
            return respond(request, 503, DB_DOWN, "Please wait", retry=True)
        log.exception("database error on %s", request.url.path)
        return respond(request, 500, INTERNAL)

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> Response:
        log.exception("unexpected error on %s", request.url.path)
        return respond(request, 500, INTERNAL)
