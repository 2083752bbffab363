"""A local fake of Prolific's researcher API v1, served for real (uvicorn on 127.0.0.1 in a
thread) so that leaderid's client is tested over HTTP: the endpoints leaderid uses, their 400
validation errors with field messages, 401 for a wrong token, 429 with ``Retry-After`` and the
pagination of submissions.

Like Prolific, paying a bulk bonus payment twice pays twice: the fake keeps every pay call and
adds each bonus to its submission's ``bonus_payments`` (cents), so a test sees exactly what a
double payment would have cost. Participants join and finish through ``join``/``finish`` (what
Prolific does when someone takes the study and comes back with the completion code).
"""

from __future__ import annotations

import itertools
import secrets
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from tests.app.live_server import serve_in_thread

TOKEN = "fake-prolific-token"
PLACEHOLDERS = ("{{%PROLIFIC_PID%}}", "{{%STUDY_ID%}}", "{{%SESSION_ID%}}")
MIN_CENTS_PER_HOUR = 600
STUDY_MOVES = {"PUBLISH": ({"UNPUBLISHED"}, "ACTIVE"), "PAUSE": ({"ACTIVE"}, "PAUSED"),
               "START": ({"PAUSED"}, "ACTIVE"), "STOP": ({"ACTIVE", "PAUSED"}, "COMPLETED")}


@dataclass
class FakeProlific:
    studies: dict[str, dict[str, Any]] = field(default_factory=dict)
    submissions: dict[str, dict[str, Any]] = field(default_factory=dict)
    bulk_bonuses: dict[str, dict[str, Any]] = field(default_factory=dict)
    pay_calls: list[str] = field(default_factory=list)
    requests: list[tuple[str, str]] = field(default_factory=list)
    created: list[dict[str, Any]] = field(default_factory=list)   # create-study bodies as sent
    throttle: list[int] = field(default_factory=list)              # Retry-After of the next 429s
    fail_next: list[int] = field(default_factory=list)             # statuses (5xx) to answer next
    base_url: str = ""

    # -- what participants do on Prolific -----------------------------------------------------
    def join(self, study_id: str, pid: str | None = None) -> dict[str, Any]:
        sub = {"id": secrets.token_hex(12), "participant_id": pid or secrets.token_hex(12),
               "study_id": study_id, "status": "ACTIVE", "study_code": None,
               "started_at": "2026-12-24T12:00:00Z", "completed_at": None, "bonus_payments": []}
        self.submissions[sub["id"]] = sub
        return sub

    def finish(self, submission_id: str, code: str | None) -> None:
        sub = self.submissions[submission_id]
        sub.update(status="AWAITING REVIEW", study_code=code, completed_at="2026-12-24T12:30:00Z")

    def set_status(self, submission_id: str, status: str) -> None:
        self.submissions[submission_id]["status"] = status

    def paid_to(self) -> dict[str, int]:
        """Bonus cents each submission has received in all."""
        return {s: sum(sub["bonus_payments"]) for s, sub in self.submissions.items() if sub["bonus_payments"]}


def _error(status: int, title: str, detail: Any) -> JSONResponse:
    return JSONResponse({"error": {"status": status, "title": title, "detail": detail}}, status_code=status)


def _invalid(detail: dict[str, list[str]]) -> JSONResponse:
    return _error(400, "Request validation failed", detail)


def _validate_study(body: dict[str, Any]) -> dict[str, list[str]]:
    errors: dict[str, list[str]] = {}
    for key in ("name", "description", "external_study_url"):
        if not isinstance(body.get(key), str) or not body[key].strip():
            errors[key] = ["This field is required."]
    url = body.get("external_study_url") or ""
    if url and (not url.startswith(("https://", "http://")) or any(p not in url for p in PLACEHOLDERS)):
        errors["external_study_url"] = ["Enter a valid URL with the PROLIFIC_PID, STUDY_ID and SESSION_ID placeholders."]
    if body.get("prolific_id_option") not in ("url_parameters", "question", "not_required"):
        errors["prolific_id_option"] = ['"url_parameters", "question" or "not_required".']
    codes = body.get("completion_codes")
    if not isinstance(codes, list) or not codes or not all(
            isinstance(c, dict) and c.get("code") and c.get("code_type") and c.get("actions") for c in codes):
        errors["completion_codes"] = ["At least one completion code with code, code_type and actions."]
    for key in ("total_available_places", "reward", "estimated_completion_time"):
        if not isinstance(body.get(key), int) or isinstance(body.get(key), bool) or body[key] < 1:
            errors[key] = ["A whole number, at least 1."]
    if "reward" not in errors and "estimated_completion_time" not in errors:
        per_hour = body["reward"] * 60 / body["estimated_completion_time"]
        if per_hour < MIN_CENTS_PER_HOUR:
            errors["reward"] = [f"The reward per hour must be at least {MIN_CENTS_PER_HOUR / 100:.2f}; "
                                f"this study pays {per_hour / 100:.2f} per hour."]
    if body.get("device_compatibility") is not None and not set(body["device_compatibility"]) <= {
            "desktop", "tablet", "mobile"}:
        errors["device_compatibility"] = ["desktop, tablet or mobile."]
    return errors


def build_app(fake: FakeProlific) -> FastAPI:
    app = FastAPI()
    ids = (f"{n:024x}" for n in itertools.count(0xA0000))

    @app.middleware("http")
    async def gate(request: Request, call_next: Any) -> Any:
        fake.requests.append((request.method, request.url.path))
        if request.headers.get("Authorization") != f"Token {TOKEN}":
            return _error(401, "Unauthorized", "Invalid token.")
        if fake.throttle:
            return JSONResponse({"error": {"status": 429, "title": "Too many requests"}}, status_code=429,
                                headers={"Retry-After": str(fake.throttle.pop(0))})
        if fake.fail_next:
            status = fake.fail_next.pop(0)
            return _error(status, "Server error", "Try again later.")
        return await call_next(request)

    @app.post("/api/v1/studies/")
    async def create_study(request: Request) -> Any:
        body = await request.json()
        fake.created.append(body)
        errors = _validate_study(body)
        if errors:
            return _invalid(errors)
        study = {**body, "id": next(ids), "status": "UNPUBLISHED"}
        fake.studies[study["id"]] = study
        return JSONResponse(study, status_code=201)

    @app.get("/api/v1/studies/{study_id}/")
    async def get_study(study_id: str) -> Any:
        if study_id not in fake.studies:
            return _error(404, "Not found", "No study with this id.")
        return fake.studies[study_id]

    @app.post("/api/v1/studies/{study_id}/transition/")
    async def transition(study_id: str, request: Request) -> Any:
        study = fake.studies.get(study_id)
        if study is None:
            return _error(404, "Not found", "No study with this id.")
        action = (await request.json()).get("action")
        if action not in STUDY_MOVES:
            return _invalid({"action": [f"{action!r} is not one of PUBLISH, PAUSE, START, STOP."]})
        allowed, after = STUDY_MOVES[action]
        if study["status"] not in allowed:
            return _invalid({"action": [f"A study in status {study['status']} cannot {action}."]})
        study["status"] = after
        return study

    @app.get("/api/v1/studies/{study_id}/submissions/counts/")
    async def counts(study_id: str) -> Any:
        return dict(Counter(s["status"] for s in fake.submissions.values() if s["study_id"] == study_id))

    @app.get("/api/v1/submissions/")
    async def list_submissions(request: Request, study: str | None = None, page: int = 1,
                               page_size: int = 20) -> Any:
        if not study:
            return _invalid({"study": ["A study id is required."]})
        if page < 1 or not 1 <= page_size <= 200:
            return _invalid({"page_size": ["1 to 200."]})
        mine = [s for s in fake.submissions.values() if s["study_id"] == study]
        chunk = mine[(page - 1) * page_size: page * page_size]
        more = page * page_size < len(mine)
        following = f"{fake.base_url}/api/v1/submissions/?study={study}&page={page + 1}&page_size={page_size}"
        return {"results": [dict(s) for s in chunk],
                "_links": {"next": {"href": following if more else None}}, "meta": {"count": len(mine)}}

    @app.post("/api/v1/submissions/bulk-approve/")
    async def bulk_approve(request: Request) -> Any:
        wanted = (await request.json()).get("submission_ids")
        if not isinstance(wanted, list) or not wanted:
            return _invalid({"submission_ids": ["A non-empty list of submission ids."]})
        wrong = [i for i in wanted if fake.submissions.get(i, {}).get("status") != "AWAITING REVIEW"]
        if wrong:
            return _invalid({"submission_ids": [f"Not awaiting review: {', '.join(wrong)}."]})
        for i in wanted:
            fake.submissions[i]["status"] = "APPROVED"
        return {"detail": "The request to bulk approve is being processed."}

    @app.post("/api/v1/submissions/{submission_id}/transition/")
    async def transition_submission(submission_id: str, request: Request) -> Any:
        sub = fake.submissions.get(submission_id)
        if sub is None:
            return _error(404, "Not found", "No submission with this id.")
        body = await request.json()
        if body.get("action") == "REJECT":
            errors = {}
            if len(body.get("message") or "") < 100:
                errors["message"] = ["A rejection needs a message of at least 100 characters."]
            if body.get("rejection_category") not in ("TOO_QUICKLY", "TOO_SLOWLY", "FAILED_INSTRUCTIONS",
                                                      "INCOMP_LONGIT", "FAILED_CHECK", "LOW_EFFORT",
                                                      "MALINGERING", "NO_CODE", "BAD_CODE", "NO_DATA",
                                                      "UNSUPP_DEVICE", "OTHER"):
                errors["rejection_category"] = ["Not a rejection category."]
            if errors:
                return _invalid(errors)
        if body.get("action") not in ("APPROVE", "REJECT") or sub["status"] != "AWAITING REVIEW":
            return _invalid({"action": [f"Cannot {body.get('action')} a submission in status {sub['status']}."]})
        sub["status"] = "APPROVED" if body["action"] == "APPROVE" else "REJECTED"
        return dict(sub)

    @app.post("/api/v1/submissions/bonus-payments/")
    async def set_up_bonuses(request: Request) -> Any:
        body = await request.json()
        study_id, text = body.get("study_id"), body.get("csv_bonuses") or ""
        if study_id not in fake.studies:
            return _invalid({"study_id": ["No study with this id."]})
        rows, wrong = [], []
        for line in filter(None, (x.strip() for x in text.splitlines())):
            key, _, amount = line.partition(",")
            try:
                value = Decimal(amount)
            except InvalidOperation:
                return _invalid({"csv_bonuses": [f"{line!r}: the amount is not a decimal."]})
            if value <= 0 or value != value.quantize(Decimal("0.01")):
                return _invalid({"csv_bonuses": [f"{line!r}: a positive amount with at most two decimals."]})
            sub = fake.submissions.get(key) or next(
                (s for s in fake.submissions.values() if s["participant_id"] == key and s["study_id"] == study_id), None)
            if sub is None or sub["study_id"] != study_id:
                wrong.append(key)
            else:
                rows.append((sub["id"], int(value * 100)))
        if wrong or not rows:
            return _invalid({"csv_bonuses": [f"Not in this study: {', '.join(wrong)}." if wrong else "No bonuses."]})
        total = sum(c for _, c in rows)
        made = {"id": next(ids), "study": study_id, "amount": total, "fees": round(total * 0.333),
                "total_amount": total + round(total * 0.333), "rows": rows}
        fake.bulk_bonuses[made["id"]] = made
        return JSONResponse({k: v for k, v in made.items() if k != "rows"}, status_code=201)

    @app.post("/api/v1/bulk-bonus-payments/{bulk_id}/pay/")
    async def pay(bulk_id: str) -> Any:
        made = fake.bulk_bonuses.get(bulk_id)
        if made is None:
            return _error(404, "Not found", "No bulk bonus payment with this id.")
        fake.pay_calls.append(bulk_id)  # not idempotent, like Prolific: every call pays
        for sub_id, amount in made["rows"]:
            fake.submissions[sub_id]["bonus_payments"].append(amount)
        return JSONResponse({}, status_code=202)

    return app


@contextmanager
def fake_prolific() -> Iterator[FakeProlific]:
    """The fake, served on a free port for the block (``fake.base_url``)."""
    fake = FakeProlific()
    with serve_in_thread(build_app(fake)) as base:
        fake.base_url = base
        yield fake
