"""Limits that keep a bot (or a mistake) from hurting a running study.

- ``BodySizeLimit``: an ASGI middleware that answers 413 to a request whose body is larger than
  ``LEADERID_MAX_BODY_BYTES`` (256 KiB by default; the largest real request, a questionnaire, is a
  few KiB), whether it announces its length or streams it, before the app reads any of it.
- ``RateLimiter``: new participant sessions per network address (``LEADERID_ENTRY_RATE_LIMIT`` per
  ``LEADERID_ENTRY_RATE_WINDOW_S``, 30 per hour by default; 0 turns it off), so one machine cannot
  fill a study's conditions with made-up worker ids. Returning participants are never limited.
  IPv6 addresses count per /64 (what one host usually gets). The counts live in the process, so
  with ``--workers N`` each worker would keep its own and N times the limit would get through:
  with ``LEADERID_REDIS_URL`` set, ``SharedRateLimiter`` keeps them in Redis instead (the ``limits``
  library's moving window), one count for every worker. Behind a reverse proxy the proxy must pass the client's
  address (``X-Forwarded-For``; uvicorn trusts it from 127.0.0.1, see ``FORWARDED_ALLOW_IPS``),
  or every participant would share the proxy's.
- ``SameOriginWrites``: an ASGI middleware that refuses (403) every state-changing request
  (POST, PUT, PATCH, DELETE) a browser says came from another site: ``Sec-Fetch-Site`` is
  ``cross-site`` or ``same-site``, or ``Origin`` names another origin (or ``null``). Inside MTurk's
  frame the study's own forms and scripts post to their own origin, so they pass; a page elsewhere
  that posts to the study (over plain HTTP the session cookie stays behind, and ``/start`` would
  otherwise hand the browser a fresh session in place of the participant's) is refused. Requests
  without either header (scripts, old browsers) are left to the CSRF tokens.
"""


from __future__ import annotations

import ipaddress
import threading
import time
from collections import OrderedDict, deque
from urllib.parse import urlsplit

from starlette.requests import Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.errors import ServiceError

__all__ = ["BodySizeLimit", "RateLimiter", "SameOriginWrites", "SharedRateLimiter", "TooLarge",
           "TooManyEntries", "address_key", "make_limiter", "same_origin"]


class TooLarge(ServiceError):
    status_code = 413


class TooManyEntries(ServiceError):
    status_code = 429


def address_key(host: str | None) -> str:
    """The bucket of a client address: IPv4 as is, IPv6 by its /64 network."""
    if not host:
        return "unknown"
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return host
    if isinstance(address, ipaddress.IPv6Address):
        if address.ipv4_mapped is not None:
            return str(address.ipv4_mapped)
        return str(ipaddress.IPv6Network(f"{address}/64", strict=False))
    return str(address)


class RateLimiter:
    """At most ``limit`` events per ``window_s`` seconds per key (a sliding window)."""

    def __init__(self, limit: int, window_s: float, max_keys: int = 100_000) -> None:
        self.limit = limit
        self.window_s = window_s
        self.max_keys = max_keys
        self._events: OrderedDict[str, deque[float]] = OrderedDict()
        self._lock = threading.Lock()

    @property
    def enabled(self) -> bool:
        return self.limit > 0

    def _recent(self, key: str, now: float) -> deque[float]:
        events = self._events.setdefault(key, deque())
        self._events.move_to_end(key)
        while events and events[0] <= now - self.window_s:
            events.popleft()
        return events

    def allow(self, key: str, now: float | None = None) -> bool:
        """Count one event for ``key`` if it is within the limit; False (nothing counted) if not."""
        if not self.enabled:
            return True
        now = time.monotonic() if now is None else now
        with self._lock:
            events = self._recent(key, now)
            if len(events) >= self.limit:
                return False
            events.append(now)
            while len(self._events) > self.max_keys:
                self._events.popitem(last=False)
            return True

    def retry_after(self, key: str, now: float | None = None) -> int:
        """Seconds until ``key`` may have one more event."""
        now = time.monotonic() if now is None else now
        with self._lock:
            events = self._recent(key, now)
            if len(events) < self.limit or not events:
                return 0
            return max(1, int(events[0] + self.window_s - now + 0.999))


class SharedRateLimiter:
    """``RateLimiter``'s interface, with the counts in Redis (``limits``' moving window), so that
    every server process of a site counts against one limit. ``name`` keeps two limits apart.

    Should Redis stop answering while the site runs, the limit falls back to this process's own
    counts (logged) rather than refusing participants or answering 500.
    """

    def __init__(self, url: str, name: str, limit: int, window_s: float, prefix: str = "leaderid",
                 timeout_s: float = 0.5) -> None:
        from limits import RateLimitItemPerSecond
        from limits.storage import storage_from_string
        from limits.strategies import MovingWindowRateLimiter

        self.limit = limit
        self.window_s = window_s
        self.name = name
        self.url = url
        self._item = RateLimitItemPerSecond(max(limit, 1), max(1, round(window_s)))
        self._storage = storage_from_string(url, key_prefix=prefix, wrap_exceptions=True,
                                            socket_timeout=timeout_s,
                                            socket_connect_timeout=timeout_s)
        self._limiter = MovingWindowRateLimiter(self._storage)
        self._fallback = RateLimiter(limit, window_s)
        self._warned = False

    @property
    def enabled(self) -> bool:
        return self.limit > 0

    def check(self) -> bool:
        """Whether Redis answers (``storage.check``)."""
        try:
            return bool(self._storage.check())
        except Exception:  # noqa: BLE001 - unreachable, refused, wrong address: all "no"
            return False

    def _down(self, exc: Exception) -> None:
        if not self._warned:
            import logging

            logging.getLogger("leaderid.web").error(
                "Redis at %s did not answer (%s); the %s limit counts in this process only until "
                "it does", self.url.split("@")[-1], exc, self.name)
            self._warned = True

    def allow(self, key: str, now: float | None = None) -> bool:
        if not self.enabled:
            return True
        from limits.errors import StorageError

        try:
            allowed = self._limiter.hit(self._item, self.name, key)
        except (StorageError, OSError) as exc:
            self._down(exc)
            return self._fallback.allow(key, now)
        self._warned = False
        return bool(allowed)

    def retry_after(self, key: str, now: float | None = None) -> int:
        if not self.enabled:
            return 0
        from limits.errors import StorageError

        try:
            stats = self._limiter.get_window_stats(self._item, self.name, key)
        except (StorageError, OSError) as exc:
            self._down(exc)
            return self._fallback.retry_after(key, now)
        if stats.remaining > 0:
            return 0
        return max(1, int(stats.reset_time - time.time() + 0.999))


def make_limiter(redis_url: str | None, name: str, limit: int, window_s: float,
                 prefix: str = "leaderid") -> RateLimiter | SharedRateLimiter:
    """The limit in Redis when a Redis URL is set (checked now: a wrong one stops the start with
    a message), else in this process."""
    if not redis_url:
        return RateLimiter(limit, window_s)
    shared = SharedRateLimiter(redis_url, name, limit, window_s, prefix)
    if limit > 0 and not shared.check():
        raise ValueError(f"LEADERID_REDIS_URL is set, but Redis at {redis_url.split('@')[-1]} does "
                         f"not answer; start Redis, or unset LEADERID_REDIS_URL to keep the "
                         f"per-address limits in each server process")
    return shared


class BodySizeLimit:
    """413 for a request body over ``max_bytes`` (announced or streamed)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, size: str) -> None:
        from app.web.errors import respond

        request = Request(scope, receive)
        message = (f"The request is too large ({size}); this site accepts at most "
                   f"{self.max_bytes} bytes.")
        await respond(request, 413, message, "Too large")(scope, receive, send)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or self.max_bytes <= 0:
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None:
            if not length.isdigit() or int(length) > self.max_bytes:
                await self._refuse(scope, receive, send, f"{length.decode('latin-1')[:20]} bytes")
                return
            await self.app(scope, receive, send)
            return
        if b"transfer-encoding" not in headers:
            await self.app(scope, receive, send)
            return
        # A streamed body: read it (up to the limit) before the app sees any of it.
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                break
            size += len(message.get("body", b""))
            if size > self.max_bytes:
                await self._refuse(scope, receive, send, f"more than {self.max_bytes} bytes")
                return
            chunks.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(chunks), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
DEFAULT_PORTS = {"http": "80", "https": "443"}


def _netloc(scheme: str, netloc: str) -> str:
    """``host:port`` in lower case, with the scheme's default port left out."""
    netloc = netloc.lower()
    default = DEFAULT_PORTS.get(scheme)
    if default and netloc.endswith(":" + default):
        netloc = netloc[: -len(default) - 1]
    return netloc


def same_origin(origin: str, host_header: str | None, scheme: str, public_url: str | None) -> bool:
    """Whether an ``Origin`` header names this site (the Host the request was sent to, or the
    configured public URL)."""
    try:
        parts = urlsplit(origin)
    except ValueError:
        return False
    if parts.scheme not in DEFAULT_PORTS or not parts.netloc or parts.path or parts.query:
        return False
    mine = _netloc(parts.scheme, parts.netloc)
    ours = set()
    if host_header:
        ours.add(_netloc(parts.scheme, host_header))
        ours.add(_netloc(scheme, host_header))
    if public_url:
        public = urlsplit(public_url)
        ours.add(_netloc(public.scheme, public.netloc))
    return mine in ours


class SameOriginWrites:
    """403 for a state-changing request that a browser marks as sent from another site."""

    def __init__(self, app: ASGIApp, public_url: str | None = None) -> None:
        self.app = app
        self.public_url = public_url

    def _cross_site(self, scope: Scope) -> str | None:
        headers = {}
        for key, value in scope.get("headers") or []:
            headers.setdefault(key, value.decode("latin-1"))
        fetch_site = headers.get(b"sec-fetch-site")
        if fetch_site is not None and fetch_site.lower() in ("cross-site", "same-site"):
            return f"Sec-Fetch-Site: {fetch_site}"
        origin = headers.get(b"origin")
        if origin is not None and not same_origin(origin, headers.get(b"host"),
                                                  scope.get("scheme", "http"), self.public_url):
            return f"Origin: {origin[:100]}"
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") not in WRITE_METHODS:
            await self.app(scope, receive, send)
            return
        reason = self._cross_site(scope)
        if reason is None:
            await self.app(scope, receive, send)
            return
        import logging

        from app.errors import Msg
        from app.web.errors import respond

        logging.getLogger("leaderid.web").warning("refused a cross-site %s %s (%s)",
                                                  scope.get("method"), scope.get("path"), reason)
        request = Request(scope, receive)
        await respond(request, 403, Msg.CROSS_SITE, "Refused")(scope, receive, send)
