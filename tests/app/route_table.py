"""The app's route table as the access tests walk it: every (method, path), the ones of included
routers too, and a route's path with test values for its parameters."""

from __future__ import annotations

import re
from typing import Any

__all__ = ["ABSENT_HERE", "PATH_VALUES", "fill", "routes"]

PATH_VALUES = {"slug": None, "name": "trials.csv", "trial_token": "0" * 16, "participant_id": "p0",
               "trial_index": "1"}
ABSENT_HERE = {"/researcher/studies/{slug}/probe/{participant_id}/{trial_index}.npz"}
"""Routes for an object the access tests' study does not have (it has no probe trials), so that the
signed-in researcher gets 404 there, not 200; tests/app/test_probe_exports.py downloads a real one."""


def routes(app: Any) -> list[tuple[str, str]]:
    """(method, path) of every route, the ones of included routers too; a WebSocket route's method
    is ``WEBSOCKET`` (an HTTP request to it finds nothing: the tests open a socket instead)."""
    from starlette.routing import WebSocketRoute

    try:
        from fastapi.routing import iter_route_contexts
    except ImportError:  # older FastAPI: the routes are flat
        contexts = app.routes
    else:
        contexts = list(iter_route_contexts(app.routes))
    found = []
    for route in contexts:
        path = getattr(route, "path", None)
        if path is None:
            continue
        if isinstance(getattr(route, "original_route", route), WebSocketRoute):
            found.append(("WEBSOCKET", path))
            continue
        for method in sorted(getattr(route, "methods", None) or {"GET"}):
            found.append((method, path))
    return found


def fill(path: str, slug: str) -> str:
    """``path`` with ``slug`` and the ``PATH_VALUES`` in place of its parameters."""
    def value(match: re.Match) -> str:
        name = match.group(1)
        assert name in PATH_VALUES, (f"route {path}: no test value for the path parameter "
                                     f"{{{name}}}; add one to PATH_VALUES")
        return slug if name == "slug" else PATH_VALUES[name]
    return re.sub(r"{(\w+)(?::\w+)?}", value, path)
