"""A small client of Prolific's researcher API v1, with httpx.

Every request carries ``Authorization: Token <PROLIFIC_TOKEN>`` (docs: "API fundamentals",
https://docs.prolific.com/documentation/get-started/api-fundamentals). A 429 is retried after its
``Retry-After`` (Prolific rate-limits the Studies API: https://docs.prolific.com/api-reference/studies),
a 5xx or a dropped connection after a growing back-off; any other 4xx stops at once with the API's
own message (its field messages included), because sending the same request again cannot help.

A request that moves money and is not idempotent (``pay_bonus``) is retried only on a 429 -- the
one answer that says the request was not taken -- never after a 5xx or a lost connection, when
Prolific may have acted on it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from email.utils import parsedate_to_datetime
from typing import Any

import httpx

__all__ = ["DEFAULT_URL", "ProlificAPI", "ProlificError"]

DEFAULT_URL = "https://api.prolific.com"
MAX_WAIT_S = 120.0
PAGE_SIZE = 100  # submissions per page (the API's default is 20)


class ProlificError(ValueError):
    """Prolific refused a request (its message), or could not be reached; says what to do."""

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


def _flatten(detail: Any, field: str = "") -> list[str]:
    """``{"reward": ["too low"], "x": {"y": ["z"]}}`` as ``["reward: too low", "x.y: z"]``."""
    if isinstance(detail, dict):
        return [m for k, v in detail.items() for m in _flatten(v, f"{field}.{k}" if field else str(k))]
    if isinstance(detail, list):
        return [m for v in detail for m in _flatten(v, field)]
    return [f"{field}: {detail}" if field else str(detail)]


def error_message(response: httpx.Response) -> str:
    """The API's own words: ``{"error": {"title", "detail"}}`` (Prolific's errors) or a plain
    field → messages object, whichever the body is; the raw text otherwise."""
    try:
        body = response.json()
    except ValueError:
        return response.text.strip()[:500] or response.reason_phrase
    error = body.get("error", body) if isinstance(body, dict) else body
    if isinstance(error, dict) and ("title" in error or "detail" in error):
        parts = [str(error["title"])] if error.get("title") else []
        detail = error.get("detail")
        parts += _flatten(detail) if detail not in (None, "", [], {}) else []
        return "; ".join(parts)
    return "; ".join(_flatten(error))


def _retry_after(response: httpx.Response, default: float) -> float:
    value = response.headers.get("Retry-After")
    if value is None:
        return default
    try:
        return min(max(float(value), 0.0), MAX_WAIT_S)
    except ValueError:
        try:
            when = parsedate_to_datetime(value).timestamp()
        except (TypeError, ValueError):
            return default
        return min(max(when - time.time(), 0.0), MAX_WAIT_S)


class ProlificAPI:
    """``request`` with the retry rules above; one method per endpoint leaderid uses.

    ``sleep`` and ``backoff_s`` are there so tests can see the waits without taking them."""

    def __init__(self, token: str, base_url: str = DEFAULT_URL, *, tries: int = 5,
                 backoff_s: float = 1.0, timeout_s: float = 30.0,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not token:
            raise ProlificError("PROLIFIC_TOKEN is not set: create an API token in Prolific "
                                "(Settings → API tokens) and export PROLIFIC_TOKEN=…")
        self.base_url = base_url.rstrip("/")
        self.tries = tries
        self.backoff_s = backoff_s
        self.sleep = sleep
        self.waits: list[float] = []
        self.http = httpx.Client(base_url=self.base_url, timeout=timeout_s,
                                 headers={"Authorization": f"Token {token}",
                                          "Accept": "application/json"})

    def close(self) -> None:
        self.http.close()

    def _wait(self, seconds: float) -> None:
        self.waits.append(seconds)
        self.sleep(seconds)

    def request(self, method: str, path: str, *, json: Any = None, params: dict | None = None,
                idempotent: bool = True) -> Any:
        for attempt in range(1, self.tries + 1):
            last = attempt == self.tries
            backoff = self.backoff_s * 2 ** (attempt - 1)
            try:
                response = self.http.request(method, path, json=json, params=params)
            except httpx.TransportError as exc:
                if not idempotent or last:
                    raise ProlificError(
                        f"could not reach Prolific at {self.base_url} ({exc.__class__.__name__}: "
                        f"{exc}){'' if idempotent else '; the request may have been received: check it in Prolific before trying again'}") from None
                self._wait(backoff)
                continue
            if response.status_code == 429 and not last:
                self._wait(_retry_after(response, backoff))
                continue
            if response.status_code >= 500 and idempotent and not last:
                self._wait(backoff)
                continue
            if response.status_code >= 400:
                raise ProlificError(self._refusal(method, path, response), response.status_code)
            if response.status_code == 204 or not response.content:
                return {}
            return response.json()
        raise AssertionError("unreachable")  # the last attempt returns or raises

    def _refusal(self, method: str, path: str, response: httpx.Response) -> str:
        said = error_message(response)
        if response.status_code == 401:
            return (f"Prolific refused the token (401: {said}); set PROLIFIC_TOKEN to a valid "
                    f"API token of your workspace (Prolific → Settings → API tokens)")
        if response.status_code == 429:
            return f"Prolific's rate limit (429) held after {self.tries} tries: {said}; wait and run again"
        return f"Prolific refused {method} {path} ({response.status_code}): {said}"

    def pages(self, path: str, params: dict[str, Any], page_size: int | None = None) -> Iterator[dict]:
        """Every item of a paginated list (``results``), following ``_links.next`` -- or the next
        ``page`` number while full pages come back (docs: "List submissions", page and page_size)."""
        page_size = page_size or PAGE_SIZE
        page = 1
        while True:
            body = self.request("GET", path, params={**params, "page": page, "page_size": page_size})
            results = body.get("results", [])
            yield from results
            links = body.get("_links")
            more = (bool((links.get("next") or {}).get("href")) if isinstance(links, dict)
                    else len(results) >= page_size)
            if not results or not more:
                return
            page += 1

    # ---------------------------------------------------------------------------- endpoints

    def create_study(self, payload: dict[str, Any]) -> dict[str, Any]:
        # POST /api/v1/studies/ -- "Create a draft study" (https://docs.prolific.com/api-reference/studies)
        return self.request("POST", "/api/v1/studies/", json=payload, idempotent=False)

    def study(self, study_id: str) -> dict[str, Any]:
        # GET /api/v1/studies/{id}/ -- "Retrieve a study" (https://docs.prolific.com/api-reference/studies)
        return self.request("GET", f"/api/v1/studies/{study_id}/")

    def transition_study(self, study_id: str, action: str) -> dict[str, Any]:
        # POST /api/v1/studies/{id}/transition/ {"action": PUBLISH|PAUSE|START|STOP}
        # (https://docs.prolific.com/api-reference/studies)
        return self.request("POST", f"/api/v1/studies/{study_id}/transition/", json={"action": action})

    def submission_counts(self, study_id: str) -> dict[str, int]:
        # GET /api/v1/studies/{id}/submissions/counts/ (https://docs.prolific.com/api-reference/studies)
        return self.request("GET", f"/api/v1/studies/{study_id}/submissions/counts/")

    def submissions(self, study_id: str) -> list[dict[str, Any]]:
        # GET /api/v1/submissions/?study=ID, paginated by page and page_size
        # (https://docs.prolific.com/api-reference/submissions/get-submissions)
        return list(self.pages("/api/v1/submissions/", {"study": study_id}))

    def bulk_approve(self, submission_ids: list[str]) -> dict[str, Any]:
        # POST /api/v1/submissions/bulk-approve/ {"submission_ids": [...]}: the variant the docs
        # recommend (https://docs.prolific.com/api-reference/submissions/bulk-approve-submissions)
        return self.request("POST", "/api/v1/submissions/bulk-approve/",
                            json={"submission_ids": submission_ids})

    def reject(self, submission_id: str, message: str, category: str) -> dict[str, Any]:
        # POST /api/v1/submissions/{id}/transition/ {"action": "REJECT", "message" (>= 100
        # characters), "rejection_category"} (https://docs.prolific.com/api-reference/submissions/transition-submission)
        return self.request("POST", f"/api/v1/submissions/{submission_id}/transition/",
                            json={"action": "REJECT", "message": message,
                                  "rejection_category": category}, idempotent=False)

    def create_bonus(self, study_id: str, csv_bonuses: str) -> dict[str, Any]:
        # POST /api/v1/submissions/bonus-payments/ {"study_id", "csv_bonuses": "<id>,<amount>\n…"}
        # (amounts in the study's currency, e.g. 1.50); answers id and total_amount (in cents). It
        # pays nothing (https://docs.prolific.com/api-reference/bonuses/create-bonus-payments).
        return self.request("POST", "/api/v1/submissions/bonus-payments/",
                            json={"study_id": study_id, "csv_bonuses": csv_bonuses})

    def pay_bonus(self, bulk_id: str) -> dict[str, Any]:
        # POST /api/v1/bulk-bonus-payments/{id}/pay/ -- asynchronous and NOT idempotent: each call
        # pays again (https://docs.prolific.com/api-reference/bonuses/pay-bonus-payments).
        return self.request("POST", f"/api/v1/bulk-bonus-payments/{bulk_id}/pay/", idempotent=False)
