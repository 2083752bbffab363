"""Session tokens, CSRF tokens and pseudonymous ids.

A participant's browser holds a random session token (HttpOnly cookie); the database keeps only its
SHA-256. CSRF tokens are an HMAC of the session token under the site's secret, so they need no
storage and change when the session does. The start form of a direct link (no session yet) carries
a time-stamped HMAC instead.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import time

__all__ = [
    "csrf_for_session",
    "csrf_for_start",
    "hash_token",
    "media_alias",
    "media_etag",
    "media_expiry",
    "media_file_token",
    "media_signature",
    "new_public_id",
    "new_session_token",
    "new_token",
    "pseudonym",
    "same",
    "token_fingerprint",
    "verify_csrf_for_session",
    "verify_csrf_for_start",
    "verify_media_signature",
]

START_TOKEN_MAX_AGE_S = 24 * 3600
# Media URLs stay valid 6 to 12 hours and are the same within a 6-hour bucket (browser caching).
MEDIA_BUCKET_S = 6 * 3600


def new_session_token() -> str:
    return secrets.token_urlsafe(32)


def new_token() -> str:
    """An opaque 16-hex id (trial tokens)."""
    return secrets.token_hex(8)


def new_public_id() -> str:
    return secrets.token_hex(8)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def same(expected: str, given: str) -> bool:
    """Constant-time comparison that also takes text a client made up (any characters)."""
    return hmac.compare_digest(expected.encode(), given.encode("utf-8", "surrogatepass"))


def _mac(secret: str, message: str) -> str:
    return hmac.new(secret.encode(), message.encode(), hashlib.sha256).hexdigest()


def csrf_for_session(secret: str, session_token: str) -> str:
    return _mac(secret, "csrf:" + session_token)


def verify_csrf_for_session(secret: str, session_token: str, given: str | None) -> bool:
    return bool(given) and same(csrf_for_session(secret, session_token), given or "")


def csrf_for_start(secret: str, slug: str, now: float | None = None) -> str:
    stamp = str(int(now if now is not None else time.time()))
    return f"{stamp}.{_mac(secret, f'start:{slug}:{stamp}')}"


def verify_csrf_for_start(secret: str, slug: str, given: str | None, now: float | None = None) -> bool:
    if not given or "." not in given:
        return False
    stamp, mac = given.split(".", 1)
    if not (stamp.isascii() and stamp.isdigit()):
        return False
    age = (now if now is not None else time.time()) - int(stamp)
    if not 0 <= age <= START_TOKEN_MAX_AGE_S:
        return False
    return same(_mac(secret, f"start:{slug}:{stamp}"), mac)


def media_expiry(now: float | None = None) -> int:
    current = int(now if now is not None else time.time())
    return (current // MEDIA_BUCKET_S + 2) * MEDIA_BUCKET_S


def _alias_pad(secret: str, slug: str, nonce: str) -> int:
    return int(_mac(secret, f"media-alias-pad:{slug}:{nonce}")[:16], 16)


def media_alias(secret: str, slug: str, trial_token: str, kind: str, file_token: str) -> str:
    """The name one participant's browser knows a stimulus file by: 32 hex digits, a nonce from
    that participant's trial (random per participant) and the file's 16-hex token masked with a
    pad keyed by the site's secret and the nonce. Two participants never see the same name for one
    file, and a name says nothing about the file without the secret; the server unmasks it
    (``media_file_token``) without a database lookup."""
    nonce = _mac(secret, f"media-alias-nonce:{slug}:{trial_token}:{kind}")[:16]
    return nonce + format(int(file_token, 16) ^ _alias_pad(secret, slug, nonce), "016x")


def media_file_token(secret: str, slug: str, alias: str) -> str:
    """The file token behind a ``media_alias`` (32 lower-case hex digits)."""
    nonce, masked = alias[:16], alias[16:]
    return format(int(masked, 16) ^ _alias_pad(secret, slug, nonce), "016x")


def media_etag(secret: str, slug: str, alias_name: str, mtime_ns: int, size: int) -> str:
    """The ETag of a media file as one participant gets it: it changes with the file, and differs
    between participants (it covers their alias of it)."""
    return _mac(secret, f"media-etag:{slug}:{alias_name}:{mtime_ns}:{size}")[:32]


def media_signature(secret: str, slug: str, name: str, expiry: int, session_token: str) -> str:
    """Binds a media file to one participant session: only that browser's cookie matches it."""
    return _mac(secret, f"media:{slug}:{name}:{expiry}:{hash_token(session_token)}")[:32]


def verify_media_signature(secret: str, slug: str, name: str, expiry: str | None,
                           signature: str | None, session_token: str | None,
                           now: float | None = None) -> bool:
    if not (expiry and signature and session_token and expiry.isascii() and expiry.isdigit()):
        return False
    if int(expiry) < (now if now is not None else time.time()):
        return False
    expected = media_signature(secret, slug, name, int(expiry), session_token)
    return same(expected, signature)


def token_fingerprint(secret: str, researcher_token: str) -> str:
    """What a researcher sign-in remembers of the token it was made with (not the token itself)."""
    return _mac(secret, "researcher-token:" + researcher_token)


def pseudonym(secret: str, value: str) -> str:
    """A keyed hash of an identifier, for exports that must not carry the identifier itself."""
    return _mac(secret, "pid:" + value)[:16]
