"""What the site's answer to a bad request must look like: no 5xx, and a 4xx that says what was
wrong (a JSON ``detail`` for the API, media and downloads; a page with a heading for people),
never a traceback."""

from __future__ import annotations

import re
from typing import Any

__all__ = ["check_response"]

JSON_PATHS = re.compile(r"/api/|/media/")  # as app.web.errors answers them; the rest are pages
TRACEBACK = re.compile(r"Traceback|File \"/|sqlalchemy\.|psycopg\.|Internal Server Error")


def check_response(path: str, response: Any) -> str | None:
    """What is wrong with this response, or None."""
    status = response.status_code
    if status >= 500:
        return f"{status} {response.text[:300]}"
    if status < 400:
        return None
    if TRACEBACK.search(response.text[:20000]):
        return f"traceback-like text in a {status}: {response.text[:300]}"
    kind = response.headers.get("content-type", "")
    if response.request.method == "HEAD":
        return None  # no body by definition; the status says it
    if JSON_PATHS.search(path) or kind.startswith("application/json"):
        try:
            detail = response.json().get("detail")
        except (ValueError, AttributeError):
            return f"{status} without a JSON detail: {response.text[:200]}"
        if not isinstance(detail, str) or len(detail.strip()) < 8:
            return f"{status} with an empty or unclear detail: {response.text[:200]}"
        return None
    if "text/html" not in kind or "<h1>" not in response.text or TRACEBACK.search(response.text):
        return f"{status} page without a heading and message: {response.text[:200]}"
    return None
