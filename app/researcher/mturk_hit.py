"""The MTurk HIT and its answers as data, built and read without a call to AWS.

That is the ExternalQuestion XML, the qualification requirements, request tokens, the requester
annotation, the worker's link, dollar amounts and the fields a submitted assignment's form posted;
``app.researcher.mturk`` sends them.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal, InvalidOperation
from typing import Any
from urllib.parse import urlsplit
from xml.sax.saxutils import escape

from app.study.store import StudyContext

__all__ = ["APPROVAL_RATE_QUALIFICATION", "CODE_FIELD", "EXTERNAL_QUESTION_SCHEMA",
           "LOCALE_QUALIFICATION", "HitSpec", "annotation", "check_hit", "estimated_cost",
           "external_question", "parse_money", "repeat_qualification_name", "request_token",
           "submitted_fields", "worker_link"]

WORKER_SITES = {True: "https://workersandbox.mturk.com", False: "https://worker.mturk.com"}
APPROVAL_RATE_QUALIFICATION = "000000000000000000L0"   # PercentAssignmentsApproved
LOCALE_QUALIFICATION = "00000000000000000071"
EXTERNAL_QUESTION_SCHEMA = ("http://mechanicalturk.amazonaws.com/AWSMechanicalTurkDataSchemas/"
                            "2006-07-14/ExternalQuestion.xsd")
CODE_FIELD = "completion_code"  # the field the done page posts to /mturk/externalSubmit


def request_token(*parts: str) -> str:
    """A ``UniqueRequestToken`` (at most 64 characters) that is the same for the same parts."""
    return "leaderid-" + hashlib.sha256("\x1f".join(parts).encode()).hexdigest()[:40]


def parse_money(text: str | float, what: str = "amount") -> Decimal:
    """Dollars as MTurk wants them: positive, at most two decimals."""
    try:
        value = Decimal(str(text))
    except InvalidOperation:
        raise ValueError(f"{what} {text!r} is not a number of dollars (e.g. 1.50)") from None
    if not value.is_finite() or value <= 0:
        raise ValueError(f"{what} must be more than 0 dollars, got {text!r}")
    if value != value.quantize(Decimal("0.01")):
        raise ValueError(f"{what} {text!r} has more than two decimals; MTurk pays whole cents")
    return value.quantize(Decimal("0.01"))


def external_question(url: str, frame_height: int = 0) -> str:
    """The ExternalQuestion XML that opens ``url`` in MTurk's frame (0 = fill the window)."""
    parts = urlsplit(url)
    if parts.scheme != "https" or not parts.hostname:
        raise ValueError(f"the HIT URL must be https://… (MTurk opens only HTTPS pages in its "
                         f"frame), got {url!r}; serve the site behind HTTPS")
    if not 0 <= frame_height <= 10_000:
        raise ValueError(f"frame height must be 0 (fill the window) to 10000 pixels, got {frame_height}")
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<ExternalQuestion xmlns="{EXTERNAL_QUESTION_SCHEMA}">'
            f"<ExternalURL>{escape(url)}</ExternalURL>"
            f"<FrameHeight>{frame_height}</FrameHeight></ExternalQuestion>")


def worker_link(hit_group_id: str, sandbox: bool) -> str:
    return f"{WORKER_SITES[sandbox]}/projects/{hit_group_id}/tasks"


def annotation(slug: str, batch: str) -> str:
    """The HIT's RequesterAnnotation (seen only by the requester): study and batch."""
    return f"leaderid:{slug}:{batch}"


def repeat_qualification_name(slug: str) -> str:
    return f"leaderid {slug}: took part"


@dataclass(frozen=True)
class HitSpec:
    url: str
    reward: Decimal
    assignments: int
    title: str
    description: str
    keywords: str = "research, study, robots, video"
    lifetime_s: int = 3 * 24 * 3600
    duration_s: int = 60 * 60
    auto_approve_s: int = 3 * 24 * 3600
    frame_height: int = 0
    min_approval: int = 95          # 0: no approval-rate requirement
    country: str | None = "US"      # None: any locale
    batch: str = "1"


def check_hit(study: StudyContext, spec: HitSpec) -> tuple[str, list[dict[str, Any]]]:
    """The HIT's question XML and its approval-rate and locale requirements; a ValueError says
    what of ``spec`` is wrong."""
    if spec.assignments < 1:
        raise ValueError(f"--assignments must be at least 1, got {spec.assignments}")
    if not urlsplit(spec.url).path.rstrip("/").endswith(f"/study/{study.slug}"):
        raise ValueError(f"the HIT URL {spec.url!r} is not the participant link of study "
                         f"{study.slug!r} (…/study/{study.slug})")
    question = external_question(spec.url, spec.frame_height)
    requirements: list[dict[str, Any]] = []
    if spec.min_approval:
        if not 0 < spec.min_approval <= 100:
            raise ValueError(f"--min-approval is a percentage (1-100, 0 for none), got {spec.min_approval}")
        requirements.append({"QualificationTypeId": APPROVAL_RATE_QUALIFICATION,
                             "Comparator": "GreaterThanOrEqualTo", "IntegerValues": [spec.min_approval],
                             "ActionsGuarded": "Accept"})
    if spec.country:
        if len(spec.country) != 2 or not spec.country.isalpha():
            raise ValueError(f"--country is an ISO 3166 two-letter code such as US, got {spec.country!r}")
        requirements.append({"QualificationTypeId": LOCALE_QUALIFICATION, "Comparator": "EqualTo",
                             "LocaleValues": [{"Country": spec.country.upper()}],
                             "ActionsGuarded": "Accept"})
    return question, requirements


def estimated_cost(spec: HitSpec) -> Decimal:
    """Reward × assignments plus MTurk's fee (20 %, 40 % for HITs of 10 or more assignments)."""
    fee = Decimal("0.40") if spec.assignments >= 10 else Decimal("0.20")
    return (spec.reward * spec.assignments * (1 + fee)).quantize(Decimal("0.01"), ROUND_HALF_UP)


def submitted_fields(answer_xml: str | None) -> dict[str, str]:
    """The fields of a QuestionFormAnswers document (what the HIT's form posted)."""
    if not answer_xml:
        return {}
    try:
        root = ET.fromstring(answer_xml)
    except ET.ParseError:
        return {}
    fields = {}
    for answer in root.iter():
        if answer.tag.rsplit("}", 1)[-1] != "Answer":
            continue
        key = value = None
        for child in answer:
            tag = child.tag.rsplit("}", 1)[-1]
            if tag == "QuestionIdentifier":
                key = (child.text or "").strip()
            elif tag == "FreeText":
                value = (child.text or "").strip()
        if key:
            fields[key] = value or ""
    return fields

